"""Where built artefacts (networks, detector files) live, safe concurrent writes there, and the
checks that a cached artefact is whole before it is trusted."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import tempfile
import warnings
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
    """Write ``text`` to ``path`` whole or not at all (`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:  # the text's own line ends
        handle.write(text)


def write_by_content(folder: Path, stem: str, suffix: str, text: str) -> Path:
    """Write ``text`` to ``folder/stem-<hash of text><suffix>`` unless that file holds it; return its path.

    Naming files by their content means that processes writing different versions never clash. A file
    of that name whose bytes differ (truncated, edited) is rewritten, with a warning naming it.
    """
    data = text.encode()
    path = Path(folder) / f"{stem}-{hashlib.sha256(data).hexdigest()[:16]}{suffix}"
    write_checked(path, data, "does not hold the content its name records")
    return path


def write_checked(path: Path, data: bytes, problem: str) -> None:
    """Make ``path`` hold ``data``: nothing to do if it does; written whole (`atomic_path`) if it is
    missing; rewritten, with a warning naming it and ``problem``, if its bytes differ."""
    with contextlib.suppress(FileNotFoundError):
        if path.read_bytes() == data:
            return
        warn_rebuilt(path, problem)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def warn_rebuilt(path: Path, problem: str) -> None:
    """Tell the user that the cached ``path`` was corrupted (``problem``) and is being rebuilt."""
    warnings.warn(f"cached file {path} {problem}: it is corrupted, rebuilding it", stacklevel=3)


def _digest_path(path: Path) -> Path:
    return path.with_name(f"{path.name}.sha256")


def install_verified(built: Path, path: Path) -> None:
    """Move the finished file ``built`` to ``path``, recording its SHA-256 beside it (``path.sha256``)
    for `cached_problem`. The digest lands first, so a reader checking without the writer's
    lock may see a mismatch (and then wait for the lock), never a wrong file passed as whole."""
    digest = hashlib.sha256(Path(built).read_bytes()).hexdigest()
    atomic_write_text(_digest_path(path), digest + "\n")
    os.replace(built, path)


def cached_problem(path: Path) -> str | None:
    """What is wrong with the cached ``path`` put there by `install_verified`: ``None`` if it is
    whole, ``"is missing"``, ``"has no recorded digest"`` or ``"does not match its recorded SHA-256"``."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return "is missing"
    try:
        recorded = _digest_path(path).read_text().strip()
    except (FileNotFoundError, UnicodeDecodeError):
        return "has no recorded digest"
    return None if hashlib.sha256(data).hexdigest() == recorded else "does not match its recorded SHA-256"
