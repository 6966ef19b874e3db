"""Safety rules read back from SUMO every simulated second, under arbitrary action sequences."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import signal_marl
from signal_marl.signals import KEEP
from tests.sumo_networks import check_link_rules


def topologies_by_agent(env) -> dict:
    """Each agent's signal topology, by its id (the env keeps them in the scenario's plan order)."""
    by_id = {topology.tls_id: topology for topology in env._topologies}
    return {agent: by_id[agent] for agent in env.possible_agents}


def record_signal_states(env) -> dict[str, list[str]]:
    """Wrap the env's simulation so SUMO's shown state of every signal is read after each second.

    ``states[agent][t]`` is the state shown during second ``[t, t + 1)``.
    """
    states: dict[str, list[str]] = {agent: [] for agent in env.possible_agents}
    sim = env._sim
    original = sim.step

    def step():
        time_s = original()
        for agent in states:
            states[agent].append(sim.api.trafficlight.getRedYellowGreenState(agent))
        return time_s

    sim.step = step
    return states


def check_rules(states: list[str], conflicts, timings: signal_marl.Timings) -> None:
    for t, state in enumerate(states):
        shown = {i for i, c in enumerate(state) if c != "r"}  # a yellow still lets its movement go
        bad = [(a, b) for a, b in conflicts if a in shown and b in shown]
        assert not bad, f"t={t + 1}: conflicting movements {bad} shown at once in {state}"
    # Split the run into maximal blocks of one state and check the transitions.
    blocks = []
    for state in states:
        if blocks and blocks[-1][0] == state:
            blocks[-1][1] += 1
        else:
            blocks.append([state, 1])
    for k, (state, length) in enumerate(blocks):
        last = k == len(blocks) - 1
        if "y" in state:
            assert k > 0 and "G" in blocks[k - 1][0], "yellow must follow a green"
            ending = {i for i, c in enumerate(blocks[k - 1][0]) if c in "Gg"}
            assert {i for i, c in enumerate(state) if c != "r"} <= ending, (
                "only the ending green turns yellow"
            )
            if not last:
                assert length == timings.yellow_s, f"yellow lasted {length} s"
                assert set(blocks[k + 1][0]) == {"r"}, "all-red must follow yellow"
        elif set(state) == {"r"}:
            assert k > 0 and "y" in blocks[k - 1][0], "all-red must follow a yellow"
            if not last:
                assert length == timings.all_red_s, f"all-red lasted {length} s"
                assert "G" in blocks[k + 1][0]
                assert blocks[k + 1][0] != blocks[k - 2][0], "a change must serve another phase"
        else:
            assert "G" in state
            if not last:
                assert length >= timings.min_green_s, f"green lasted {length} s < min green"
                assert "y" in blocks[k + 1][0], f"a green must end in yellow, not {blocks[k + 1][0]}"
            if timings.max_out:  # it ends at the first decision at or after max green
                assert length < timings.max_green_s + timings.decision_s, f"green lasted {length} s"


MOST_SIGNALS = max(len(signal_marl.spec(s).plans) for s in signal_marl.registered_ids())


def check_every_rule(env, states) -> None:
    """The link-by-link rules on every signal, and the whole-state rules of :func:`check_rules` where
    every change of the cycle shows all-red (no movement green in both phases)."""
    for agent, topology in topologies_by_agent(env).items():
        check_link_rules(states[agent], topology, env.timings)
        controller = env._controllers[agent]
        cycle = controller.plan.phase_cycle
        changes = [
            controller.transition_states(a, b)[1] for a, b in zip(cycle, (*cycle[1:], cycle[0]), strict=True)
        ]
        if all(set(red) == {"r"} for red in changes):
            check_rules(states[agent], topology.conflicts, env.timings)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    scenario_id=st.sampled_from(signal_marl.registered_ids()),
    actions=st.lists(
        st.lists(st.integers(0, 1), min_size=MOST_SIGNALS, max_size=MOST_SIGNALS), min_size=20, max_size=400
    ),
)
def test_no_conflicting_green_yellow_and_all_red_served_min_green_held(scenario_id, actions):
    env = signal_marl.parallel_env(scenario_id, demand="1700")
    try:
        states = record_signal_states(env)
        env.reset(seed=len(actions))
        for row in actions:
            if not env.agents:
                break
            env.step({agent: row[k] for k, agent in enumerate(env.agents)})
        check_every_rule(env, states)
        for agent in env.possible_agents:
            assert len(states[agent]) == env.time_s
    finally:
        env.close()


@pytest.mark.parametrize("scenario_id", signal_marl.registered_ids())
def test_a_green_ends_at_its_max_out_whatever_the_agents_say(scenario_id):
    timings = dataclasses.replace(signal_marl.spec(scenario_id).timings, max_out=True)
    env = signal_marl.parallel_env(scenario_id, demand="1700", timings=timings)
    try:
        states = record_signal_states(env)
        _, infos = env.reset(seed=0)
        masks = set()
        while env.time_s < 400:
            masks |= {tuple(infos[a]["action_mask"]) for a in env.agents if infos[a]["due"]}
            _, _, _, _, infos = env.step(dict.fromkeys(env.agents, KEEP))
        assert masks == {(1, 1), (0, 1)}  # keep is masked when a green maxes out
        check_every_rule(env, states)
        for agent in env.possible_agents:
            greens = [end - start for _, start, end in env._controllers[agent].greens]
            assert set(greens) == {10 + 17 * 3}, agent  # 61 s: the first 3 s decision past 60 s
    finally:
        env.close()


def test_the_sumo_actuated_follower_logs_the_greens_sumo_shows():
    env = signal_marl.parallel_env("douglas-70th-v0", demand="1700", program="sumo-actuated")
    try:
        states = record_signal_states(env)
        env.reset(seed=1)
        while env.time_s < 600:
            env.step({"C": KEEP})
        shown, start = [], None  # SUMO's completed greens: (first second, second after the last)
        for t, state in enumerate(states["C"]):
            if "G" in state and start is None:
                start = t
            elif "G" not in state and start is not None:
                shown.append((start, t))
                start = None
        logged = [(g["start_s"], g["end_s"]) for g in env.green_log]
        assert len(shown) > 20
        # only a green that ends on the run's last second may be missing from the log
        assert logged == shown or (logged == shown[:-1] and shown[-1][1] >= len(states["C"]) - 1)
        check_rules(states["C"], env._topologies[0].conflicts, env.timings)
    finally:
        env.close()


def test_checker_catches_a_green_past_its_max_out():
    states = ["GrGr"] * 63 + ["yryr"] * 4 + ["rrrr"] + ["rGrG"] * 12 + ["ryry"] * 4
    with pytest.raises(AssertionError, match="green lasted 63 s"):
        check_rules(states, frozenset({(0, 1)}), signal_marl.Timings(max_out=True))
    check_rules(states, frozenset({(0, 1)}), signal_marl.Timings())


def test_checker_catches_a_short_yellow():
    timings = signal_marl.Timings()
    states = ["GrGr"] * 12 + ["yryr"] * 3 + ["rrrr"] + ["rGrG"] * 12 + ["yryr"]
    try:
        check_rules(states, frozenset({(0, 1)}), timings)
    except AssertionError as exc:
        assert "yellow lasted 3 s" in str(exc)
    else:
        raise AssertionError("a 3 s yellow went unnoticed")


def test_checker_catches_a_short_green():
    states = ["GrGr"] * 12 + ["yryr"] * 4 + ["rrrr"] + ["rGrG"] * 9 + ["ryry"] * 4
    try:
        check_rules(states, frozenset({(0, 1)}), signal_marl.Timings())
    except AssertionError as exc:
        assert "green lasted 9 s" in str(exc)
    else:
        raise AssertionError("a 9 s green went unnoticed")


def test_checker_catches_conflicting_greens():
    states = ["GGrr"] * 3
    try:
        check_rules(states, frozenset({(0, 1)}), signal_marl.Timings())
    except AssertionError as exc:
        assert "conflicting movements [(0, 1)] shown at once" in str(exc)
    else:
        raise AssertionError("conflicting greens went unnoticed")


@pytest.mark.parametrize(
    ("states", "message"),
    [(["GrGr"] * 12 + ["yGyG"] * 4 + ["rrrr"] + ["rGrG"] * 12, "conflicting movements"),  # next green early
     (["GrGr"] * 12 + ["yryy"] * 4 + ["rrrr"] + ["rGrG"] * 12, "only the ending green turns yellow"),
     (["GrGr"] * 12 + ["yryr"] * 4 + ["rrrr"] + ["GrGr"] * 12, "a change must serve another phase"),
     (["GrGr"] * 12 + ["yryr"] * 4 + ["rGrG"] * 12, "all-red must follow yellow"),  # no all-red
     (["GrGr"] * 12 + ["yryr"] * 4 + ["rrrr"] * 2 + ["rGrG"] * 12, "all-red lasted 2 s"),
     (["rrrr"] + ["rGrG"] * 12, "all-red must follow a yellow"),  # an all-red of no change
     (["yryr"] * 4 + ["rrrr"] + ["rGrG"] * 12, "yellow must follow a green"),
     (["GrGr"] * 12 + ["rGrG"] * 12, "a green must end in yellow")],  # green straight to green
)  # fmt: skip
def test_checker_catches_a_broken_change(states, message):
    with pytest.raises(AssertionError, match=message):
        check_rules(states, frozenset({(0, 1)}), signal_marl.Timings())


def two_way_topology():
    """A signal of four links: 0 and 2 west-east, 1 and 3 north-south; each of 0, 2 conflicts with each
    of 1, 3, and link 3 yields to both (it may run as a permissive movement beside them)."""
    from signal_marl.network import Link, SignalTopology

    links = tuple(Link(i, f"in{i}_0", f"out{i}_0", f"in{i}", f"out{i}") for i in range(4))
    conflicts = frozenset({(0, 1), (0, 3), (1, 2), (2, 3)})
    return SignalTopology("C", links, conflicts, {}, {}, yields=frozenset({(3, 0), (3, 2)}))


@pytest.mark.parametrize(
    ("states", "message"),
    [(["GGrr"] * 3, "links \\(0, 1\\) gives protected green"),
     (["GrGr"] * 12 + ["yryr"] * 3 + ["rrrr"] + ["rGrG"] * 12, "yellow lasted 3 s"),
     (["GrGr"] * 12 + ["yryr"] * 4 + ["rGrG"] * 12, "link 1 turns green 0 s after conflicting link 0"),
     (["GrGr"] * 9 + ["yryr"] * 4 + ["rrrr"] + ["rGrG"] * 12, "link 0: green lasted 9 s"),
     (["GrGr"] * 12 + ["rrrr"] + ["rGrG"] * 12, "link 0: a green must end in yellow"),
     (["GgGr"] * 3, "links \\(0, 1\\) gives green to conflicting movements, and the permissive one does not"),
     (["GrGr"] * 12 + ["yrur"] * 4, "odd state")],
)  # fmt: skip
def test_the_link_checker_catches_each_broken_rule(states, message):
    with pytest.raises(AssertionError, match=message):
        check_link_rules(states, two_way_topology(), signal_marl.Timings())


def test_the_link_checker_lets_a_yielding_permissive_green_run_with_its_foe():
    states = ["GrGg"] * 12 + ["yryy"] * 4 + ["rrrr"] + ["rGrG"] * 12
    check_link_rules(states, two_way_topology(), signal_marl.Timings())
