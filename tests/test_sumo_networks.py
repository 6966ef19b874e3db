"""Networks a user brings: sumo-rl's and RESCO's, straight from their ``.sumocfg``: PettingZoo's
conformance tests on a short episode, SUMO's shown states checked every second under random actions,
and determinism."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import signal_marl
from tests.sumo_networks import NETWORKS, check_link_rules, sumocfg
from tests.test_safety import record_signal_states, topologies_by_agent


@pytest.mark.parametrize("action", ["keep-change", "phase"])
@pytest.mark.parametrize("name", NETWORKS)
def test_parallel_api(name, action, make_env):
    parallel_api_test(make_env(sumocfg(name), duration_s=120, action=action), num_cycles=100)


def test_phase_choice_gives_each_agent_its_own_phases(make_env):
    env = make_env(sumocfg("cologne8"), action="phase", duration_s=120)
    _, infos = env.reset(seed=0)
    sizes = {agent: env.action_space(agent).n for agent in env.agents}
    assert sizes == {agent: len(env.phase_lanes[agent]) for agent in env.agents}
    assert len(set(sizes.values())) > 1  # heterogeneous signals
    for agent, info in infos.items():
        mask = info["action_mask"]
        assert len(mask) == sizes[agent]
        assert list(mask) == (
            [1] * sizes[agent] if info["due"] else [int(k == 0) for k in range(sizes[agent])]
        )


@pytest.mark.parametrize("name", NETWORKS)
def test_aec_api(name):
    env = signal_marl.env(sumocfg(name), duration_s=60)
    try:
        api_test(env, num_cycles=30)
    finally:
        env.close()


def random_run(env, seed: int) -> list:
    """A run under random actions drawn from ``seed``: each step's observations and rewards."""
    rng = np.random.default_rng(seed)
    observations, _ = env.reset(seed=seed)
    trajectory = [observations]
    while env.agents:
        actions = {agent: int(rng.integers(env.action_space(agent).n)) for agent in env.agents}
        observations, rewards, _, _, _ = env.step(actions)
        trajectory.append((observations, rewards))
    return trajectory


@pytest.mark.parametrize("action", ["keep-change", "phase"])
@pytest.mark.parametrize("name", NETWORKS)
def test_random_actions_keep_every_safety_rule(name, action, make_env):
    env = make_env(sumocfg(name), duration_s=400, action=action)
    states = record_signal_states(env)
    random_run(env, seed=3)
    assert env.time_s == 400
    for agent, topology in topologies_by_agent(env).items():
        assert len(states[agent]) == 400
        check_link_rules(states[agent], topology, env.timings)
        assert len(env._controllers[agent].greens) >= 4, f"{agent} hardly changed under random actions"


@pytest.mark.parametrize("name", NETWORKS)
def test_same_seed_same_trajectory(name):
    env = signal_marl.parallel_env(sumocfg(name), duration_s=300)
    try:
        first, second, other = (random_run(env, seed) for seed in (11, 11, 12))
    finally:
        env.close()
    assert len(first) == len(second) > 20

    def same(a, b) -> bool:
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        if isinstance(a, tuple):
            return all(same(x, y) for x, y in zip(a, b, strict=True))
        return np.array_equal(a, b)

    assert all(same(a, b) for a, b in zip(first, second, strict=True))
    assert not all(same(a, b) for a, b in zip(first, other, strict=False))
