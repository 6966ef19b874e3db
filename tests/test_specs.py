"""Controllers' names parse into typed specs and give the same names back."""

from __future__ import annotations

import pytest

from signal_marl import ConfigurationError
from signal_marl.evaluation import resolve_controllers
from signal_marl.specs import (
    BaselineSpec,
    ClairvoyantSpec,
    CoordinatedSpec,
    TrainedSpec,
    parse_controller,
)


@pytest.mark.parametrize(
    ("name", "spec"),
    [
        ("actuated", BaselineSpec("actuated")),
        ("coordinated", CoordinatedSpec()),
        ("coordinated-80s", CoordinatedSpec(80)),
        ("dqn", TrainedSpec()),
        ("clairvoyant", ClairvoyantSpec()),
        (
            "clairvoyant-time-loss-sight-137.9m-end-5s-at-0-1-2.5s-window-60s-over-dqn",
            ClairvoyantSpec("time-loss", 137.9, 5.0, (0.0, 1.0, 2.5), 60.0, over_trained=True),
        ),
        ("clairvoyant-base-only", ClairvoyantSpec(change_after_s=())),
    ],
)
def test_a_name_parses_into_its_spec_and_back(name, spec):
    assert parse_controller(name) == spec
    assert spec.name == name


def test_a_built_planner_keeps_its_specs_name():
    name = "clairvoyant-time-loss-sight-137.9m-at-0-1s"
    [planner] = resolve_controllers(name)
    assert planner.name == name and planner.spec == parse_controller(name)
    [same] = resolve_controllers(parse_controller(name))  # a spec is taken as it is
    assert same.name == name


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("actuatd", "unknown controller 'actuatd'.*Did you mean 'actuated'"),
        ("clairvoyant-sight-xm", "unknown clairvoyant planner 'clairvoyant-sight-xm': use clairvoyant"),
        ("clairvoyant-over-max-pressure", "unknown clairvoyant planner 'clairvoyant-over-max-pressure'"),
        ("coordinated-80", "unknown controller 'coordinated-80'.*coordinated-<cycle>s"),
    ],
)
def test_a_bad_name_is_refused_with_the_valid_ones(name, message):
    with pytest.raises(ConfigurationError, match=message):
        parse_controller(name)
