"""A training run: it trains, checkpoints, validates and resumes; the same seed gives the same
losses; a checkpoint loads as a controller."""

from __future__ import annotations

import dataclasses
import sys
import types

import pytest
import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer

import signal_marl
from signal_marl import ConfigurationError, training
from signal_marl.cli import main
from signal_marl.runner import controller_context, run_one
from signal_marl.training import (
    DQNController,
    TrainingLog,
    collector,
    environment,
    load_checkpoint,
    save_checkpoint,
    seeds,
)
from tests.conftest import copy_run, rows, tiny_config


def test_a_tiny_run_writes_a_checkpoint_that_loads_and_evaluates(trained):
    out, checkpoint, _ = trained
    payload = load_checkpoint(out / "checkpoint.pt", "douglas-70th-v0")
    assert payload["counters"]["episodes"] == 2
    assert payload["counters"]["updates"] > 0
    assert (out / "training_curve.png").stat().st_size > 10_000
    log = rows(out / "training.csv")
    assert [int(r["episode"]) for r in log] == [1, 2]
    # Validated after each episode on the real periods; the best policy is the one returned.
    delays = [float(r["validation_delay_s"]) for r in log]
    assert all(0 < d < 3600 for d in delays)
    assert checkpoint == out / "best.pt"
    best = load_checkpoint(checkpoint)
    assert best["counters"]["best_validation_delay_s"] == min(delays)
    assert best["counters"]["episodes"] == 1 + delays.index(min(delays))
    assert not (out / "validation.pt").exists()
    record = run_one(DQNController(checkpoint, "douglas-70th-v0"), "douglas-70th-v0", "0800", seed=0)
    s = record.summary
    assert s["controller"] == "dqn" and s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"]


def test_cli_run_simulates_an_hour_under_a_checkpoint(trained, capsys):
    _, checkpoint, _ = trained
    assert main(["run", "--controller", "dqn", "--checkpoint", str(checkpoint), "--demand", "0800"]) == 0
    printed = capsys.readouterr().out
    assert "controller=dqn" in printed and "mean delay" in printed
    assert main(["run", "--controller", "dqn", "--demand", "0800"]) == 2
    assert "controller 'dqn' needs a checkpoint" in capsys.readouterr().err


def test_the_dqn_controller_takes_max_out_from_its_checkpoint(trained, tmp_path):
    _, checkpoint, _ = trained
    payload = load_checkpoint(checkpoint)
    assert DQNController(checkpoint).max_out is True  # the default preset's
    payload["config"]["max_out"] = False
    save_checkpoint(tmp_path / "no_max_out.pt", payload)
    assert DQNController(tmp_path / "no_max_out.pt").max_out is False
    del payload["config"]["max_out"]  # a checkpoint from before the setting: no max-out
    save_checkpoint(tmp_path / "older.pt", payload)
    assert DQNController(tmp_path / "older.pt").max_out is False


def test_a_planner_over_a_checkpoint_plans_with_its_policy(trained, tmp_path):
    from signal_marl.evaluation import resolve_controllers

    _, checkpoint, _ = trained
    [planner] = resolve_controllers("clairvoyant-time-loss-over-dqn", checkpoint, "douglas-70th-v0")
    assert isinstance(planner.base, DQNController) and planner.name == "clairvoyant-time-loss-over-dqn"
    assert (planner.observation, planner.max_out) == ("extended", True)  # the default preset's
    with pytest.raises(ConfigurationError, match="trained on 'douglas-70th-v0', not 'arterial-3-v0'"):
        resolve_controllers("clairvoyant-over-dqn", checkpoint, "arterial-3-v0")
    payload = load_checkpoint(checkpoint)
    payload["config"]["decision_s"] = None  # the paper preset's 3 s steps
    save_checkpoint(tmp_path / "paper.pt", payload)
    with pytest.raises(ConfigurationError, match="must decide every second"):
        resolve_controllers("clairvoyant-over-dqn", tmp_path / "paper.pt")


def test_a_tiny_run_trains_the_shared_policy_of_a_corridor(tmp_path):
    config = tiny_config(scenario="arterial-3-v0", episodes=1, replay_start=300)
    checkpoint = training.train(config, tmp_path, progress=False)
    payload = load_checkpoint(checkpoint, "arterial-3-v0")
    assert payload["agents"] == ["J1", "J2", "J3"] and payload["counters"]["updates"] > 0
    record = run_one(DQNController(checkpoint, "arterial-3-v0"), "arterial-3-v0", "0800", seed=0)
    s = record.summary
    assert s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"] and s["arrived"] > 0


def test_with_collector_workers_the_validation_runs_in_the_learner(monkeypatch, tmp_path):
    evaluate, validations = signal_marl.evaluate, []

    def spied(*args, **kwargs):
        validations.append((kwargs["workers"], kwargs["periods"], kwargs["seeds"]))
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(signal_marl, "evaluate", spied)
    config = tiny_config(episodes=1, collector_workers=1, validate_every=1, validation_seeds=[20001])
    checkpoint = training.train(config, tmp_path, progress=False)
    # the learner's process runs no simulation of its own, so the validation can use it; on the
    # configuration's periods and seeds
    assert validations == [(0, ("morning",), (20001,))] and checkpoint == tmp_path / "best.pt"
    logged = float(rows(tmp_path / "training.csv")[0]["validation_delay_s"])
    again = evaluate("dqn", "douglas-70th-v0", periods="morning", seeds="20001", workers=0, progress=False,
                     checkpoint=checkpoint)  # fmt: skip
    (run,) = again.summary  # one run: the morning's two hours
    assert logged == run["mean_delay_s"]


def test_the_same_seed_gives_the_same_losses(trained, tmp_path):
    out, checkpoint, _ = trained
    state = torch.get_rng_state()
    DQNController(checkpoint)  # as a validation loads it: the learner's random numbers are untouched
    assert torch.equal(torch.get_rng_state(), state)
    # so the fixture's run, validated after every episode, learns as one that never validates
    training.train(tiny_config(compile=True), tmp_path, progress=False)
    first, again = rows(out / "training.csv"), rows(tmp_path / "training.csv")
    assert [r["loss"] for r in first] == [r["loss"] for r in again]
    assert [r["return"] for r in first] == [r["return"] for r in again]
    other = tmp_path / "other"
    training.train(tiny_config(seed=1, compile=True), other, progress=False)
    assert [r["return"] for r in rows(other / "training.csv")] != [r["return"] for r in first]


def test_a_resume_whose_workers_ran_ahead_into_the_validation_seeds_is_refused(trained, tmp_path):
    out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    state = load_checkpoint(copy / "checkpoint.pt")
    state["config"] = {**state["config"], "validation_seeds": [10]}  # beyond what 4 episodes reach afresh
    state["counters"] = {**state["counters"], "next_episode": 8}  # but its worker had reached index 8
    save_checkpoint(copy / "checkpoint.pt", state)
    longer = dataclasses.replace(training.checkpoint_config(copy / "checkpoint.pt"), episodes=4)
    assert seeds.validation_overlap(longer) == ""  # indices 0-4 from the start
    with pytest.raises(ConfigurationError, match=r"validation_seeds \[10\] lie among .* seeds 0-10 "):
        training.train(training.make_config("default", episodes=4), copy, resume=True, progress=False)
    assert load_checkpoint(copy / "checkpoint.pt")["counters"] == state["counters"]  # untouched


def test_resume_continues_with_identical_counters_and_weights(trained, tmp_path, monkeypatch):
    out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    before = load_checkpoint(copy / "checkpoint.pt")
    # the batch that ended episode 2 may have begun episode index 2: it counts as reached
    assert before["counters"]["next_episode"] in (2, 3)
    first_episodes = []
    factory = training.env_factory
    for module in (environment, collector):  # the probe's and the collector's
        monkeypatch.setattr(
            module,
            "env_factory",
            lambda config, first=0, *rest: (first_episodes.append(first), factory(config, first, *rest))[1],
        )
    assert training.main(["--out", str(copy), "--resume"]) == 0  # its own 2 episodes, not the preset's 500
    same = load_checkpoint(copy / "checkpoint.pt")
    assert same["counters"] == before["counters"]
    for key, value in before["policy"].items():
        assert torch.equal(value, same["policy"][key]), key
    assert training.main(["--out", str(copy), "--resume", "--episodes", "3"]) == 0
    after = load_checkpoint(copy / "checkpoint.pt")
    assert after["counters"]["episodes"] == 3
    # the probe, then the collector from the first episode no batch had reached: no demand twice
    assert first_episodes == [0, before["counters"]["next_episode"]]
    assert after["counters"]["next_episode"] > before["counters"]["next_episode"]
    assert after["counters"]["frames"] > before["counters"]["frames"]
    log = rows(copy / "training.csv")
    assert [int(r["episode"]) for r in log] == [1, 2, 3]
    # the replay buffer came back with the checkpoint, so learning went on at once (one update per
    # 3 frames) rather than after refilling replay_start (200) frames
    frames, updates = (int(log[2][key]) - int(log[1][key]) for key in ("frames", "updates"))
    assert abs(updates - frames / 3) <= 1
    # the optimiser went on from its saved state: Adam's step count is the whole run's
    steps = [float(state["optimiser"]["state"][0]["step"]) for state in (before, after)]
    assert steps == [before["counters"]["updates"], after["counters"]["updates"]] and steps[1] > steps[0]


def test_a_resume_after_a_hard_kill_redoes_the_episodes_its_checkpoint_lacks(trained, tmp_path, monkeypatch):
    out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    writers, steps = [], set()  # TensorBoard, installed or not: a stand-in records its use

    class SummaryWriter:
        def __init__(self, log_dir, purge_step=None):
            writers.append((log_dir, purge_step))

        def add_scalar(self, tag, value, step):
            steps.add(step)

        def close(self):
            writers.append("closed")

    monkeypatch.setitem(
        sys.modules, "torch.utils.tensorboard", types.SimpleNamespace(SummaryWriter=SummaryWriter)
    )
    logged = (copy / "training.csv").read_text()
    with open(copy / "training.csv", "a") as handle:  # killed after logging episodes 3 and 4, unsaved
        handle.write("3,9999,1,-1,1,1,0.1,1,,1\n4,9999,1,-1,1,1,0.1,1,,1\n")
    assert training.main(["--out", str(copy), "--resume", "--episodes", "3"]) == 0
    log = rows(copy / "training.csv")
    assert [int(r["episode"]) for r in log] == [1, 2, 3] and log[2]["frames"] != "9999"
    assert (copy / "training.csv").read_text().startswith(logged)
    assert load_checkpoint(copy / "checkpoint.pt")["counters"]["episodes"] == 3
    # its logs of episode 3 on are purged, at the steps it logs them at: the episodes' numbers
    assert writers == [(str(copy / "tensorboard"), 3), "closed"] and steps == {3}
    (tmp_path / "fresh").mkdir()
    TrainingLog(tmp_path / "fresh")  # a run from the start purges nothing
    assert writers[-1] == (str(tmp_path / "fresh" / "tensorboard"), None)


def test_a_new_best_policy_is_saved_with_a_checkpoint(trained):
    out, _, saves = trained  # validated at episodes 1 and 2, periodic checkpoints every 10 episodes
    assert load_checkpoint(out / "checkpoint.pt")["config"]["checkpoint_every"] > 2  # so none between
    bests = [episodes for name, episodes in saves if name == "best.pt"]
    assert bests and bests[0] == 1  # the first validation is a new best
    for episode in bests:  # each followed by the run's checkpoint of that episode, before the next one
        after = saves[saves.index(("best.pt", episode)) + 1 :]
        assert next(e for name, e in after if name == "checkpoint.pt") == episode


def test_a_resume_without_its_replay_buffer_says_it_starts_empty(trained, tmp_path, capsys):
    out, _, _ = trained
    frames = load_checkpoint(out / "checkpoint.pt")["counters"]["frames"]
    saved = load_checkpoint(out / "replay.pt", holds="buffer")
    assert saved["frames"] == frames
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000))
    training.restore_replay(buffer, out / "replay.pt", "douglas-70th-v0", frames)
    assert 0 < len(buffer) == saved["buffer"]["_storage"]["_len"] and capsys.readouterr().err == ""
    for path, checkpoint_frames, reason in [
        (tmp_path / "replay.pt", frames, "does not exist"),
        (out / "replay.pt", frames + 64, f"buffer of frame {frames}, not the checkpoint's {frames + 64}"),
    ]:  # fmt: skip
        empty = ReplayBuffer(storage=LazyTensorStorage(100_000))
        training.restore_replay(empty, path, "douglas-70th-v0", checkpoint_frames)
        err = capsys.readouterr().err
        assert len(empty) == 0 and "resuming with an empty replay buffer" in err and reason in err


def test_a_phase_choice_policy_trains_on_the_turns_scenario_and_chooses_phases(tmp_path):
    config = tiny_config(episodes=1, scenario="douglas-70th-turns-v0", action="phase",
                         validation_periods=("morning",), compile=False)  # fmt: skip
    checkpoint = training.train(config, tmp_path, progress=False)
    payload = load_checkpoint(checkpoint, "douglas-70th-turns-v0")
    assert payload["num_actions"] == 8 and payload["num_phases"] == 8
    controller = DQNController(checkpoint, "douglas-70th-turns-v0")
    assert controller.action == "phase"
    env = signal_marl.parallel_env("douglas-70th-turns-v0", demand="0700", action="phase", duration_s=300,
                                   observation=controller.observation, timings=signal_marl.Timings(
                                       decision_s=1, max_out=True))  # fmt: skip
    try:
        observations, infos = env.reset(seed=0)
        controller.reset(controller_context(env))
        chosen = set()
        while env.agents:
            actions = controller.act(observations, infos)
            assert infos["C"]["action_mask"][actions["C"]], "a masked phase was chosen"
            if not infos["C"]["due"]:
                assert actions["C"] == int(infos["C"]["phase"])  # not due: keep
            chosen.add(actions["C"])
            observations, _, _, _, infos = env.step(actions)
    finally:
        env.close()
    assert chosen <= set(range(8))
    with pytest.raises(ValueError, match="mirror symmetry holds for keep / change"):
        training.make_config("default", action="phase", mirror=True)
