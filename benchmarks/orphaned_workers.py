"""Orphaned workers after SIGKILL of ``signal-marl evaluate`` (issue: a killed evaluation must not leave
its workers running, nor its scratch folder).

Run: ``python benchmarks/orphaned_workers.py [--kills 20]``. Each round starts
``signal-marl evaluate --controller pretimed --period evening --seeds 0-19 --workers 2``, waits until
both workers are in a run, SIGKILLs the command and counts, 10 s later, its child processes (the two
workers and multiprocessing's resource tracker) still running and the ``signal_marl-workers-*``
folders left in its temporary folder. Target: 0 and 0.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WAIT_S = 10.0


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux ``/proc``)."""
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def running(pid: int) -> bool:
    """Whether process ``pid`` runs (neither gone nor a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def kill_mid_run(folder: Path) -> tuple[list[int], list[str]]:
    """SIGKILL one evaluation whose temporary folder is ``folder/scratch`` once both its workers are in
    a run; its children still running ``WAIT_S`` later, and the worker folders left."""
    scratch = folder / "scratch"
    scratch.mkdir()
    command = [sys.executable, "-m", "signal_marl.cli", "evaluate", "--controller", "pretimed",
               "--period", "evening", "--seeds", "0-19", "--workers", "2", "--out", str(folder / "out"),
               "--quiet"]  # fmt: skip
    parent = subprocess.Popen(command, env={**os.environ, "TMPDIR": str(scratch)}, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(list(scratch.glob("*/signal_marl-eval-*"))) < 2:
            if time.monotonic() > deadline or parent.poll() is not None:
                raise RuntimeError("the evaluation's workers never started their runs")
            time.sleep(0.1)
        workers = children(parent.pid)
    finally:
        parent.kill()
        parent.wait()
    deadline = time.monotonic() + WAIT_S
    while any(map(running, workers)) and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(max(deadline - time.monotonic(), 0.0))
    return [pid for pid in workers if running(pid)], [p.name for p in scratch.glob("signal_marl-workers-*")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=20)
    args = parser.parse_args()
    orphans = folders = 0
    for round_ in range(1, args.kills + 1):
        with tempfile.TemporaryDirectory() as folder:
            alive, left = kill_mid_run(Path(folder))
        for pid in alive:  # end them, so that one round does not burden the next
            os.kill(pid, signal.SIGKILL)
        orphans, folders = orphans + len(alive), folders + len(left)
        print(f"kill {round_}: {len(alive)} orphaned process(es), {len(left)} worker folder(s) left")
    print(f"{args.kills} SIGKILLs: {orphans} orphaned processes, {folders} worker folders left")
    return 1 if orphans or folders else 0


if __name__ == "__main__":
    sys.exit(main())
