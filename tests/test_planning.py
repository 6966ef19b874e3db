"""The clairvoyant rollout planner: its forks leave the real run alone, it plans, bad input."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import pytest

from signal_marl import ConfigurationError
from signal_marl.cli import main
from signal_marl.controllers import ActuatedController, MaxPressureController
from signal_marl.evaluation import run_one
from signal_marl.planning import ClairvoyantController

pytestmark = pytest.mark.sumo


def _without_labels(rows):
    """The rows without the controller's name and the wall time, NaN as None (NaN != NaN)."""
    return [
        {k: None if v != v else v for k, v in row.items() if k not in ("controller", "wall_s")}
        for row in rows
    ]


@pytest.fixture(scope="module")
def runs():
    """The planners' runs and their base's, in fresh processes (a fork there copies no torch)."""
    jobs = {
        # one plan, the base controller's own actions: every free second forks a child that runs 20 s
        # on (SUMO reads its route file and writes its trip file meanwhile): the run must be the base's
        "base_only": (ClairvoyantController(horizon_s=20, change_after_s=()), 0),
        "base_0": (ActuatedController(), 0),
        "planner": (ClairvoyantController(horizon_s=30, change_after_s=(0,)), 1),
        "base_1": (ActuatedController(), 1),
    }
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {name: pool.submit(_run, controller, seed) for name, (controller, seed) in jobs.items()}
        return {name: future.result() for name, future in futures.items()}


def _run(controller, seed):
    return run_one(controller, "douglas-70th-v0", "0800", seed), getattr(controller, "plans_made", 0)


def test_forked_rollouts_leave_the_real_run_unchanged(runs):
    # Children that shared the parent's file offsets lost vehicles and wrote 9,537 trips into its file.
    (planned, plans_made), (base, _) = runs["base_only"], runs["base_0"]
    assert plans_made > 1000
    assert _without_labels(planned.vehicles) == _without_labels(base.vehicles)
    assert _without_labels(planned.greens) == _without_labels(base.greens)
    assert _without_labels([planned.summary]) == _without_labels([base.summary])


def test_planning_with_the_future_beats_its_base(runs):
    (planned, _), (base, _) = runs["planner"], runs["base_1"]
    s = planned.summary
    assert s["controller"] == "clairvoyant"
    assert s["vehicles"] == base.summary["vehicles"] == s["arrived"] + s["in_network"]
    assert s["mean_delay_s"] < base.summary["mean_delay_s"] - 0.5
    assert min(g["green_s"] for g in planned.greens) >= 10  # min green held under every plan


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"horizon_s": 0}, "horizon_s must be > 0, got 0"),
        ({"change_after_s": (0, 80)}, r"change_after_s must lie in \[0, horizon_s\), got \[0, 80\]"),
        ({"base": MaxPressureController()}, "the base controller must decide every second"),
    ],
)
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ConfigurationError, match=message):
        ClairvoyantController(**kwargs)


def test_a_scenario_of_several_signals_is_refused(capsys):
    with pytest.raises(ConfigurationError, match="controls one signal; this scenario has 3"):
        run_one(ClairvoyantController(), "arterial-3-v0", "0800", seed=0)
    assert main(["run", "--controller", "clairvoyant", "--scenario", "arterial-3-v0"]) == 2
    assert "controls one signal" in capsys.readouterr().err
