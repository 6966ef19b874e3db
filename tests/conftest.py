"""Shared fixtures: every environment a test opens is closed, even when the test fails; helpers for
processes and for the training's tests (a tiny configuration, a tiny trained run)."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium
import pytest

import signal_marl
from benchmarks.orphaned_workers import children, running

__all__ = ["children", "rows", "run_episode", "running", "tiny_config"]


def closing_factory(make, default_id: str):
    """A factory ``factory(id=default_id, **kwargs)`` over ``make``, and the list of what it opened."""
    opened = []

    def factory(env_id: str = default_id, **kwargs):
        env = make(env_id, **kwargs)
        opened.append(env)
        return env

    return factory, opened


@pytest.fixture
def make_env():
    """Factory ``make_env(scenario_id, **overrides)`` whose environments are closed after the test."""
    factory, opened = closing_factory(signal_marl.parallel_env, "douglas-70th-v0")
    yield factory
    for env in opened:
        env.close()


@pytest.fixture
def make_gym():
    """Factory ``make_gym(gymnasium_id, **kwargs)`` (``gymnasium.make``) closing its environments after the
    test."""
    factory, opened = closing_factory(gymnasium.make, "signal_marl/douglas-70th-v0")
    yield factory
    for env in opened:
        env.close()


def run_episode(env, policy, seed: int = 0, max_steps: int | None = None):
    """Run ``policy(obs, infos) -> actions`` and return the list of (obs, rewards, infos) per step."""
    observations, infos = env.reset(seed=seed)
    trajectory = [(observations, {}, infos)]
    steps = 0
    while env.agents and (max_steps is None or steps < max_steps):
        observations, rewards, _, _, infos = env.step(policy(observations, infos))
        trajectory.append((observations, rewards, infos))
        steps += 1
    return trajectory


def tiny_config(**overrides):
    """Two episodes of the default preset, learning early, collected in process, uncompiled,
    validating (when ``validate_every`` asks it) on the morning alone."""
    from signal_marl.training import make_config

    base = {"episodes": 2, "replay_start": 200, "frames_per_batch": 64, "collector_workers": 0,
            "checkpoint_every": 1, "eps_steps": 500, "compile": False,
            "validation_periods": ("morning",)}  # fmt: skip
    return make_config("default", **{**base, **overrides})


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """A compiled tiny run validated after each episode, checkpointed only with a new best policy and
    at its end: its folder, the policy it returned and its saves (file name, episodes)."""
    from signal_marl.training import run

    out = tmp_path_factory.mktemp("dqn")
    saves = []

    def recorded(write):
        def save(path, payload):
            saves.append((Path(path).name, payload.get("counters", {}).get("episodes")))
            write(path, payload)

        return save

    config = tiny_config(validate_every=1, checkpoint_every=10, compile=True)
    with pytest.MonkeyPatch.context() as patch:
        for name in ("save_checkpoint", "save_keeping_previous"):
            patch.setattr(run, name, recorded(getattr(run, name)))
        checkpoint = run.train(config, out, progress=False)
    return out, checkpoint, saves


def copy_run(out: Path, folder: Path) -> Path:
    """A copy of the run in ``out`` (its checkpoint, replay buffer and log) in ``folder``."""
    folder.mkdir()
    for name in ("checkpoint.pt", "replay.pt", "training.csv"):
        (folder / name).write_bytes((out / name).read_bytes())
    return folder


def rows(path: Path) -> list[dict]:
    """The rows of a CSV file with a header."""
    with open(path) as handle:
        return list(csv.DictReader(handle))
