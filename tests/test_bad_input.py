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
            "unknown demand 'noon'; valid: \\['train', 'morning', 'midday', 'evening', '0700'",
        ),
        ({"demand": 1700}, "demand must be a string"),
        ({"reward": "speed"}, "unknown reward 'speed'; valid: \\['paper', 'queue'"),
        ({"sensors": "camera"}, "sensors must be one of \\('detector', 'oracle'\\)"),
        ({"backend": "gpu"}, "backend must be one of \\('libsumo', 'traci'\\)"),
        ({"timings": {"min_green_s": 5}}, "timings must be a Timings"),
        ({"layout": signal_marl.DetectorLayout(advance_m=900.0)}, "too short for an advance detector"),
    ],
)
def test_bad_overrides(overrides, message):
    with pytest.raises(ConfigurationError, match=message):
        signal_marl.parallel_env("douglas-70th-v0", **overrides)


def test_step_before_reset(make_env):
    env = make_env()
    with pytest.raises(EnvStateError, match="reset"):
        env.step({"C": 0})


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
