"""Every bad input gets a clear error and leaves the environment as it was."""

from __future__ import annotations

import numpy as np
import pytest

import signal_marl
import signal_marl.environment
from signal_marl import ActionError, ConfigurationError, EnvStateError, SimulationError, UnknownScenarioError


def test_unknown_scenario_names_the_closest():
    with pytest.raises(UnknownScenarioError, match="Did you mean 'douglas-70th-v0'"):
        signal_marl.parallel_env("douglas-70th")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"demnad": "1700"}, "unknown override 'demnad'. Did you mean 'demand'"),
        (
            {"demand": "noon"},
            "unknown demand 'noon'; valid: \\['train', 'train-hours', 'morning', 'midday', 'evening', '0700'",
        ),
        ({"demand": 1700}, "demand must be a string"),
        ({"reward": "speed"}, "unknown reward 'speed'; valid: \\['paper', 'queue'"),
        ({"sensors": "camera"}, "sensors must be one of \\('detector', 'oracle'\\)"),
        ({"backend": "gpu"}, "backend must be one of \\('libsumo', 'traci'\\)"),
        ({"timings": {"min_green_s": 5}}, "timings must be a Timings"),
        ({"weights": None}, "weights must be a PaperWeights"),
        ({"max_insertion_delay_s": -5}, "max_insertion_delay_s must be a whole number >= 0"),
        ({"train_range_veh_h": (900, 100)}, "train_range_veh_h must satisfy 0 <= low <= high"),
        ({"train_range_veh_h": "wide"}, "train_range_veh_h must be \\(low, high\\)"),
        ({"program": "vissim"}, "program must be one of \\('agent', 'sumo-actuated'\\)"),
        ({"demand": "1700", "train_range_veh_h": (100, 200)}, "demand '1700' draws none: leave it out"),
        ({"presence_detector": "no"}, "presence_detector must be True or False, got 'no'"),
        ({"measure": "false"}, "measure must be True or False, got 'false'"),
        ({"output_dir": 3}, "output_dir must be a folder path or None, got 3"),
        ({"temporary_dir": 3}, "temporary_dir must be a folder path or None, got 3"),
        ({"temporary_dir": "/no/such/folder"}, "temporary_dir /no/such/folder is not a folder: create it"),
        ({"action": "skip"}, "action must be one of \\('keep-change', 'phase'\\), got 'skip'"),
        ({"duration_s": 0}, "duration_s must be a whole number >= 1 or None, got 0"),
    ],
)
def test_bad_overrides(overrides, message):
    with pytest.raises(ConfigurationError, match=message):
        signal_marl.parallel_env("douglas-70th-v0", **overrides)


def test_detectors_beyond_the_road_start_where_it_begins():
    """The reference approaches begin 750 m out: a 900 m advance loop (and an 800 m queue detector)
    is placed where the road begins, and the real distance is reported."""
    env = signal_marl.parallel_env(
        "douglas-70th-v0", layout=signal_marl.DetectorLayout(advance_m=900.0, queue_m=800.0)
    )
    distances = env.advance_m["C"]
    assert len(distances) == 4
    assert all(720.0 < d < 750.0 for d in distances)
    assert signal_marl.parallel_env("douglas-70th-v0").advance_m["C"] == (137.9,) * 4


def test_step_before_reset(make_env):
    env = make_env()
    with pytest.raises(EnvStateError, match="reset"):
        env.step({"C": 0})


def test_a_phase_outside_the_plan_is_refused_and_changes_nothing(make_env):
    env = make_env(demand="1700", action="phase")
    env.reset(seed=0)
    with pytest.raises(ActionError, match="must be a phase, 0 to 1, got 2"):
        env.step({"C": 2})
    assert env.time_s == 10
    env.step({"C": 1})
    assert env.time_s == 25


@pytest.mark.parametrize(
    ("actions", "message"),
    [
        ({}, "missing: \\['C'\\]"),
        ({"C": 0, "X": 1}, "unknown: \\['X'\\]"),
        ({"c": 0}, "unknown: \\['c'\\], missing: \\['C'\\]"),
        ({"C": 2}, "must be 0 \\(keep\\) or 1 \\(change\\), got 2"),
        ({"C": -1}, "got -1"),
        ({"C": 1.0}, "got 1.0"),
        ({"C": "1"}, "got '1'"),
        ({"C": np.array([0, 1])}, "must be 0"),
        ([0], "must be a dict"),
        ({"C": True}, "got True"),
    ],
)
def test_bad_actions_are_refused_and_change_nothing(make_env, actions, message):
    env = make_env(demand="1700")
    env.reset(seed=0)
    before = env.time_s
    with pytest.raises(ActionError, match=message):
        env.step(actions)
    assert env.time_s == before
    env.step({"C": np.int64(1)})  # numpy integers are fine
    assert env.time_s == before + 15


def test_a_bad_action_for_one_signal_changes_no_other_signal(make_env):
    env = make_env("arterial-3-v0", demand="1700")
    env.reset(seed=0)
    controllers = env._controllers

    def state():
        return {a: (c.phase, c.next_decision_s, list(c.greens)) for a, c in controllers.items()}

    before, time_s = state(), env.time_s
    with pytest.raises(ActionError, match="action for agent 'J2' must be 0"):
        env.step({"J1": 1, "J2": 2, "J3": 0})  # J1's valid change must not be applied either
    assert state() == before and env.time_s == time_s
    env.step({"J1": 1, "J2": 0, "J3": 0})
    assert controllers["J1"].phase == 1 and controllers["J2"].phase == controllers["J3"].phase == 0


def test_a_second_libsumo_env_is_refused_and_the_first_keeps_running(make_env):
    first = make_env(demand="1700")
    first.reset(seed=0)
    first.step({"C": 0})
    second = make_env(demand="1700")
    with pytest.raises(SimulationError, match="already running in this process"):
        second.reset(seed=0)
    before = first.time_s
    first.step({"C": 0})
    assert first.time_s == before + 3
    first.close()
    second.reset(seed=0)  # once the first is closed, the second may start
    assert second.time_s == 10


def test_sumo_failure_raises_its_message_and_reset_recovers(make_env, monkeypatch):
    env = make_env(demand="1700")
    env.reset(seed=0)
    broken = (
        '<routes>\n<route id="x" edges="N2C NOWHERE"/>\n<vehicle id="v" route="x" depart="0"/>\n</routes>\n'
    )
    monkeypatch.setattr(signal_marl.environment, "routes_xml", lambda *args: broken)
    with pytest.raises(SimulationError, match="NOWHERE"):
        env.reset(seed=0)
    with pytest.raises(EnvStateError):
        env.step({"C": 0})
    monkeypatch.undo()
    env.reset(seed=0)
    env.step({"C": 0})
    assert env.time_s == 13


def test_timings_override_changes_step_durations(make_env):
    env = make_env(
        demand="1700", timings=signal_marl.Timings(min_green_s=7, yellow_s=3, all_red_s=2, decision_s=5)
    )
    env.reset(seed=0)
    assert env.time_s == 7
    env.step({"C": 1})
    assert env.time_s == 7 + 12
    env.step({"C": 0})
    assert env.time_s == 7 + 12 + 5


def test_size_one_integer_arrays_are_actions(make_env):
    env = make_env(demand="1700")
    env.reset(seed=0)
    env.step({"C": np.array([1])})
    assert env.time_s == 25


@pytest.mark.parametrize("seed", [-1, "a", 1.5, True])
def test_bad_seeds(make_env, seed):
    env = make_env(demand="1700")
    with pytest.raises(ConfigurationError, match="seed must be a non-negative integer"):
        env.reset(seed=seed)


def test_a_sumo_failure_during_a_step_ends_the_episode_cleanly(make_env, monkeypatch):
    env = make_env(demand="1700")
    env.reset(seed=0)

    def crash():
        raise env._sim.api.TraCIException("simulated SUMO crash")

    monkeypatch.setattr(env._sim.api, "simulationStep", crash)
    with pytest.raises(SimulationError, match="SUMO failed at t=10 s: simulated SUMO crash"):
        env.step({"C": 0})
    assert env.agents == []
    with pytest.raises(EnvStateError, match="failed during the last step"):
        env.step({"C": 0})
    monkeypatch.undo()
    env.reset(seed=0)
    env.step({"C": 0})
    assert env.time_s == 13


def test_traci_backend_reports_sumos_own_message(make_env, monkeypatch):
    env = make_env(demand="1700", backend="traci")
    broken = (
        '<routes>\n<route id="x" edges="N2C NOWHERE"/>\n<vehicle id="v" route="x" depart="0"/>\n</routes>\n'
    )
    monkeypatch.setattr(signal_marl.environment, "routes_xml", lambda *args: broken)
    with pytest.raises(SimulationError, match="NOWHERE"):
        env.reset(seed=0)
    monkeypatch.undo()
    env.reset(seed=0)
    assert env.time_s == 10


def test_timings_accept_numpy_integers_and_keep_whole_seconds():
    timings = signal_marl.Timings(min_green_s=np.int64(8), yellow_s=4.0)
    assert (timings.min_green_s, timings.yellow_s) == (8, 4)
    assert type(timings.min_green_s) is int and type(timings.yellow_s) is int
