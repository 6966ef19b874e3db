"""PettingZoo's own conformance tests on every registered scenario, and the multi-agent API they check
in part: state(), due_agents_only (also through TorchRL's wrapper), the seed test's backend, pickling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test, state_test

import signal_marl
from signal_marl.errors import ActionError, ConfigurationError, EnvStateError, SimulationError
from tests.conftest import run_episode

SCENARIOS = signal_marl.registered_ids()


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_parallel_api(scenario_id, make_env):
    parallel_api_test(make_env(scenario_id), num_cycles=300)


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_aec_api(scenario_id):
    env = signal_marl.env(scenario_id)
    try:
        api_test(env, num_cycles=100)
    finally:
        env.close()


# The seed tests run two environments side by side in one process: libsumo allows one simulation per
# process, so they use the traci backend (libsumo determinism across processes is tested elsewhere).
@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_parallel_seed(scenario_id):
    parallel_seed_test(lambda: signal_marl.parallel_env(scenario_id, backend="traci"), num_cycles=50)


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_aec_seed(scenario_id):
    seed_test(lambda: signal_marl.env(scenario_id, backend="traci"), num_cycles=50)


def test_the_seed_test_on_the_default_backend_is_refused_naming_traci(make_env):
    """``parallel_seed_test`` keeps two environments live and steps them in turn; libsumo holds one
    simulation per process (a second ``start`` would silently replace the first), so the second
    ``reset`` is refused, naming the backend that passes the test (``test_parallel_seed``)."""
    with pytest.raises(SimulationError, match="backend='traci'"):
        parallel_seed_test(lambda: make_env(duration_s=60), num_cycles=5)


# ------------------------------------------------------------------------------------------ state()


def test_state_is_every_agents_observation_then_its_signal_now(make_env):
    env = make_env("arterial-3-v0", duration_s=300)
    assert env.state_space is env.state_space and env.state_space.shape == (3 * (11 + 2 + 3),)
    with pytest.raises(EnvStateError, match="reset"):
        env.state()
    observations, _ = env.reset(seed=0)
    at_reset = [[*observations[a], 1, 0, 10, 0, 0] for a in ("J1", "J2", "J3")]  # phase 0, 10 s green, due
    assert np.array_equal(env.state(), np.concatenate(at_reset))
    for _ in range(30):  # keep every green to t = 100 s: the detectors have seen traffic
        before, *_ = env.step(dict.fromkeys(env.agents, 0))
    assert env.time_s == 100 and before["J1"][:8].sum() > 0
    observations, *_ = env.step({"J1": 1, "J2": 0, "J3": 0})  # t = 103 s: J1 in yellow, J2 and J3 due
    state = env.state()
    assert state.dtype == np.float32 and state in env.state_space
    # J1 changed at 100 s: its last decision's observation, phase 1 next, no green yet, in transition,
    # due at 100 + 4 + 1 + 10 = 115 s
    assert np.array_equal(observations["J1"], before["J1"])
    assert np.array_equal(state[:16], [*before["J1"], 0, 1, 0, 1, 115 - 103])
    for k, agent in ((1, "J2"), (2, "J3")):  # phase 0 green for 103 s, due now
        assert np.array_equal(state[16 * k : 16 * (k + 1)], [*observations[agent], 1, 0, 103, 0, 0])


@pytest.mark.parametrize("scenario_id", ["douglas-70th-v0", "arterial-3-v0"])
def test_pettingzoos_state_test(scenario_id):
    aec, parallel = (
        signal_marl.env(scenario_id, duration_s=300),
        signal_marl.parallel_env(
            scenario_id,
            duration_s=300,
            backend="traci",  # the two run side by side
        ),
    )
    try:
        state_test(aec, parallel, num_cycles=20)
    finally:
        aec.close()
        parallel.close()


# ------------------------------------------------------------------------------- due_agents_only


def desynchronising_policy(observations, infos):
    """Each agent changes at its own rhythm (by its number), so the agents fall out of step."""
    return {a: int((infos[a]["time_s"] + 5 * int(a[1:])) % 7 < 3) for a in observations}


def test_due_agents_only_shows_the_due_agents_of_the_same_run(make_env):
    env = make_env("arterial-3-v0", duration_s=300)
    full = run_episode(env, desynchronising_policy, seed=5)
    env.close()  # libsumo runs one simulation at a time
    due_only = make_env("arterial-3-v0", duration_s=300, due_agents_only=True)
    observations, infos = due_only.reset(seed=5)
    assert sorted(observations) == due_only.agents == ["J1", "J2", "J3"]  # all due at the start
    totals = dict.fromkeys(due_only.possible_agents, 0.0)
    partial_steps = 0
    for step, (full_obs, full_rewards, full_infos) in enumerate(full[1:], start=1):
        actions = desynchronising_policy(observations, infos)
        observations, rewards, terminations, truncations, infos = due_only.step(actions)
        last = step == len(full) - 1
        due = sorted(a for a in full_infos if full_infos[a]["due"] or last)
        partial_steps += len(due) < 3
        assert sorted(observations) == sorted(rewards) == sorted(infos) == sorted(truncations) == due
        assert due_only.agents == ([] if last else due)
        assert all(truncations.values()) == last and not any(terminations.values())
        for agent in due:
            assert (
                np.array_equal(observations[agent], full_obs[agent]) and rewards[agent] == full_rewards[agent]
            )
            totals[agent] += rewards[agent]
    assert partial_steps > 10  # the agents did fall out of step
    for agent in totals:  # nothing is lost: an agent not due has a reward of 0
        assert totals[agent] == pytest.approx(sum(r[agent] for _, r, _ in full[1:]))


def test_due_agents_only_passes_pettingzoos_api_test_on_one_signal(make_env):
    parallel_api_test(make_env(duration_s=600, due_agents_only=True), num_cycles=300)


def test_pettingzoos_api_test_has_no_room_for_an_agent_absent_for_a_step(make_env):
    """``parallel_api_test`` asks each live agent's termination at every step (and that ``agents``
    lose an agent only when it terminates or truncates): it cannot check an agent that sits a step
    out, which ``due_agents_only`` does by design. ``test_due_agents_only_shows_the_due_agents_of_the_
    same_run`` and the TorchRL test below check the convention instead."""
    with pytest.raises(KeyError):
        parallel_api_test(make_env("arterial-3-v0", duration_s=300, due_agents_only=True), num_cycles=100)


def test_torchrl_masks_the_agents_not_due_and_carries_the_state(make_env):
    torchrl_pettingzoo = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    from torchrl.envs.utils import MarlGroupMapType

    core = make_env("arterial-3-v0", duration_s=120, due_agents_only=True)
    env = torchrl_pettingzoo.PettingZooWrapper(
        core, group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, use_mask=True, done_on_any=False, return_state=True
    )
    assert env.group_map == {"agents": ["J1", "J2", "J3"]}
    rollout = env.rollout(1000, break_when_any_done=True)
    mask, due = rollout["next", "agents", "mask"], rollout["next", "agents", "info", "due"]
    done = rollout["next", "done"].squeeze(-1)
    assert done[-1] and not done[:-1].any()  # one episode, ended at 120 s only
    assert (mask[:-1] == due[:-1].bool()).all() and not mask.all()  # acting = due; some sit out
    assert rollout["next", "state"].shape == (len(rollout), 48)
    assert np.array_equal(rollout["next", "state"][-1].numpy(), core.state())


def test_due_agents_only_wants_every_due_agents_action_and_ignores_the_others(make_env):
    env = make_env("arterial-3-v0", duration_s=120, due_agents_only=True)
    env.reset(seed=0)
    env.step({"J1": 1, "J2": 0, "J3": 0})  # J1 changes: not due at 13 s
    assert env.agents == ["J2", "J3"]
    with pytest.raises(ActionError, match=r"every agent due: \['J2', 'J3'\].*missing: \['J3'\]"):
        env.step({"J2": 0})
    env.step({"J1": 1, "J2": 0, "J3": 0})  # as TorchRL sends them: J1's is taken as keep
    assert env.phase_groups["J1"][int(env.state()[11:13].argmax())] == "NS"  # still the change to phase 1
    # J1's green began at 10 + 4 + 1 = 15 s: 1 s of it served, out of transition, due at 25 s
    assert env.time_s == 16 and env.state()[13:16].tolist() == [1, 0, 9]


def test_the_aec_form_refuses_due_agents_only():
    with pytest.raises(ConfigurationError, match="due_agents_only is for parallel_env"):
        signal_marl.env("arterial-3-v0", due_agents_only=True)


def test_the_lean_torchrl_env_refuses_due_agents_only():
    from signal_marl.torchrl_env import SignalTorchEnv

    with pytest.raises(ConfigurationError, match="PettingZooWrapper takes it"):
        SignalTorchEnv("arterial-3-v0", due_agents_only=True)


def test_an_environment_not_yet_reset_pickles(make_env):
    """SuperSuit's vector environments copy the environment by pickling it before its first reset."""
    copy = pickle.loads(pickle.dumps(make_env("arterial-3-v0", duration_s=60)))
    try:
        assert copy.reset(seed=0)[0].keys() == {"J1", "J2", "J3"}
    finally:
        copy.close()
