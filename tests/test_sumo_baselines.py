"""Every baseline on every network a user might bring (sumo-rl's and RESCO's): a 15-minute run from
the start of the network's own demand, with SUMO's shown states checked every second."""

from __future__ import annotations

import pytest

import signal_marl
from signal_marl.controllers import BASELINES, make_controller
from signal_marl.runner import controller_context
from tests.sumo_networks import NETWORKS, check_link_rules, sumocfg
from tests.test_safety import record_signal_states, topologies_by_agent


@pytest.mark.parametrize("controller_name", BASELINES)
@pytest.mark.parametrize("name", NETWORKS)
def test_every_baseline_runs_safely(name, controller_name, make_env):
    controller = make_controller(controller_name)
    scenario = signal_marl.spec(sumocfg(name))
    if controller_name == "coordinated":  # it needs direction groups, which a network's programs lack
        with pytest.raises(signal_marl.ConfigurationError, match="needs each phase's direction group"):
            controller.check_scenario(scenario)
        return
    env = make_env(
        sumocfg(name), duration_s=900, program=controller.program, observation=controller.observation,
        action=controller.action,
        timings=scenario.timings.for_agent(controller.decision_s, controller.max_out),
    )  # fmt: skip
    states = record_signal_states(env)
    observations, infos = env.reset(seed=5)
    controller.reset(controller_context(env, seed=5))
    while env.agents:
        observations, _, _, _, infos = env.step(controller.act(observations, infos))
    assert env.time_s == 900
    for agent, topology in topologies_by_agent(env).items():
        check_link_rules(states[agent], topology, env.timings)
    changed = {green["agent"] for green in env.green_log}
    assert len(changed) >= len(env.possible_agents) / 2, f"only {sorted(changed)} ever changed phase"
