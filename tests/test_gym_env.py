"""Gymnasium's single-agent API on the one-signal scenarios: registration on import, ``make`` with
overrides, the action mask in the info or the observation, Gymnasium's own checker, and the refusal
of a scenario of several signals."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import signal_marl
from signal_marl.errors import ConfigurationError
from tests.sumo_networks import sumocfg

DOUGLAS = "signal_marl/douglas-70th-v0"


def test_importing_the_package_registers_every_scenario_and_starts_nothing():
    script = (
        "import sys, gymnasium, signal_marl\n"
        "ids = sorted(k for k in gymnasium.registry if k.startswith('signal_marl/'))\n"
        "print(ids, 'libsumo' in sys.modules, 'signal_marl.gym_env' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    expected = sorted(
        ["signal_marl/Scenario-v0", *(f"signal_marl/{i}" for i in signal_marl.registered_ids())]
    )
    assert out.strip() == f"{expected} False False"


def test_steps_with_the_mask_in_the_info_and_the_papers_step_lengths(make_gym):
    env = make_gym(demand="evening", duration_s=300)
    assert env.unwrapped.core.config.demand == "evening"  # make's keyword arguments are overrides
    observation, info = env.reset(seed=3)
    assert observation in env.observation_space and info["time_s"] == 10.0
    steps = 0
    while True:
        mask = info["action_mask"]
        # one agent: every step is a decision, so both actions are always allowed (min green is
        # served inside the 15 s change step)
        assert mask.dtype == np.int8 and mask.tolist() == [1, 1] and info["due"] == 1.0
        action = int(steps % 4 == 0)
        before = info["time_s"]
        observation, reward, terminated, truncated, info = env.step(action)
        steps += 1
        assert observation in env.observation_space and isinstance(reward, float) and not terminated
        if truncated:
            break
        assert info["time_s"] - before == (15.0 if action else 3.0)
    assert info["time_s"] == 300.0 and info["due"] == 0.0


def test_the_mask_in_the_observation_is_the_infos(make_gym):
    env = make_gym(mask_in_observation=True, duration_s=120)
    assert isinstance(env.observation_space, gymnasium.spaces.Dict)
    observation, info = env.reset(seed=0)
    for action in (1, 0, 0, 1):
        assert observation in env.observation_space
        assert np.array_equal(observation["action_mask"], info["action_mask"])
        observation, _, _, _, info = env.step(action)
    assert observation["observation"].shape == (11,)


@pytest.mark.parametrize(
    ("gym_id", "kwargs"),
    [
        (DOUGLAS, {}),
        (DOUGLAS, {"mask_in_observation": True}),
        ("signal_marl/douglas-70th-turns-v0", {"action": "phase"}),
    ],
)
def test_gymnasiums_env_checker_passes(make_gym, gym_id, kwargs):
    env = make_gym(gym_id, duration_s=120, **kwargs)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space maximum value is infinity")
        check_env(env.unwrapped, skip_render_check=True)  # "human" needs a display: checked below


def test_the_gymnasium_env_renders_frames(make_gym):
    env = make_gym(DOUGLAS, duration_s=60, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert env.unwrapped.metadata["render_modes"] == signal_marl.SignalParallelEnv.metadata["render_modes"]


@pytest.mark.parametrize("scenario_id", ["arterial-3-v0", "grid-3x3-v0"])
def test_a_scenario_of_several_signals_is_refused_with_the_pettingzoo_api_named(scenario_id):
    with pytest.raises(ConfigurationError) as info:
        gymnasium.make(f"signal_marl/{scenario_id}")
    message = str(info.value)
    assert f"signal_marl.parallel_env({scenario_id!r})" in message
    assert "signal_marl/douglas-70th-v0" in message  # what gymnasium.make does serve


def test_a_scenario_registered_later_gets_its_id_and_loses_it_when_unregistered(make_gym):
    copy = dataclasses.replace(signal_marl.spec("douglas-70th-v0"), id="my-copy-v0")
    signal_marl.register(copy)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # registering again replaces the id without a warning
            signal_marl.register(copy, replace=True)
        env = make_gym("signal_marl/my-copy-v0", duration_s=30)
        assert env.unwrapped.core.scenario is copy
        assert env.reset(seed=0)[1]["time_s"] == 10.0
    finally:
        signal_marl.unregister("my-copy-v0")
    assert "signal_marl/my-copy-v0" not in gymnasium.registry


def test_a_sumocfg_runs_through_the_scenario_id(make_gym):
    env = make_gym("signal_marl/Scenario-v0", scenario=str(sumocfg("single-intersection")), duration_s=60)
    _, info = env.reset(seed=0)
    _, _, _, truncated, info = env.step(1)
    assert info["time_s"] == 25.0 and not truncated


def test_mask_in_observation_must_be_true_or_false():
    with pytest.raises(ConfigurationError, match="mask_in_observation must be True or False, got 'yes'"):
        gymnasium.make(DOUGLAS, mask_in_observation="yes")
