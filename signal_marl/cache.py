"""Where built artefacts (networks, detector files) live, and safe concurrent writes there."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def cache_dir() -> Path:
    """The per-user cache folder (``$XDG_CACHE_HOME/signal_marl``, by default ``~/.cache/signal_marl``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = Path(base) / "signal_marl"
    path.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive advisory lock on ``path`` (created if needed) for the duration of the block."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary file beside ``path`` to write. When the block ends it replaces ``path`` whole, so
    that readers see either the old file or the whole new one, with the permissions of any new file
    (``0o666`` less the umask); if the block raises, it is removed and ``path`` is left as it was.
    A symbolic link at ``path`` is replaced by the file, not followed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's own 0o600 would hide results from others
        finally:
            os.close(fd)
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    """This process's umask: from ``/proc`` on Linux, where reading it changes nothing."""
    with contextlib.suppress(OSError, StopIteration, ValueError):
        with open("/proc/self/status") as status:
            return int(next(line for line in status if line.startswith("Umask:")).split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (:func:`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:  # the text's own line ends
        handle.write(text)


def write_by_content(folder: Path, stem: str, suffix: str, text: str) -> Path:
    """Write ``text`` to ``folder/stem-<hash of text><suffix>`` unless that file exists; return its path.

    Naming files by their content means that processes writing different versions never clash.
    """
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = Path(folder) / f"{stem}-{digest}{suffix}"
    if not path.is_file():
        atomic_write_text(path, text)
    return path
