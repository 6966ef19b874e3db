"""Worker processes for independent jobs: a supervised process pool.

`run_in_pool` runs ``function(*job)`` for every job in spawned worker processes (libsumo runs one
simulation per process) and yields each job's result or error as it ends. Its supervision:

- **a worker that dies** (SUMO aborting, a killed process) breaks the pool: the jobs it had not
  finished go on in a new one, so that only the job that killed its worker is reported failed
  (`after_a_broken_pool`);
- **Ctrl-C or SIGTERM** in this process ends the workers at once, not once the queued jobs are done;
- **this process killed** (SIGKILL, no chance to clean up): each worker notices that its parent is
  gone, removes the pool's scratch folder and exits (Linux: ``PR_SET_PDEATHSIG``, at once; elsewhere
  a poll of the parent's pid every `PARENT_POLL_S`); a scratch folder left by a pool whose
  process is dead is removed by the next pool;
- **temporary files**: the workers' go in one scratch folder of this process's
  (``signal_marl-workers-<pid>-*`` in the system's temporary folder), removed once the workers ended.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import active_children, get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any

from signal_marl.errors import SimulationError

if TYPE_CHECKING:
    from multiprocessing.process import BaseProcess
    from multiprocessing.queues import SimpleQueue

PARENT_POLL_S = 1.0
"""How often a worker checks that the process that started it still runs (where the system cannot
tell it, and as a fallback on Linux)."""
SCRATCH_PREFIX = "signal_marl-workers-"
"""The scratch folders' prefix, followed by the pid of the process whose pool made it."""
WORKER_DIED = "its worker process died during the run (SUMO aborted, or the process was killed)"
NO_WORKER_STARTED = (
    "the evaluation's worker processes ended before any run began (their error is printed above). "
    "Workers start by importing the main module: in a script, call evaluate() under "
    '`if __name__ == "__main__":`, or pass workers=0 to run in this process'
)

_CAN_HOLD_SIGNALS = hasattr(signal, "pthread_sigmask")
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_PARENT_GONE_SIGNAL = getattr(signal, "SIGUSR1", None)
"""The signal Linux sends a worker when its parent dies (a worker's SIGTERM ends it at once)."""
_WORKER: dict[str, Any] = {}
"""In a pool worker: ``began``, the queue on which it reports each job it begins."""


def describe(exc: BaseException) -> str:
    """An exception as one line: its type and message (a failed job's error)."""
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


def run_in_pool(
    function: Callable[..., Any], jobs: Sequence[tuple], count: int
) -> Iterator[tuple[tuple, Any, str | None]]:
    """Each job's ``(job, function(*job), None)``, or ``(job, None, error)`` for a job that raised or
    whose worker died, from ``count`` spawned worker processes, in the order they end. ``function``
    and the jobs must be picklable (``function`` defined at a module's top level). See the module's
    description for what happens when a worker dies, on Ctrl-C or SIGTERM, and when this process is
    killed. Raises `SimulationError` when the workers die before any job
    began (a script without its ``if __name__ == "__main__":`` guard)."""
    remove_stale_scratch()
    prefix = f"{SCRATCH_PREFIX}{os.getpid()}-"
    with tempfile.TemporaryDirectory(prefix=prefix, ignore_cleanup_errors=True) as scratch:
        spawn = get_context("spawn")
        queued, alone = list(range(len(jobs))), []
        anything_began = False
        while queued or alone:
            batch, queued = ([alone.pop(0)], queued) if alone else (queued, [])
            width = min(count, len(batch))
            began = spawn.SimpleQueue()
            broken: list[int] = []
            started: set[int] = set()
            finished = 0
            pool = ProcessPoolExecutor(
                max_workers=width, mp_context=spawn, initializer=_start_worker,
                initargs=(began, scratch, os.getpid()),
            )  # fmt: skip
            earlier, workers = set(active_children()), []
            with pool:
                try:
                    with ctrl_c_held():  # submitting spawns the workers, in this thread
                        futures = {pool.submit(_run_in_worker, function, k, *jobs[k]): k for k in batch}
                    workers = [p for p in active_children() if p not in earlier]
                    for future in as_completed(futures):
                        key = futures[future]
                        started |= _drained(began)  # as jobs end: a full pipe would stall the workers
                        try:
                            result = future.result()
                        except BrokenProcessPool:
                            broken.append(key)
                            continue
                        except Exception as exc:  # noqa: BLE001 - a failed job is reported, the rest kept
                            result, error = None, describe(exc)
                        else:
                            error = None
                        finished += 1
                        yield jobs[key], result, error
                except BaseException:  # Ctrl-C or SIGTERM: stop now, not once the queued jobs are done
                    stop_workers(pool, workers)
                    raise
            started |= _drained(began)
            anything_began = anything_began or bool(started)
            if not broken:
                continue
            if not anything_began:
                raise SimulationError(NO_WORKER_STARTED)
            failed, retried_alone, requeued = after_a_broken_pool(width, broken, started, finished)
            for key, error in failed:
                yield jobs[key], None, error
            alone += retried_alone
            queued = requeued + queued


def after_a_broken_pool(
    width: int, broken: Sequence[int], started: set[int], finished: int
) -> tuple[list[tuple[int, str]], list[int], list[int]]:
    """What becomes of the jobs a broken pool of ``width`` workers did not finish (``broken``), given
    the jobs that had begun (``started``) and how many it finished: ``(failed jobs with their error,
    jobs to run each alone, jobs to queue again)``. In a pool of one worker the job under way killed
    it. In a larger one any worker may have died, a busy or an idle one: the jobs under way each run
    again alone, to tell which. Jobs that had not begun go on, unless the pool neither began nor
    finished any (its workers died at start: trying again could loop)."""
    begun = sorted(set(broken) & started)
    waiting = sorted(set(broken) - started)
    failed = [(key, WORKER_DIED) for key in begun] if width == 1 else []
    if begun or finished:
        return failed, [] if width == 1 else begun, waiting
    return failed + [(key, "the worker processes died before the run began") for key in waiting], [], []


def stop_workers(pool: ProcessPoolExecutor, workers: Sequence[BaseProcess], grace_s: float = 5.0) -> None:
    """Drop ``pool``'s jobs not started and end its ``workers`` (SIGTERM); one still running after
    ``grace_s`` is killed."""
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers:
        process.terminate()
    deadline = time.monotonic() + grace_s
    for process in workers:
        process.join(max(deadline - time.monotonic(), 0.0))
        if process.is_alive():
            process.kill()


def remove_stale_scratch(folder: Path | str | None = None) -> list[Path]:
    """Remove the scratch folders in ``folder`` (default: the system's temporary folder) whose pool's
    process no longer runs (it was killed before it could remove them); return them."""
    removed = []
    for path in Path(folder or tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}*-*"):
        owner = path.name[len(SCRATCH_PREFIX) :].split("-", 1)[0]
        if path.is_dir() and owner.isdigit() and not _pid_runs(int(owner)):
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def _pid_runs(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _start_worker(began: SimpleQueue, scratch: str, parent: int) -> None:
    """A pool worker's initializer; ``began`` is the queue on which it reports each job it begins,
    ``scratch`` the folder of the pool's process where its temporary files go and ``parent`` that
    process's pid. Ctrl-C reaches the whole process group; the pool's process ends the workers
    (`stop_workers`). The worker was started with Ctrl-C held (`ctrl_c_held`): ignored
    from here on. A SIGTERM ends it at once: what its job leaves goes with ``scratch``. When
    ``parent`` dies, the worker removes ``scratch`` and exits (`_watch_parent`)."""
    _WORKER["began"] = began
    tempfile.tempdir = scratch
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if _CAN_HOLD_SIGNALS:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _watch_parent(parent, scratch)


def _watch_parent(parent: int, scratch: str) -> None:
    """Remove ``scratch`` and exit when process ``parent`` ends: on Linux, told by the kernel at once
    (``PR_SET_PDEATHSIG``); everywhere, by a thread that polls the parent's pid every
    `PARENT_POLL_S` (a worker whose parent died is adopted by another process)."""

    def orphaned(*_: object) -> None:
        if os.getppid() == parent:  # the thread that started the worker ended, not its process
            return
        shutil.rmtree(scratch, ignore_errors=True)
        os._exit(1)

    if sys.platform.startswith("linux") and _PARENT_GONE_SIGNAL is not None:
        signal.signal(_PARENT_GONE_SIGNAL, orphaned)
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(_PARENT_GONE_SIGNAL), 0, 0, 0)
    if os.getppid() != parent:  # it died before the kernel was asked
        orphaned()

    def poll() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        orphaned()

    threading.Thread(target=poll, name="signal_marl-parent-watch", daemon=True).start()


def _run_in_worker(function: Callable[..., Any], key: int, *job: Any) -> Any:
    """``function(*job)`` in a pool worker, which first reports that job ``key`` has begun."""
    _WORKER["began"].put(key)
    return function(*job)


@contextlib.contextmanager
def ctrl_c_held() -> Iterator[None]:
    """Hold Ctrl-C while worker processes are spawned (they inherit it held, see `_start_worker`;
    the training's collector workers keep it held for good); one that came meanwhile is raised on
    leaving. Where signals cannot be held (Windows), it does nothing."""
    if not _CAN_HOLD_SIGNALS:
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _drained(queue: SimpleQueue) -> set[int]:
    """Everything ``queue`` holds now, taken out of it."""
    taken = set()
    while not queue.empty():
        taken.add(queue.get())
    return taken
