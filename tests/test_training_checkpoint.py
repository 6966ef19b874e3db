"""The checkpoint format: written atomically with the previous one kept, read with
``weights_only=True``; bad, hostile and corrupted files are refused, a corrupted one with the ways out."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import pytest
import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer

from signal_marl import ConfigurationError, training
from signal_marl.cli import main
from signal_marl.training import (
    DQNController,
    load_checkpoint,
    previous_path,
    save_checkpoint,
    save_keeping_previous,
)
from tests.conftest import copy_run


def test_a_checkpoint_has_the_permissions_of_any_new_file(tmp_path):
    before = os.umask(0o022)
    try:
        save_checkpoint(tmp_path / "checkpoint.pt", {"counters": {}})
    finally:
        os.umask(before)
    assert stat.S_IMODE((tmp_path / "checkpoint.pt").stat().st_mode) == 0o644  # not mkstemp's 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


def test_bad_checkpoints_are_refused(trained, tmp_path):
    _, checkpoint, _ = trained
    with pytest.raises(ConfigurationError, match="was trained on 'douglas-70th-v0', not 'arterial-3-v0'"):
        DQNController(checkpoint, "arterial-3-v0")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(checkpoint.read_bytes()[:200])
    with pytest.raises(ConfigurationError, match="is not readable"):
        DQNController(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": 1}, foreign)
    with pytest.raises(ConfigurationError, match="not a signal_marl DQN checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(ConfigurationError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    out = checkpoint.parent  # the run's folder and its replay buffer, beside its policies
    with pytest.raises(ConfigurationError, match=r"is a folder: give a file in it, such as .*best\.pt"):
        DQNController(out)
    with pytest.raises(ConfigurationError, match="holds a replay buffer, not a trained policy"):
        DQNController(out / "replay.pt")
    assert main(["run", "--controller", "dqn", "--checkpoint", str(out / "replay.pt")]) == 2
    with pytest.raises(ConfigurationError, match="holds a training's checkpoint, not a replay buffer"):
        load_checkpoint(out / "checkpoint.pt", holds="buffer")


class _Malicious:
    """A pickle that, loaded unsafely, leaves a file behind (as ``os.system`` could do anything)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_checkpoint_that_would_run_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    hostile = tmp_path / "hostile.pt"
    torch.save({"format": "signal_marl-dqn", "payload": _Malicious(marker)}, hostile)
    with pytest.raises(ConfigurationError, match="is not readable"):
        load_checkpoint(hostile)
    with pytest.raises(ConfigurationError, match="is not readable"):
        DQNController(hostile)
    assert not marker.exists()


def test_each_save_keeps_the_previous_checkpoint_whole(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_keeping_previous(path, {"counters": {"episodes": 1}})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]  # nothing before it to keep
    save_keeping_previous(path, {"counters": {"episodes": 2}})
    save_keeping_previous(path, {"counters": {"episodes": 3}})
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "checkpoint.prev.pt",
        "checkpoint.pt",
    ]  # no temporaries
    assert load_checkpoint(previous_path(path), holds="counters")["counters"] == {"episodes": 2}
    assert load_checkpoint(path, holds="counters")["counters"] == {"episodes": 3}


def said(capsys) -> str:
    return re.sub(r"\s+", " ", capsys.readouterr().err)


def test_a_corrupted_checkpoint_names_the_ways_out_and_each_works(trained, tmp_path, capsys):
    out, _, _ = trained
    run = copy_run(out, tmp_path / "run")
    for name in ("checkpoint", "replay"):  # the saves before the last one, as the run keeps them
        (run / f"{name}.prev.pt").write_bytes((run / f"{name}.pt").read_bytes())
    (run / "best.pt").write_bytes((out / "best.pt").read_bytes())
    (run / "checkpoint.pt").write_bytes((run / "checkpoint.pt").read_bytes()[:1000])  # a disk that failed
    previous, replay = run / "checkpoint.prev.pt", run / "replay.prev.pt"
    for flags in (["--resume"], []):
        with pytest.raises(SystemExit) as exit_info:
            training.main(["--out", str(run), *flags])
        message = said(capsys)
        assert (
            exit_info.value.code == 2
            and "is not readable" in message
            and "cannot be resumed from it" in message
        )
        assert (
            f"resume from the previous checkpoint (episode 2): move {previous} to {run / 'checkpoint.pt'} "
            f"and "
            f"{replay} to {run / 'replay.pt'}, then run again with --resume" in message
        )
        assert (
            f"evaluate it with --checkpoint {run / 'best.pt'}, or copy it to {run / 'checkpoint.pt'}"
            in message
        )
        assert (
            "start over: run again with --restart" in message and "continue it with --resume" not in message
        )
    # the first way out: the previous checkpoint resumes with its own replay buffer
    previous.replace(run / "checkpoint.pt")
    replay.replace(run / "replay.pt")
    config, state = training.open_run(training.make_config("default", episodes=3), run, resume=True)
    assert state["counters"]["episodes"] == 2 and config.episodes == 3
    buffer = ReplayBuffer(storage=LazyTensorStorage(config.buffer_size))
    training.restore_replay(buffer, run / "replay.pt", config.scenario, state["counters"]["frames"])
    assert len(buffer) > 0 and "empty replay buffer" not in said(capsys)
    # the last: --restart removes the run's files and starts afresh
    config, state = training.open_run(training.make_config("default"), run, restart=True)
    assert state is None and sorted(path.name for path in run.iterdir()) == []


def test_a_corrupted_checkpoint_without_a_previous_one_names_the_others(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"\x80\x02 truncated")
    torch.save({"weights": 1}, tmp_path / "best.pt")
    for attempt in (
        lambda: training.check_resume(tmp_path, {}),
        lambda: training.refuse_existing_run(tmp_path),
    ):
        with pytest.raises(ConfigurationError) as info:
            attempt()
        message = str(info.value)
        assert "is not readable" in message and "cannot be resumed from it" in message
        assert "previous checkpoint" not in message
        assert f"evaluate it with --checkpoint {tmp_path / 'best.pt'}" in message
        assert "--restart" in message and "continue it with --resume" not in message
