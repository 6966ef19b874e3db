"""The worker pool's supervision when the process that started it is killed: its workers exit and its
scratch folder goes (the supervision on Ctrl-C, SIGTERM and dying workers is tested through
``evaluate`` in test_evaluation.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.orphaned_workers import kill_mid_run
from signal_marl.pool import SCRATCH_PREFIX, remove_stale_scratch, run_in_pool


@pytest.mark.sumo
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads child processes from /proc")
def test_the_workers_of_a_killed_evaluation_exit_and_leave_no_folder(tmp_path):
    alive, left = kill_mid_run(tmp_path)
    for pid in alive:  # a failed test leaves no process behind
        os.kill(pid, signal.SIGKILL)
    assert alive == [], "a worker (or the resource tracker) outlived the SIGKILLed evaluation by 10 s"
    assert left == [], "the killed evaluation's scratch folder was left behind"


def test_a_pool_removes_the_scratch_folders_of_dead_processes_only(tmp_path):
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    dead = tmp_path / f"{SCRATCH_PREFIX}{int(ended.stdout)}-abc"
    (dead / "signal_marl-eval-x").mkdir(parents=True)
    mine = tmp_path / f"{SCRATCH_PREFIX}{os.getpid()}-def"
    mine.mkdir()
    other = tmp_path / "signal_marl-eval-unrelated"
    other.mkdir()
    assert remove_stale_scratch(tmp_path) == [dead]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([mine.name, other.name])


def test_jobs_run_in_workers_and_a_failing_one_is_reported(tmp_path, monkeypatch):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    results = {job: (value, error) for job, value, error in run_in_pool(divmod, [(7, 2), (1, 0), (9, 3)], 2)}
    assert results == {(7, 2): ((3, 1), None), (9, 3): ((3, 0), None),
                       (1, 0): (None, "ZeroDivisionError: integer division or modulo by zero")}  # fmt: skip
    assert list(Path(tmp_path).iterdir()) == []  # the scratch folder went with the pool
