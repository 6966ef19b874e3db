"""Shared fixtures: every environment a test opens is closed, even when the test fails; helpers for
processes and for the training recipe's tests."""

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


def tiny_config(recipe, **overrides):
    """Two episodes of the default preset, learning early, collected in process, uncompiled,
    validating (when ``validate_every`` asks it) on the morning alone."""
    base = {"episodes": 2, "replay_start": 200, "frames_per_batch": 64, "collector_workers": 0,
            "checkpoint_every": 1, "eps_steps": 500, "compile": False,
            "validation_periods": ("morning",)}  # fmt: skip
    return recipe.make_config("default", **{**base, **overrides})


def rows(path: Path) -> list[dict]:
    """The rows of a CSV file with a header."""
    with open(path) as handle:
        return list(csv.DictReader(handle))
