"""Recording a run as a video: ``.mp4`` through imageio-ffmpeg (streamed to the encoder, for whole
hours; the optional extra ``signal_marl[video]``) or ``.gif`` through Pillow (its frames held in
memory until the end, about one byte per pixel each: for short runs).

The path is checked before anything is simulated (`check_video_path`), and the video appears
under its name only once it is complete: a run that fails or is stopped leaves no half-written file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from signal_marl.errors import ConfigurationError
from signal_marl.rendering import RENDER_FPS, SumoView

VIDEO_FORMATS = (".mp4", ".gif")
_INSTALL_VIDEO = "pip install 'signal_marl[video]'"


def check_video_path(path: str | os.PathLike) -> Path:
    """``path`` if a video can be written there (its folder is created if missing); else a
    `ConfigurationError` naming what is wrong and what to do."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise ConfigurationError(
            f"cannot record a video to {path}: unknown format {suffix or '(no suffix)'!r}; name the file "
            f".mp4 (H.264, for whole runs; needs {_INSTALL_VIDEO}) or .gif (for short runs)"
        )
    if path.is_dir():
        raise ConfigurationError(f"the video {path} is a folder: name a file in it, e.g. {path / 'run.mp4'}")
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):  # what permission bits say is not enough (root, mounts)
            pass
    except OSError as error:
        raise ConfigurationError(
            f"cannot record the video {path}: its folder {folder} cannot be written "
            f"({error.strerror or error}); choose a folder you can write to"
        ) from None
    if suffix == ".mp4":
        try:
            import imageio  # noqa: F401
            import imageio_ffmpeg

            imageio_ffmpeg.get_ffmpeg_exe()
        except (ImportError, RuntimeError):
            raise ConfigurationError(
                f"recording {path} needs imageio and imageio-ffmpeg: {_INSTALL_VIDEO} (or record a .gif)"
            ) from None
    return path


class VideoRecorder:
    """Frames in, a video out. Use as a context manager: the video is complete at a normal exit and
    removed after an exception. `record` records an environment's view every ``every_s``
    simulated seconds: ``env.view.listeners.append(lambda: recorder.record(env.view))``."""

    def __init__(self, path: str | os.PathLike, fps: float = RENDER_FPS, every_s: int = 1) -> None:
        self.path = check_video_path(path)
        if not fps > 0:
            raise ConfigurationError(f"the video's frames per second must be > 0, got {fps!r}")
        if isinstance(every_s, bool) or not isinstance(every_s, int) or every_s < 1:
            raise ConfigurationError(
                f"a frame every N simulated seconds: N must be a whole number >= 1, got {every_s!r}"
            )
        self.fps, self.every_s = fps, every_s
        self.frames = 0
        self._partial = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        self._writer: Any = None
        self._gif_frames: list[Any] = []

    def add(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 frame (every frame of a video has the first one's shape)."""
        if self.path.suffix.lower() == ".gif":
            from PIL import Image

            self._gif_frames.append(
                Image.fromarray(frame).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
            )
        else:
            if self._writer is None:
                import imageio.v2 as imageio

                self._writer = imageio.get_writer(
                    self._partial, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                    macro_block_size=16, ffmpeg_log_level="error",
                )  # fmt: skip
            self._writer.append_data(frame)
        self.frames += 1

    def record(self, view: SumoView) -> None:
        """Add a frame of ``view`` if its time is a multiple of ``every_s`` (call it every second)."""
        if view.time_s % self.every_s == 0:
            self.add(view.frame())

    def close(self) -> Path:
        """Finish the video and give it its name; returns its path."""
        if self.frames == 0:
            raise ConfigurationError(f"no frame was recorded for {self.path}: the run simulated nothing")
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        else:
            first, *rest = self._gif_frames
            first.save(self._partial, format="GIF", save_all=True, append_images=rest,
                       duration=1000 / self.fps, loop=0)  # fmt: skip
            self._gif_frames = []
        os.replace(self._partial, self.path)
        return self.path

    def discard(self) -> None:
        """Drop what was recorded (a failed run)."""
        if self._writer is not None:
            with contextlib.suppress(Exception):  # the encoder may have died with the run
                self._writer.close()
            self._writer = None
        self._gif_frames = []
        self._partial.unlink(missing_ok=True)

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if kind is None:
            self.close()
        else:
            self.discard()
