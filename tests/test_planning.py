"""The clairvoyant rollout planner: its forks leave the real run alone (also when they remove
vehicles), it plans, its time-loss objective is the evaluation's delay, a failing rollout fails the
run alone, bad input."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import libsumo
import numpy as np
import pytest

from signal_marl import ConfigurationError, SimulationError, Timings, parallel_env
from signal_marl.cli import main
from signal_marl.controllers import ActuatedController, ControllerContext, MaxPressureController
from signal_marl.evaluation import resolve_controllers
from signal_marl.experimental.planning import ClairvoyantController, _Rollout
from signal_marl.runner import controller_context, run_one
from signal_marl.simulation import TimeLossMeter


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
        # the same with rollouts that remove every vehicle out of sight and read time losses
        "base_only_sighted": (
            ClairvoyantController(horizon_s=20, change_after_s=(), objective="time-loss", sight_m=50),
            0,
        ),
        "base_0": (ActuatedController(), 0),
        "planner": (ClairvoyantController(horizon_s=30, change_after_s=(0,)), 1),
        "sighted_planner": (
            ClairvoyantController(horizon_s=30, change_after_s=(0,), objective="time-loss", sight_m=137.9),
            1,
        ),
        "base_1": (ActuatedController(), 1),
        "counting": (CountsItsTimeLoss(), 2),
    }
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {name: pool.submit(_run, controller, seed) for name, (controller, seed) in jobs.items()}
        return {name: future.result() for name, future in futures.items()}


def _run(controller, seed):
    record = run_one(controller, "douglas-70th-v0", "0800", seed)
    if isinstance(controller, CountsItsTimeLoss):
        record.losses = controller.losses()
    return record, getattr(controller, "plans_made", 0)


class CountsItsTimeLoss(ActuatedController):
    """The paper's actuated control that meters every vehicle's time loss over its episode."""

    def reset(self, context):
        super().reset(context)
        self.meter, self.depart_delay_s, self.last_seen_s = None, {}, {}

    def act(self, observations, infos):
        if self.meter is None:
            self.meter = TimeLossMeter("C")
        self.meter.update()
        now = libsumo.simulation.getTime()
        for vehicle in libsumo.vehicle.getIDList():
            self.depart_delay_s.setdefault(vehicle, libsumo.vehicle.getDepartDelay(vehicle))
            self.last_seen_s[vehicle] = now
        return super().act(observations, infos)

    def losses(self):
        """Per vehicle seen: its metered time loss from its departure on, its insertion delay, and when
        it was last read."""
        loss = self.meter.last_s
        return {v: (loss[v], self.depart_delay_s[v], self.last_seen_s[v]) for v in self.depart_delay_s}


@pytest.mark.sumo
@pytest.mark.parametrize("planner", ["base_only", "base_only_sighted"])
def test_forked_rollouts_leave_the_real_run_unchanged(runs, planner):
    # Children that shared the parent's file offsets lost vehicles and wrote 9,537 trips into its file;
    # a sighted rollout removes most vehicles from its copy of the simulation.
    (planned, plans_made), (base, _) = runs[planner], runs["base_0"]
    assert plans_made > 1000
    assert _without_labels(planned.vehicles) == _without_labels(base.vehicles)
    assert _without_labels(planned.greens) == _without_labels(base.greens)
    assert _without_labels([planned.summary]) == _without_labels([base.summary])


@pytest.mark.sumo
@pytest.mark.parametrize("planner", ["planner", "sighted_planner"])
def test_planning_beats_its_base(runs, planner):
    # with the future, or seeing only what loops 137.9 m upstream could see
    (planned, _), (base, _) = runs[planner], runs["base_1"]
    s = planned.summary
    assert (
        s["controller"]
        == {
            "planner": "clairvoyant-at-0s-window-30s",
            "sighted_planner": "clairvoyant-time-loss-sight-137.9m-at-0s-window-30s",
        }[planner]
    )
    assert s["vehicles"] == base.summary["vehicles"] == s["arrived"] + s["in_network"]
    assert s["mean_delay_s"] < base.summary["mean_delay_s"] - 0.5


@pytest.mark.sumo
def test_the_time_loss_meter_reads_what_the_evaluation_counts(runs):
    # Each arrived vehicle's metered time loss is its trip's timeLoss (the evaluation's delay less the
    # insertion delay), but for the loss between its last reading and its arrival: most of a second
    # for those read a second before, up to what a 15 s change step hides (pulling away on the exit).
    (record, _) = runs["counting"]
    read_to_the_end, short = [], []
    for vehicle in record.vehicles:
        if vehicle["status"] == "arrived":
            metered, depart_delay, last_read_s = record.losses[vehicle["vehicle"]]
            error = metered - (vehicle["delay_s"] - depart_delay)
            (read_to_the_end if vehicle["arrival_s"] - last_read_s <= 1 else short).append(error)
    assert len(read_to_the_end) > 200 and len(short) > 200
    assert np.median(np.abs(read_to_the_end)) < 0.1 and np.abs(read_to_the_end).max() < 1
    assert max(short) < 0.05 and min(short) > -10  # never more (trip output rounds to 0.01 s)
    assert 0 > sum(read_to_the_end) + sum(short) > -0.06 * sum(v["delay_s"] for v in record.vehicles)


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
        ({"objective": "delay"}, r"objective must be one of \('stopped-delay', 'time-loss'\), got 'delay'"),
        ({"sight_m": 0}, r"sight_m must be a distance > 0 in metres \(or None: all\), got 0"),
        ({"sight_m": "far"}, "sight_m must be a distance > 0 in metres"),
        ({"end_charge_s": -5}, "end_charge_s must be seconds >= 0, got -5"),
        ({"end_charge_s": True}, "end_charge_s must be seconds >= 0, got True"),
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


SIX_PLANS = (None, 0.0, 3.0, 7.0, 12.0, 20.0)


@pytest.mark.parametrize(
    ("name", "objective", "sight_m", "end_charge_s", "plans", "horizon_s"),
    [
        ("clairvoyant", "stopped-delay", None, 0.0, SIX_PLANS, 75.0),
        ("clairvoyant-time-loss", "time-loss", None, 0.0, SIX_PLANS, 75.0),
        ("clairvoyant-sight-300m", "stopped-delay", 300.0, 0.0, SIX_PLANS, 75.0),
        ("clairvoyant-time-loss-sight-137.9m", "time-loss", 137.9, 0.0, SIX_PLANS, 75.0),
        ("clairvoyant-end-5s", "stopped-delay", None, 5.0, SIX_PLANS, 75.0),
        ("clairvoyant-time-loss-sight-137.9m-end-2.5s", "time-loss", 137.9, 2.5, SIX_PLANS, 75.0),
        ("clairvoyant-at-0-2.5-30s", "stopped-delay", None, 0.0, (None, 0.0, 2.5, 30.0), 75.0),
        ("clairvoyant-window-90s", "stopped-delay", None, 0.0, SIX_PLANS, 90.0),
        ("clairvoyant-time-loss-sight-137.9m-at-0-1-2-3-5-7-9-12-15-20-30s-window-60s", "time-loss", 137.9,
         0.0, (None, 0.0, 1.0, 2.0, 3.0, 5.0, 7.0, 9.0, 12.0, 15.0, 20.0, 30.0), 60.0),
    ],
)  # fmt: skip
def test_a_planner_is_named_by_its_settings(name, objective, sight_m, end_charge_s, plans, horizon_s):
    [planner] = resolve_controllers(name)
    settings = (planner.name, planner.objective, planner.sight_m, planner.end_charge_s, planner.plans)
    assert settings == (name, objective, sight_m, end_charge_s, plans)
    assert planner.horizon_s == horizon_s
    built = ClairvoyantController(
        objective=objective, sight_m=sight_m, end_charge_s=end_charge_s, change_after_s=plans[1:],
        horizon_s=horizon_s,
    )  # fmt: skip
    assert built.name == name


def test_planners_that_search_other_plans_are_named_apart():
    """The change times name the planner as a set: their order and repeats do not."""
    orders = ((0, 3, 7, 12, 20), (20, 0, 3, 12, 7, 7))
    assert {ClairvoyantController(change_after_s=after).name for after in orders} == {"clairvoyant"}
    assert ClairvoyantController(change_after_s=(5, 0)).name == "clairvoyant-at-0-5s"


def test_a_planner_reads_and_maxes_out_as_its_base_does():
    planner = ClairvoyantController()  # over the paper's actuated control, which times its own max-out
    assert (planner.observation, planner.max_out) == ("paper", False)
    with pytest.raises(ConfigurationError, match="'clairvoyant-over-dqn' needs a checkpoint"):
        resolve_controllers("clairvoyant-over-dqn")


@pytest.mark.parametrize(
    "name",
    [
        "clairvoyant-sight-far",
        "clairvoyant-end-5s-sight-100m",
        "clairvoyant-end-s",
        "clairvoyant-over-dqn-end-5s",
        "clairvoyant-at-s",
        "clairvoyant-at-0,5s",
        "clairvoyant-window-90s-at-0-5s",
        "clairvoyant-at-0s-base-only",
    ],
)
def test_a_malformed_planner_name_is_refused(name):
    with pytest.raises(ConfigurationError, match=r"use clairvoyant\[-time-loss\]\[-sight-<metres>m\]\[-end-"):
        resolve_controllers(name)


def test_a_window_is_charged_for_the_vehicles_halting_at_its_end():
    """Stopped delay by hand: 1 s with 3 halting, a 15 s step with 2 on average of which the window
    holds 9 s; then 5 s for each of the 2 halting when the window ends (the step's mean queue)."""
    rollout = _Rollout(None, start_s=100.0, end_s=110.0, pipe=-1, end_charge_s=5.0)
    assert not rollout.add_step({"time_s": 101.0, "true_queue_veh": np.array([1.0, 2.0])})
    assert rollout.add_step({"time_s": 116.0, "true_queue_veh": np.array([1.5, 0.5])})
    assert rollout.cost() == pytest.approx(3 * 1 + 2 * 9 + 5.0 * 2)


@pytest.mark.sumo
def test_a_sight_beyond_the_approach_is_refused():
    with pytest.raises(
        ConfigurationError, match=r"sight_m \(800\) reaches beyond incoming lane .* \(742.7 m long\)"
    ):
        run_one(ClairvoyantController(sight_m=800), "douglas-70th-v0", "0800", seed=0)


def _reset_without_simulation(objective: str, backend: str = "libsumo") -> str:
    planner = ClairvoyantController(objective=objective)
    planner.reset(ControllerContext(
        agents=("C",), timings=Timings(decision_s=1), phase_lanes={"C": ((1, 3), (0, 2))},
        lane_volumes_veh_h={"C": np.zeros((1, 4))}, downstream={"C": (None,) * 4}, duration_s=3600.0,
        backend=backend,
    ))  # fmt: skip
    return "reset"


@pytest.mark.sumo
def test_an_episode_on_traci_is_refused():
    # forking a process that talks to a SUMO server would leave every child on the parent's socket
    for objective in ("stopped-delay", "time-loss"):
        with pytest.raises(ConfigurationError, match="run it on the libsumo backend, not 'traci'"):
            _reset_without_simulation(objective, backend="traci")
    env = parallel_env("douglas-70th-v0", backend="traci")
    try:
        env.reset(seed=0)
        assert controller_context(env).backend == "traci"
    finally:
        env.close()


def test_the_time_loss_objective_needs_an_in_process_simulation():
    # in a fresh process, where no libsumo simulation runs
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        assert pool.submit(_reset_without_simulation, "stopped-delay").result() == "reset"
        with pytest.raises(ConfigurationError, match="read the simulation in-process: run it on the libsumo"):
            pool.submit(_reset_without_simulation, "time-loss").result()


@pytest.mark.sumo
def test_a_scenario_of_several_signals_is_refused(capsys):
    with pytest.raises(ConfigurationError, match="controls one signal; this scenario has 3"):
        run_one(ClairvoyantController(), "arterial-3-v0", "0800", seed=0)
    assert main(["run", "--controller", "clairvoyant", "--scenario", "arterial-3-v0"]) == 2
    assert "controls one signal" in capsys.readouterr().err


def test_an_evaluation_of_several_signals_is_refused_before_any_run(tmp_path, capsys):
    # before: each run failed alone, and the folder of failures blocked a second try
    out = tmp_path / "e"
    command = ["evaluate", "--controller", "clairvoyant-time-loss-sight-137.9m", "--scenario",
               "arterial-3-v0", "--seeds", "0-1", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(command) == 2
    assert "controls one signal; this scenario has 3" in capsys.readouterr().err
    assert not out.exists()
