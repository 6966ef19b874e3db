"""The clairvoyant rollout planner: its forks leave the real run alone, it plans, a failing rollout
fails the run alone, bad input."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from signal_marl import ConfigurationError, SimulationError, Timings
from signal_marl.cli import main
from signal_marl.controllers import ActuatedController, ControllerContext, MaxPressureController
from signal_marl.evaluation import run_one
from signal_marl.planning import ClairvoyantController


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


@pytest.mark.sumo
def test_forked_rollouts_leave_the_real_run_unchanged(runs):
    # Children that shared the parent's file offsets lost vehicles and wrote 9,537 trips into its file.
    (planned, plans_made), (base, _) = runs["base_only"], runs["base_0"]
    assert plans_made > 1000
    assert _without_labels(planned.vehicles) == _without_labels(base.vehicles)
    assert _without_labels(planned.greens) == _without_labels(base.greens)
    assert _without_labels([planned.summary]) == _without_labels([base.summary])


@pytest.mark.sumo
def test_planning_with_the_future_beats_its_base(runs):
    (planned, _), (base, _) = runs["planner"], runs["base_1"]
    s = planned.summary
    assert s["controller"] == "clairvoyant"
    assert s["vehicles"] == base.summary["vehicles"] == s["arrived"] + s["in_network"]
    assert s["mean_delay_s"] < base.summary["mean_delay_s"] - 0.5


class RaisesInChildren(ActuatedController):
    """The paper's actuated control, broken in every forked child: each rollout fails."""

    def reset(self, context):
        super().reset(context)
        self.parent = os.getpid()

    def act(self, observations, infos):
        if os.getpid() != self.parent:
            raise RuntimeError("a rollout broke on purpose")
        return super().act(observations, infos)


def _child_processes() -> set[int]:
    """This process's children, zombies included (from /proc)."""
    children = set()
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{entry}/stat") as stat:
                state_and_parent = stat.read().rsplit(")", 1)[1].split()[:2]
        except OSError:
            continue  # ended meanwhile
        if int(state_and_parent[1]) == os.getpid():
            children.add(int(entry))
    return children


@pytest.mark.sumo
def test_a_failing_rollout_fails_the_run_and_leaves_the_process_whole():
    # An error in a child must end the child: unwinding there would close the parent's simulation
    # and delete its files, or carry on running this test session in a second process.
    planner = ClairvoyantController(horizon_s=20, change_after_s=(0,), base=RaisesInChildren())
    before = _child_processes()
    with pytest.raises(SimulationError, match=r"a rollout of the clairvoyant planner from 10 s failed"):
        run_one(planner, "douglas-70th-v0", "0800", seed=0)
    assert _child_processes() == before  # every rollout was reaped: none runs on, none is a zombie
    assert run_one(ActuatedController(), "douglas-70th-v0", "0800", seed=0).summary["arrived"] > 900


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"horizon_s": 0}, "horizon_s must be > 0, got 0"),
        ({"change_after_s": (0, 80)}, r"change_after_s must be seconds in \[0, horizon_s\), got \[0, 80\]"),
        (
            {"change_after_s": ("soon",)},
            r"change_after_s must be seconds in \[0, horizon_s\), got \['soon'\]",
        ),
        ({"rollout_timeout_s": 0}, "rollout_timeout_s must be > 0, got 0"),
        ({"base": MaxPressureController()}, "the base controller must decide every second"),
    ],
)
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ConfigurationError, match=message):
        ClairvoyantController(**kwargs)


def test_an_environment_without_true_queues_is_refused():
    planner = ClairvoyantController()
    planner.reset(ControllerContext(
        agents=("C",), timings=Timings(decision_s=1), phase_lanes={"C": ((1, 3), (0, 2))},
        lane_volumes_veh_h={"C": np.zeros((1, 4))}, downstream={"C": (None,) * 4}, duration_s=3600.0,
    ))  # fmt: skip
    info = {"time_s": 20.0, "due": 1.0, "phase": 0.0, "elapsed_green_s": 20.0,
            "action_mask": np.array([1, 1]), "presence_veh": np.zeros(4)}  # fmt: skip
    with pytest.raises(ConfigurationError, match="reads true queues: run it with measure=True"):
        planner.act({"C": np.zeros(11)}, {"C": info})


@pytest.mark.sumo
def test_a_scenario_of_several_signals_is_refused(capsys):
    with pytest.raises(ConfigurationError, match="controls one signal; this scenario has 3"):
        run_one(ClairvoyantController(), "arterial-3-v0", "0800", seed=0)
    assert main(["run", "--controller", "clairvoyant", "--scenario", "arterial-3-v0"]) == 2
    assert "controls one signal" in capsys.readouterr().err
