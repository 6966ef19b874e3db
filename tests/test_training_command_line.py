"""The training's command line (tyro over DQNConfig): every bad setting refused in plain words, exit
status 2; a resume keeps the run's configuration."""

from __future__ import annotations

import dataclasses
import re

import pytest

from signal_marl import ConfigurationError, training
from signal_marl.cli import main
from signal_marl.training import command_line, load_checkpoint, save_checkpoint
from tests.conftest import copy_run


def said(capsys) -> str:
    """What the command printed on stderr, on one line (tyro draws its errors in wrapped boxes)."""
    return re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", capsys.readouterr().err))


def test_flags_set_every_field_and_bools_take_a_value():
    command = training.parse_command(
        ["--out", "runs/x", "--episodes", "20", "--compile", "False", "--replay-start", "300",
         "--hidden", "64", "64", "--reward", "time-loss", "--decision_s", "None",
         "--train_range_veh_h", "100", "900"]
    )  # fmt: skip
    config = command.config
    assert (str(command.out), command.resume, command.restart) == ("runs/x", False, False)
    assert (config.episodes, config.compile, config.replay_start, config.hidden) == (20, False, 300, (64, 64))
    assert (config.reward, config.decision_s, config.train_range_veh_h) == ("time-loss", None, (100.0, 900.0))
    assert config == dataclasses.replace(training.make_config("default"), episodes=20, compile=False,
                                         replay_start=300, hidden=(64, 64), reward="time-loss",
                                         decision_s=None, train_range_veh_h=(100.0, 900.0))  # fmt: skip
    paper = training.parse_command(["--preset", "paper"]).config  # the preset's defaults
    assert paper == training.make_config("paper") and not paper.double_dqn


def test_a_folder_that_holds_a_run_is_refused_without_resume(trained, capsys):
    out, _, _ = trained
    before = {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()}
    with pytest.raises(SystemExit) as exit_info:
        training.main(["--out", str(out), "--episodes", "1"])
    assert exit_info.value.code == 2 and "holds a training run already" in said(capsys)
    assert {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()} == before


@pytest.mark.parametrize(
    ("flags", "message"),
    [(["--lrate", "0.1"], "Unrecognized options: --lrate"), (["--gama", "0.9"], "Perhaps you meant: --gamma"),
     (["--gamma", "2"], "gamma must lie in"),
     (["--double_dqn", "maybe"],
      "invalid choice 'maybe' for argument '--double_dqn'. Expected one of ('True', 'False')"),
     (["--gamma", "abc"], "Error parsing --gamma: could not convert string to float: 'abc'"),
     (["--hidden"], "hidden must be one or more layer widths >= 1, got ()"),
     (["--lr", "0"], "lr must be > 0"), (["--reward_scale", "-1"], "reward_scale must be > 0"),
     (["--buffer_size", "10000"], "replay_start (15000) must lie in [0, buffer_size (10000)]"),
     (["--loss_function", "huber"], "Expected one of ('l1', 'l2', 'smooth_l1')"),
     (["--demand", "morning"], "Expected one of ('train', 'train-hours')"),
     (["--eps_end", "2"], "need 0 <= eps_end <= eps_start"),
     (["--preset", "best"], "argument --preset: invalid choice: 'best'"),
     (["--reward", "speed"], "unknown reward 'speed'"),
     (["--observation", "camera"], "observation must be one of"),
     (["--train_range_veh_h", "900", "100"], "train_range_veh_h must satisfy 0 <= low <= high"),
     (["--validation_periods", "dawn"], "validation_periods: unknown period 'dawn' for douglas-70th-v0"),
     (["--validation_periods"], "validation_periods: no period to evaluate"),
     (["--validation_seeds"], "validation_seeds must name one or more seeds, got []"),
     (["--validation_seeds", "20000", "-1"], "validation_seeds: seeds must be whole numbers >= 0, got -1"),
     (["--validation_seeds", "3", "20000"], "validation_seeds [3] lie among the run's training seeds 0-1001 "
      "(seed 0, 500 episodes, 2 collector workers): choose validation seeds outside them"),
     (["--resume", "--restart"], "resume continues the run in the folder and restart removes it: give one")],
)  # fmt: skip
def test_a_bad_setting_is_refused_in_plain_words(flags, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        training.main(["--out", str(tmp_path / "run"), *flags])
    assert exit_info.value.code == 2 and message in said(capsys)
    assert not (tmp_path / "run").exists()


def test_an_unknown_scenario_or_too_long_a_run_is_refused_in_plain_words(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        training.main(["--out", str(tmp_path / "run"), "--scenario", "douglas-70th-v9"])
    assert exit_info.value.code == 2 and "no scenario 'douglas-70th-v9' is registered" in said(capsys)
    # 10,000 episodes of seed 0 on two workers reach demand seed 20000, the validation's
    assert main(["reproduce", "--out", str(tmp_path / "rep"), "--episodes", "10000"]) == 2
    assert "validation_seeds [20000] lie among the run's training seeds 0-20001" in said(capsys)
    assert not (tmp_path / "run").exists() and not (tmp_path / "rep").exists()


def test_a_resume_refuses_settings_other_than_the_runs_own(trained, tmp_path, capsys):
    out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    before = {path.name: path.read_bytes() for path in copy.iterdir()}
    for flags, named in [
        (["--lr", "0.0005"], "lr=0.001 (given 0.0005)"),
        (["--preset", "paper"], "preset='default' (given 'paper')"),
        (["--seed", "1"], "seed=0 (given 1)"), (["--hidden", "8"], "hidden=(32, 16) (given (8,))"),
    ]:  # fmt: skip
        with pytest.raises(SystemExit) as exit_info:
            training.main(["--out", str(copy), "--resume", *flags])
        error = said(capsys)
        assert (
            exit_info.value.code == 2 and named in error and "a resumed run keeps its configuration" in error
        )
    assert {path.name: path.read_bytes() for path in copy.iterdir()} == before
    # the run's own settings, spelled out, are no conflict (the run has its 2 episodes: kept as it is)
    assert training.main(["--out", str(copy), "--resume", "--seed", "0", "--hidden", "32", "16"]) == 0
    from signal_marl.report import reproduce

    (tmp_path / "rep").mkdir()
    copy.rename(tmp_path / "rep" / "training")
    with pytest.raises(ConfigurationError, match="preset='default' \\(given 'paper'\\)"):
        reproduce(tmp_path / "rep", preset="paper", seeds="10000", progress=False, resume=True)


def test_a_resume_takes_the_runs_own_scenario_and_settings(trained, tmp_path, monkeypatch):
    out, _, _ = trained
    state = load_checkpoint(out / "checkpoint.pt")
    state["scenario"] = "arterial-3-v0"  # a corridor run, resumed without naming its scenario
    state["config"] = {**state["config"], "scenario": "arterial-3-v0", "buffer_size": 1000}
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", state)
    seen = []
    monkeypatch.setattr(
        command_line,
        "train",
        lambda config, out, resume, restart: seen.append(config) or out / "checkpoint.pt",
    )
    assert (
        training.main(
            ["--out", str(tmp_path / "run"), "--resume", "--episodes", "4", "--buffer_size", "1000"]
        )
        == 0
    )
    (config,) = seen
    stored = training.checkpoint_config(tmp_path / "run" / "checkpoint.pt")
    assert config == dataclasses.replace(stored, episodes=4) and config.scenario == "arterial-3-v0"
    assert (config.replay_start, config.buffer_size) == (200, 1000)  # the run's, not the preset's 15,000
    # reproduce --resume too: the run's scenario unless another is named, which is refused
    from signal_marl import report

    rep = tmp_path / "rep"
    (rep / "training").mkdir(parents=True)
    (rep / "training" / "checkpoint.pt").write_bytes((tmp_path / "run" / "checkpoint.pt").read_bytes())

    class Trained(Exception):
        pass

    def train(config, out, resume, progress):
        seen.append(config)
        raise Trained

    monkeypatch.setattr(training, "train", train)
    with pytest.raises(Trained):
        report.reproduce(rep, seeds="10000", progress=False, resume=True)
    assert seen[-1].scenario == "arterial-3-v0" and seen[-1].episodes == stored.episodes
    with pytest.raises(ConfigurationError, match="scenario='arterial-3-v0' \\(given 'douglas-70th-v0'\\)"):
        report.reproduce(rep, scenario="douglas-70th-v0", seeds="10000", progress=False, resume=True)
    assert len(seen) == 2


def test_the_set_of_before_is_answered_with_the_flags_that_replace_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        training.main(["--out", str(tmp_path), "--set", "lr=0.0005", "hidden=[64,64]", "compile=false",
                       'observation="radar"', "decision_s=null", "--episodes", "3"])  # fmt: skip
    assert exit_info.value.code == 2
    assert (
        f"--set is gone: every setting has a flag of its own; use --out {tmp_path} --lr 0.0005 "
        "--hidden 64 64 --compile False --observation radar --decision_s None --episodes 3" in said(capsys)
    )
    assert list(tmp_path.iterdir()) == []
