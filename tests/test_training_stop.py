"""Stopping a training: a SIGTERM or Ctrl-C, wherever it lands, saves a checkpoint that resumes; a
dead collector worker is named instead of waited for; no worker outlives the training."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import pytest
import torch
from torchrl.objectives import DQNLoss
from torchrl.weight_update import SharedMemWeightSyncScheme

import signal_marl
from signal_marl import training
from signal_marl.torchrl_env import SignalTorchEnv
from signal_marl.training import ScaledMLP, load_checkpoint
from tests.conftest import children, rows, running, tiny_config

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "dqn.py"


def test_a_dead_collector_worker_is_named_before_the_weight_sync_waits_for_it():
    alive, dead = (
        types.SimpleNamespace(is_alive=lambda: True, exitcode=None),
        types.SimpleNamespace(is_alive=lambda: False, exitcode=-9),
    )
    training.check_collector_workers(types.SimpleNamespace(procs=[alive, alive]))  # all running: no error
    with pytest.raises(signal_marl.SimulationError, match=r"collector's worker 1 \(exit code -9\) died"):
        training.check_collector_workers(types.SimpleNamespace(procs=[alive, dead]))
    ended = types.SimpleNamespace(is_alive=lambda: False, exitcode=0)  # after the other's death
    with pytest.raises(signal_marl.SimulationError, match=r"collector's worker 0 \(exit code -9\) died"):
        training.check_collector_workers(types.SimpleNamespace(procs=[dead, ended]))


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads child processes from /proc")
@pytest.mark.parametrize("learning_s", [0, 5], ids=["starting", "learning"])
def test_a_training_whose_collector_worker_dies_ends_with_an_error_instead_of_waiting_for_it(
    learning_s, tmp_path, request
):
    # killed as the workers begin (before the first weight sync, whose shutdown, left to the
    # interpreter's exit, hung there), or once the learner learns: from the first batches on, four
    # gradient steps a frame, so that it spends most of its time between a batch and the weight sync
    # after it, which waited for a dead worker for good with TorchRL 0.15's default scheme
    out = tmp_path / "run"
    command = [sys.executable, str(RECIPE), "--out", str(out), "--compile", "False", "--replay_start", "256",
               "--updates_per_frame", "4"]  # fmt: skip
    # the system's temporary folder, for the run: a short path, since the workers' sockets go in it too
    scratch = Path(tempfile.mkdtemp(prefix="sm-"))
    request.addfinalizer(lambda: shutil.rmtree(scratch, ignore_errors=True))
    environment = {**os.environ, "TMPDIR": str(scratch)}
    with open(tmp_path / "stderr.txt", "w") as stderr:
        parent = subprocess.Popen(command, stderr=stderr, stdout=subprocess.DEVNULL, env=environment)
        try:
            deadline = time.monotonic() + 180
            while len(list(scratch.glob("**/signal_marl-routes-*"))) < 2:  # both workers' episodes began
                assert time.monotonic() < deadline, "the collector's workers never began an episode"
                time.sleep(0.2)
            time.sleep(learning_s)  # 5 s: their first 256 frames are in, the learner learns
            workers = [pid for pid in children(parent.pid)
                       if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()]  # fmt: skip
            os.kill(workers[0], signal.SIGKILL)  # as the out-of-memory killer would
            code = parent.wait(timeout=90)  # a death in the weight sync itself: TorchRL's 60 s timeout
        finally:
            parent.kill()
    assert code != 0
    # ours (before a weight sync), or TorchRL's own (a worker found dead while waiting for a batch, or
    # while the collector was being built)
    said = (tmp_path / "stderr.txt").read_text()
    assert re.search(r"worker \d \(exit code -9\)|Worker \d failed to initialize", said), said[-2000:]
    left = sorted(path.name for path in scratch.iterdir() if path.name.startswith("signal_marl-"))
    assert not left, f"the killed worker's temporary files were left behind: {left}"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads child processes from /proc")
@pytest.mark.parametrize("entry", ["signal-marl reproduce", "recipes/dqn.py"])
def test_sigterm_saves_the_training_checkpoint_and_ends_the_collector_workers(entry, tmp_path):
    out = tmp_path / "rep"
    if entry == "recipes/dqn.py":
        command, folder = [sys.executable, str(RECIPE), "--out", str(out), "--checkpoint_every", "1"], out
    else:
        command = [sys.executable, "-m", "signal_marl.cli", "reproduce", "--out", str(out), "--quiet"]
        folder = out / "training"
    with open(tmp_path / "stderr.txt", "w") as stderr:
        parent = subprocess.Popen(command, stderr=stderr, stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 180
        while not (folder / "checkpoint.pt").exists():  # the first periodic one
            assert time.monotonic() < deadline, "the training never wrote its first checkpoint"
            time.sleep(0.2)
        first = load_checkpoint(folder / "checkpoint.pt")["counters"]
        (folder / "checkpoint.pt").unlink()  # so the one found after the stop is the stop's
        workers = children(parent.pid)  # the collector's two workers (and the resource tracker)
        assert len(workers) >= 2
        parent.send_signal(signal.SIGTERM)
        code = parent.wait(timeout=60)
    assert code == 128 + signal.SIGTERM
    assert "checkpoint saved to" in (tmp_path / "stderr.txt").read_text()
    # the stop saves what has been collected so far (no new batch may have come in meanwhile)
    assert load_checkpoint(folder / "checkpoint.pt")["counters"]["frames"] >= first["frames"]
    deadline = time.monotonic() + 10
    while any(map(running, workers)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(map(running, workers)), "a collector worker outlived the training"


def raise_signal_at(monkeypatch, owner, name, call=1, signum=signal.SIGTERM, times=1, when=lambda: True):
    """Make the ``call``-th call of ``owner.name`` (among those when ``when()``) deliver ``signum``
    (``times`` over) to this process from inside it, before it goes on: the stop lands there, every time."""
    original, calls = getattr(owner, name), []

    def hooked(*args, **kwargs):
        if when():
            calls.append(1)
            if len(calls) == call:
                for _ in range(times):
                    signal.raise_signal(signum)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, hooked)
    return calls


def inside_the_loss(monkeypatch):
    """A ``when`` for :func:`raise_signal_at`: while ``DQNLoss`` computes a loss, where the uncompiled
    path runs the networks under ``to_module`` (tensordict turned a ``SystemExit`` there into a
    ``RuntimeError``, and the checkpoint was lost)."""
    depth = []
    forward = DQNLoss.forward

    def counted(self, *args, **kwargs):
        depth.append(1)
        try:
            return forward(self, *args, **kwargs)
        finally:
            depth.pop()

    monkeypatch.setattr(DQNLoss, "forward", counted)
    return lambda: bool(depth)


STOP_POINTS = {
    "collection, in the environment's step": lambda patch: raise_signal_at(
        patch, SignalTorchEnv, "_step", 100
    ),
    "the policy, in collection": lambda patch: raise_signal_at(patch, ScaledMLP, "forward", 30),
    "the loss, under to_module": lambda patch: raise_signal_at(
        patch, ScaledMLP, "forward", 2, when=inside_the_loss(patch)
    ),
    "the gradient step": lambda patch: raise_signal_at(patch, torch.optim.Adam, "step", 3),
    "the weight sync": lambda patch: raise_signal_at(patch, SharedMemWeightSyncScheme, "prepare_weights", 2),
    "ctrl-c in the gradient step": lambda patch: raise_signal_at(
        patch, torch.optim.Adam, "step", 3, signal.SIGINT
    ),
}


@pytest.mark.parametrize("point", STOP_POINTS)
def test_a_stop_wherever_it_lands_saves_a_checkpoint_that_resumes(point, monkeypatch, tmp_path, capsys):
    """Uncompiled, the path where a stop was lost; the weight sync with a worker of its own."""
    workers = 1 if point == "the weight sync" else 0
    config = tiny_config(episodes=1, replay_start=64, collector_workers=workers)
    with monkeypatch.context() as patch:
        calls = STOP_POINTS[point](patch)
        ctrl_c = point.startswith("ctrl-c")
        with pytest.raises(KeyboardInterrupt if ctrl_c else SystemExit) as stopped:
            training.train(config, tmp_path, progress=False)
    assert calls, "the stop never came"
    assert ctrl_c or stopped.value.code == 128 + signal.SIGTERM
    assert f"interrupted: checkpoint saved to {tmp_path / 'checkpoint.pt'}; continue with --resume" in (
        capsys.readouterr().err
    )
    saved = load_checkpoint(tmp_path / "checkpoint.pt")["counters"]
    assert saved["episodes"] == 0 and saved["frames"] > 0
    if point != "collection, in the environment's step":
        assert saved["updates"] > 0  # it stopped while learning
    assert load_checkpoint(tmp_path / "replay.pt", holds="buffer")["frames"] == saved["frames"]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers before are back
    resumed = load_checkpoint(training.train(config, tmp_path, resume=True, progress=False))["counters"]
    assert resumed["episodes"] == 1 and resumed["frames"] > saved["frames"]
    assert "empty replay buffer" not in capsys.readouterr().err  # it went on with its replay buffer


def test_a_second_stop_ends_at_once_and_keeps_the_last_checkpoint(monkeypatch, tmp_path, capsys):
    config = tiny_config(episodes=1, replay_start=64)
    raise_signal_at(monkeypatch, torch.optim.Adam, "step", 3, times=2)
    with pytest.raises(KeyboardInterrupt):
        training.train(config, tmp_path, progress=False)
    assert "stopped at once: the last checkpoint saved is kept" in capsys.readouterr().err
    assert not (tmp_path / "checkpoint.pt").exists()  # none was saved before it


def test_a_stop_during_validation_leaves_the_episode_to_the_resumed_run(monkeypatch, tmp_path):
    config = tiny_config(episodes=1, validate_every=1)
    with monkeypatch.context() as patch:
        raise_signal_at(patch, signal_marl, "evaluate")  # SIGTERM in the middle of the first validation
        with pytest.raises(SystemExit):
            training.train(config, tmp_path, progress=False)
    stopped_at = load_checkpoint(tmp_path / "checkpoint.pt")["counters"]
    assert stopped_at["episodes"] == 0 and stopped_at["frames"] > 0
    assert rows(tmp_path / "training.csv") == [] and not (tmp_path / "validation.pt").exists()
    training.train(config, tmp_path, resume=True, progress=False)
    (log,) = rows(tmp_path / "training.csv")
    assert int(log["episode"]) == 1 and 0 < float(log["validation_delay_s"]) < 3600


def test_a_stop_after_the_last_safe_point_still_ends_the_call(monkeypatch, tmp_path):
    from signal_marl.training import run

    config = tiny_config(episodes=1)
    raise_signal_at(monkeypatch, run, "draw_training_curve")  # the run is whole, its curve being drawn
    with pytest.raises(SystemExit):
        training.train(config, tmp_path, progress=False)
    assert load_checkpoint(tmp_path / "checkpoint.pt")["counters"]["episodes"] == 1
    assert (tmp_path / "training_curve.png").exists()
    assert (
        training.train(config, tmp_path, resume=True, progress=False) == tmp_path / "checkpoint.pt"
    )  # as it is
