"""Recording a run: ``signal-marl run --video`` writes a playable file of one frame per simulated second
(or per ``--video-every``), and a path it cannot write is refused before anything is simulated."""

from __future__ import annotations

import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import signal_marl.cli as cli
from signal_marl import ConfigurationError
from signal_marl.cli import main
from signal_marl.video import VideoRecorder, check_video_path

UNWRITABLE = Path("/proc/signal_marl-video/run.mp4")  # not even root may create a folder there


def test_run_records_an_mp4_of_one_frame_per_simulated_second(tmp_path, capsys):
    video = tmp_path / "videos" / "run.mp4"  # a missing folder is created
    argv = ["run", "--controller", "actuated", "--duration", "45", "--video", str(video)]
    assert main(argv) == 0
    assert f"{video} (45 frames at 10 fps)" in capsys.readouterr().out
    frames = list(iio.imiter(video))
    assert len(frames) == 45
    assert all(f.shape == (1024, 1024, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])
    assert [p.name for p in video.parent.iterdir()] == ["run.mp4"]  # no partial file left behind


@pytest.mark.sumo
def test_run_records_a_gif_of_every_nth_second(tmp_path):
    video = tmp_path / "run.gif"
    argv = ["run", "--scenario", "arterial-3-v0", "--controller", "pretimed", "--duration", "60",
            "--video", str(video), "--video-every", "20", "--video-fps", "2"]  # fmt: skip
    assert main(argv) == 0
    frames = iio.imread(video, index=None)
    assert frames.shape == (3, 416, 1024, 3)  # t = 20, 40 and 60 s; arterial-3 is wide
    assert iio.immeta(video, index=0)["duration"] == 500  # ms per frame at 2 fps


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("run.avi", r"unknown format '\.avi'; name the file \.mp4 .* or \.gif"),
        ("run", r"unknown format '\(no suffix\)'"),
        (str(UNWRITABLE), r"its folder /proc/signal_marl-video cannot be written .*choose a folder"),
    ],
)
def test_a_video_path_that_cannot_be_written_is_refused_before_simulating(
    tmp_path, monkeypatch, capsys, path, message
):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated before the video's path was checked")

    monkeypatch.setattr(cli, "run_one", no_simulation)
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--video", path]) == 2
    error = capsys.readouterr().err
    assert error.startswith("signal-marl: error: cannot record")
    assert re.search(message, error), error


def test_a_folder_under_a_file_or_a_folder_as_the_video_is_refused(tmp_path):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("kept")
    with pytest.raises(ConfigurationError, match=r"notes.txt cannot be written"):
        check_video_path(a_file / "run.mp4")
    folder = tmp_path / "clip.mp4"
    folder.mkdir()
    with pytest.raises(ConfigurationError, match=r"is a folder: name a file in it"):
        check_video_path(folder)
    assert a_file.read_text() == "kept"


def test_a_failed_run_leaves_no_video(tmp_path):
    path = tmp_path / "run.gif"
    frame = np.zeros((32, 48, 3), dtype=np.uint8)
    with pytest.raises(RuntimeError), VideoRecorder(path) as video:
        video.add(frame)
        raise RuntimeError("the simulation failed")
    assert list(tmp_path.iterdir()) == []
    with VideoRecorder(path, fps=4) as video:
        video.add(frame)
        video.add(frame + 200)
    assert iio.imread(path, index=None).shape == (2, 32, 48, 3)


@pytest.mark.parametrize(
    ("fps", "every", "message"), [(0, 1, "frames per second"), (10, 0, "whole number >= 1")]
)
def test_bad_video_rates_are_refused(tmp_path, fps, every, message):
    with pytest.raises(ConfigurationError, match=message):
        VideoRecorder(tmp_path / "run.mp4", fps=fps, every_s=every)


def test_video_options_without_a_video_are_refused(capsys):
    assert main(["run", "--video-every", "5"]) == 2
    assert "give --video FILE too" in capsys.readouterr().err
