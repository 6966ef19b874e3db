"""Baseline controllers on hand-made detector sequences (no SUMO)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from signal_marl import ConfigurationError, Timings
from signal_marl.controllers import (
    BASELINES,
    ActuatedController,
    ControllerContext,
    CoordinatedActuatedController,
    CoordinationPlan,
    FixedTimeController,
    HoldGroupController,
    MaxPressureController,
    WebsterController,
    _split,  # the splits of a coordinated plan, tested on their own
    controller_names,
    coordination_plans,
    make_controller,
    webster_timing,
)
from signal_marl.signals import CHANGE

# Lanes of the reference intersection in observation order: N, E, S, W; phase 0 = WE, phase 1 = NS.
PHASE_LANES = ((1, 3), (0, 2))


def context(
    volumes=None, agents=("C",), phase_lanes=None, downstream=None, travel_s=None
) -> ControllerContext:
    phase_lanes = phase_lanes or dict.fromkeys(agents, PHASE_LANES)
    return ControllerContext(
        agents=tuple(agents),
        timings=Timings(decision_s=1),
        phase_lanes=phase_lanes,
        lane_volumes_veh_h={a: np.array(volumes if volumes is not None else [[0.0] * 4]) for a in agents},
        downstream=downstream or {a: (None,) * 4 for a in agents},
        phase_groups=dict.fromkeys(agents, ("WE", "NS")),
        lane_travel_s=travel_s if travel_s is not None else {a: (30.0,) * 4 for a in agents},
    )


def info(elapsed, presence=(0, 0, 0, 0), phase=0, due=True, time_s=0.0, in_zone=(0, 0, 0, 0)):
    return {"elapsed_green_s": float(elapsed), "presence_veh": np.array(presence, dtype=float),
            "phase": float(phase), "due": float(due), "time_s": float(time_s),
            "in_zone_veh": np.array(in_zone, dtype=np.float32)}  # fmt: skip


def observation(queues, phase=0, elapsed=10.0):
    one_hot = [1.0, 0.0] if phase == 0 else [0.0, 1.0]
    return np.array([0.0] * 4 + list(queues) + one_hot + [elapsed], dtype=np.float32)


def drive(controller, infos):
    """Feed one info per second; return the elapsed green at which the controller changed first (chose
    another phase than the current one)."""
    for i in infos:
        action = controller.act({"C": observation([0] * 4)}, {"C": i})["C"]
        if (action != int(i["phase"])) if controller.action == "phase" else action == CHANGE:
            return i["elapsed_green_s"]
    return None


@pytest.mark.parametrize(("east_until", "west_until"), [(15, 13), (13, 15)])
def test_actuated_gaps_out_when_the_presence_detector_empties_and_a_call_waits(east_until, west_until):
    controller = ActuatedController()
    controller.reset(context())
    served_then_empty = [  # the green's lanes E (1) and W (3) empty one after the other: it waits for both
        info(e, presence=(1, int(e < east_until), 0, int(e < west_until))) for e in range(10, 40)
    ]
    assert drive(controller, served_then_empty) == 15


def test_actuated_refuses_an_environment_without_the_presence_detector():
    controller = ActuatedController()
    controller.reset(context())
    blind = info(20)
    del blind["presence_veh"]
    with pytest.raises(ConfigurationError, match="needs presence_detector=True"):
        controller.act({"C": observation([0] * 4)}, {"C": blind})


def test_actuated_rests_in_green_without_a_call():
    controller = ActuatedController()
    controller.reset(context())
    no_call = [info(e, presence=(0, 0, 0, 0)) for e in range(10, 200)]
    assert drive(controller, no_call) is None


def test_actuated_maxes_out_at_60_s_when_the_call_was_there_from_the_start():
    controller = ActuatedController()
    controller.reset(context())
    busy = [info(e, presence=(2, 1, 0, 1)) for e in range(10, 120)]
    assert drive(controller, busy) == 60


def test_actuated_max_out_timer_runs_only_while_a_call_waits():
    controller = ActuatedController()
    controller.reset(context())
    # Served lanes always occupied; the first call arrives at 30 s of green: 60 s of timer end at 89 s.
    seq = [info(e, presence=(1 if e >= 30 else 0, 1, 0, 1)) for e in range(10, 150)]
    assert drive(controller, seq) == 89


def test_actuated_timer_restarts_with_each_green():
    controller = ActuatedController()
    controller.reset(context())
    assert drive(controller, [info(e, presence=(2, 1, 0, 1)) for e in range(10, 120)]) == 60
    # Next green (phase 1): its lanes are N and S; the call is now on W.
    nxt = [info(e, presence=(1, 0, 1, 1), phase=1) for e in range(10, 120)]
    assert drive(controller, nxt) == 60


def test_actuated_timer_restarts_after_a_green_that_ended_at_min_green():
    controller = ActuatedController()
    controller.reset(context())
    # Phase 0 gaps out at its min green with a call on N (10 s on its timer); the next green is
    # first seen at 10 s too, its served lanes N and S always occupied, and a call on W from 30 s.
    assert drive(controller, [info(10, presence=(1, 0, 0, 0))]) == 10
    nxt = [info(e, presence=(1, 0, 1, 1 if e >= 30 else 0), phase=1) for e in range(10, 150)]
    assert drive(controller, nxt) == 89  # not 79: the first green's 10 s are not carried over


def test_actuated_ignores_agents_that_are_not_due():
    controller = ActuatedController()
    controller.reset(context())
    assert controller.act({"C": observation([0] * 4)}, {"C": info(20, presence=(1, 0, 0, 0), due=False)}) == {
        "C": 0
    }


# Three phases over the lanes N, E, S, W: WE through (E, W), a north-south left phase serving N only,
# NS through (N, S).
THREE_PHASES = {"C": ((1, 3), (0,), (0, 2))}


def test_actuated_skips_a_phase_without_a_call():
    controller = ActuatedController()
    controller.reset(context(phase_lanes=THREE_PHASES))
    assert controller.action == "phase"
    # WE gaps out with a call on S only: the N-only phase has none and is skipped.
    assert controller.act({"C": observation([0] * 4)}, {"C": info(12, presence=(0, 0, 1, 0))}) == {"C": 2}
    # A call on N calls both the N-only phase and NS: the next in the cycle comes first.
    assert controller.act({"C": observation([0] * 4)}, {"C": info(13, presence=(1, 0, 1, 0))}) == {"C": 1}
    # From NS (serving N and S), a call on E and W: back to phase 0 past the end of the cycle.
    nxt = info(12, presence=(0, 1, 0, 1), phase=2)
    assert controller.act({"C": observation([0] * 4)}, {"C": nxt}) == {"C": 0}


def test_max_pressure_chooses_the_phase_of_greatest_pressure():
    controller = MaxPressureController()
    controller.reset(context(phase_lanes=THREE_PHASES))
    # WE: 1 + 1 = 2; N only: 4; NS: 4 + 3 = 7 -> NS, straight from WE.
    assert controller.act({"C": observation([0] * 4)}, {"C": info(20, in_zone=(4, 1, 3, 1))}) == {"C": 2}
    # a tie between the two others: the next in the cycle
    assert controller.act({"C": observation([0] * 4)}, {"C": info(20, in_zone=(4, 1, 0, 1))}) == {"C": 1}
    # WE holds the most: keep
    assert controller.act({"C": observation([0] * 4)}, {"C": info(20, in_zone=(4, 3, 0, 2))}) == {"C": 0}


def test_pretimed_changes_at_exactly_60_s_of_green():
    controller = FixedTimeController()
    controller.reset(context())
    assert controller.decision_s == 1
    assert drive(controller, [info(e) for e in range(10, 100)]) == 60


def test_pretimed_runs_the_networks_own_greens_never_below_the_minimum():
    controller = FixedTimeController()
    controller.reset(dataclasses.replace(context(), phase_green_s={"C": (42.0, 4.0)}))
    assert controller.greens_s("C", 0.0) == [42.0, 10]
    assert drive(controller, [info(e) for e in range(10, 100)]) == 42
    assert drive(controller, [info(e, phase=1) for e in range(10, 100)]) == 10


def test_webster_worked_example():
    # y = (0.3, 0.2), L = 10 s: C0 = (1.5 * 10 + 5) / (1 - 0.5) = 40 s; greens 30 * 0.3/0.5, 30 * 0.2/0.5.
    cycle, greens = webster_timing([0.3, 0.2], lost_time_s=10, min_green_s=5)
    assert cycle == pytest.approx(40.0)
    assert greens == pytest.approx([18.0, 12.0])


def test_webster_limits():
    assert webster_timing([0.6, 0.5], 10, 10) == (150.0, pytest.approx([140 * 0.6 / 1.1, 140 * 0.5 / 1.1]))
    assert webster_timing([0.0, 0.0], 10, 10) == (30.0, [10.0, 10.0])
    cycle, greens = webster_timing([0.05, 0.05], 10, 10)  # C0 = 20 / 0.9 = 22.2 s < 10 + 2 * 10
    assert cycle == 30.0 and greens == [10.0, 10.0]


def test_webster_controller_times_each_hour_from_its_volumes():
    # Hour 0: NS y = 180/1800 = 0.1, WE y = 540/1800 = 0.3, L = 2 * (4 + 1) = 10 s
    #   C0 = 20 / 0.6 = 33.3 s; WE green = 23.3 * 0.75 = 17.5 -> 18; NS = 5.8 -> min green 10.
    # Hour 1: NS y = 0.25, WE y = 0.25: C0 = 20 / 0.5 = 40 s; both greens 15.
    controller = WebsterController()
    controller.reset(context(volumes=[[180, 540, 90, 360], [450, 450, 450, 450]]))
    assert list(controller.greens_s("C", 100.0)) == [18, 10]
    assert list(controller.greens_s("C", 3700.0)) == [15, 15]
    assert drive(controller, [info(e, time_s=3600 + e) for e in range(10, 60)]) == 15


def test_coordination_counts_a_phase_held_at_its_minimum_green_as_lost_time():
    # WE y = 566/1800 = 0.3144, NS y = 65/1800 = 0.0361, L = 2 * (4 + 1) = 10 s. Webster: C0 = 20 /
    # 0.6494 = 30.8 s, where NS's share (20.8 * 0.0361 / 0.3506 = 2.1 s) is below the 10 s minimum;
    # held there and counted as lost time: C0 = (1.5 * 20 + 5) / (1 - 0.3144) = 51.05 -> 52 s,
    # WE green 52 - 10 - 10 = 32 s.
    (plan,) = coordination_plans(context(volumes=[[65, 566, 59, 430]]), 0).values()
    assert (plan.cycle_s, plan.greens_s, plan.offset_s, plan.coordinated_phase) == (52, (32, 10), 0, 0)
    assert (plan.start_s(0), plan.start_s(1)) == (0, 37)
    (plan,) = coordination_plans(context(volumes=[[65, 566, 59, 430]]), 0, cycle_s=80).values()
    assert (plan.cycle_s, plan.greens_s) == (80, (60, 10))


# Two signals, J1 west of J2: J1's west approach (lane 3) feeds J2's (eastbound), J2's east
# approach (lane 1) feeds J1's (westbound), 18.24 s of free flow each way.
CORRIDOR = {"J1": (None, None, None, ("J2", 3)), "J2": (None, ("J1", 1), None, None)}
CORRIDOR_TRAVEL_S = {a: (30.0, 18.24, 30.0, 18.24) for a in ("J1", "J2")}


@pytest.mark.parametrize(("east", "west", "offset"), [(600, 400, 18), (400, 600, 53 - 18)])
def test_coordination_offsets_give_the_heavier_direction_its_green_wave(east, west, offset):
    # y = 600 / 1800 = 0.333 (WE), 100 / 1800 = 0.056 (NS, held at 10 s): C0 = 35 / 0.667 = 52.5 -> 53 s.
    # Eastbound heavier: J2's WE green starts 18.24 s after J1's; westbound heavier: 18.24 s before.
    volumes = [[100, west, 100, east]]
    c = context(volumes=volumes, agents=("J1", "J2"), downstream=CORRIDOR, travel_s=CORRIDOR_TRAVEL_S)
    plans = coordination_plans(c, 0)
    assert {a: (p.cycle_s, p.greens_s, p.offset_s) for a, p in plans.items()} == {
        "J1": (53, (33, 10), 0),
        "J2": (53, (33, 10), offset),
    }


def test_coordination_needs_the_links_travel_times():
    c = context(agents=("J1", "J2"), downstream=CORRIDOR, travel_s={}, volumes=[[100, 400, 100, 600]])
    with pytest.raises(ConfigurationError, match="needs lane_travel_s"):
        coordination_plans(c, 0)


def three_phase_context() -> ControllerContext:
    """Phases NS (lanes N, S), WE-east (lane E), WE-west (lane W)."""
    return ControllerContext(
        agents=("C",), timings=Timings(decision_s=1), phase_lanes={"C": ((0, 2), (1,), (3,))},
        lane_volumes_veh_h={"C": np.array([[100.0, 200.0, 100.0, 600.0]])}, downstream={"C": (None,) * 4},
        phase_groups={"C": ("NS", "WE", "WE")},
    )  # fmt: skip


def test_coordination_picks_the_heaviest_phase_of_the_coordinated_group_and_keeps_minimum_greens():
    # Phases NS (lanes N, S), WE-east, WE-west: y = 100, 200, 600 / 1800 = 0.056, 0.111, 0.333;
    # L = 3 * 5 = 15 s. Webster: C0 = (22.5 + 5) / 0.5 = 55 s, where NS's and WE-east's shares (40 *
    # 0.111 = 4.4 s, 8.9 s) fall below 10 s: held there, C0 = (1.5 * 35 + 5) / 0.667 = 86.25 -> 87 s.
    # Of the 87 - 15 - 30 = 42 s above the minimums, WE-east's Webster green of 72 * 0.222 = 16.0 s
    # claims 6.0 and WE-west's 48.0 s 38.0: 42 * 6 / 44 = 5.73 and 36.27 -> 10, 16, 46 (largest
    # remainder). WE is the coordinated group (0.444 > 0.056), WE-west its heavier phase.
    c = three_phase_context()
    (plan,) = coordination_plans(c, 0).values()
    assert (plan.cycle_s, plan.greens_s, plan.coordinated_phase) == (87, (10, 16, 46), 2)
    assert [plan.start_s(k) for k in range(3)] == [51, 66, 0]  # the cycle counts from WE-west's green
    (plan,) = coordination_plans(c, 0, cycle_s=60).values()  # 45 s of green: only WE-west's above 10 s
    assert plan.greens_s == (10, 10, 25)
    with pytest.raises(ConfigurationError, match=r"cycle_s=44 is shorter than .* a signal \(45 s\)"):
        coordination_plans(c, 0, cycle_s=44)


def test_coordination_splits_by_largest_remainders_never_below_the_minimum():
    # 42 s of green, 2 s above four 10 s minimums. Webster's greens 10.6, 10.6, 10.8 and 10.0 s
    # claim 0.6, 0.6, 0.8 and 0 of them: 0.6, 0.6, 0.8, 0 s -> the largest remainders take the two
    # seconds, the first of the tied 0.6 before the second. (Each rounded, and the last phase given
    # what is left, the greens would be 11, 11, 11 and 9 s.)
    assert _split(62, 20, [10.6, 10.6, 10.8, 10.0], 10) == [11, 10, 11, 10]
    assert _split(62, 20, [1, 1, 1, 1], 10) == [11, 11, 10, 10]  # 0.5 s each: the first two
    assert _split(30, 10, [0.0, 0.0], 10) == [10, 10]  # no demand: the minimums


@pytest.mark.parametrize("cycle_s", [0, -60, 80.0, True, "80"])
def test_coordinated_refuses_a_cycle_that_is_not_a_positive_whole_number(cycle_s):
    with pytest.raises(ConfigurationError, match="cycle_s must be a whole number of seconds"):
        CoordinatedActuatedController(cycle_s)
    with pytest.raises(ConfigurationError, match="cycle_s must be a whole number of seconds"):
        coordination_plans(three_phase_context(), 0, cycle_s)
    assert CoordinatedActuatedController(np.int64(80)).cycle_s == 80


def test_a_coordinated_cycle_is_named_so_that_its_rows_stay_apart():
    assert (make_controller("coordinated").name, make_controller("coordinated").cycle_s) == (
        "coordinated",
        None,
    )
    eighty = make_controller("coordinated-80s")
    assert (eighty.name, eighty.cycle_s) == ("coordinated-80s", 80)
    assert CoordinatedActuatedController(100).name == "coordinated-100s"
    with pytest.raises(ConfigurationError, match="cycle_s must be a whole number of seconds or None, got 0"):
        make_controller("coordinated-0s")
    for name in ("coordinated-80", "coordinated-s", "coordinated-8.5s"):
        with pytest.raises(ConfigurationError, match=f"unknown controller '{name}'.*coordinated-<cycle>s"):
            make_controller(name)


@pytest.mark.parametrize(("starts_at", "changes_after"), [(70, 15), (65, 20), (55, 30), (50, 35)])
def test_coordinated_side_phase_that_begins_early_keeps_to_its_force_off(starts_at, changes_after):
    # Cycle 90 s: WE-west (coordinated) green 0-30 s, NS 35-60 s, WE-east 65-85 s. NS gapping out
    # after its 10 s minimum lets WE-east begin up to 15 s early (at 50 s); late or early, vehicles
    # on its lane keep it to its force-off at 85 s.
    controller = CoordinatedActuatedController()
    controller.reset(three_phase_context())
    controller.plans = [{"C": CoordinationPlan(90, (25, 20, 30), 0, 2, 5)}]
    infos = [info(e, phase=1, time_s=starts_at + e, presence=(0, 1, 0, 1)) for e in range(10, 60)]
    assert drive(controller, infos) == changes_after


def _coordinated():
    # WE y = 540 / 1800 = 0.3, NS 0.2, Y = 0.5: C0 = 20 / 0.5 = 40 s, greens 30 * 0.6 = 18 and 12 s; WE,
    # the heavier, is coordinated: its green from the local zero (offset 0) to its yield point at 18 s,
    # NS's from 23 s to its force-off at 35 s. WE may yield from 18 s to 18 + 12 - 10 = 20 s.
    controller = CoordinatedActuatedController()
    controller.reset(context(volumes=[[360, 540, 360, 540]]))
    assert (controller.plans[0]["C"].cycle_s, controller.plans[0]["C"].greens_s) == (40, (18, 12))
    return controller


NS_CALL = (1, 0, 0, 0)


@pytest.mark.parametrize(("call_from", "changes_at"), [(0, 18), (19, 19), (20, 20), (21, 58), (70, 98)])
def test_coordinated_phase_yields_to_a_call_only_in_its_window(call_from, changes_at):
    controller = _coordinated()
    infos = [
        info(e, phase=0, time_s=e, presence=NS_CALL if e >= call_from else (0, 0, 0, 0))
        for e in range(10, 200)
    ]
    assert drive(controller, infos) == changes_at


def test_coordinated_phase_rests_in_green_without_a_call():
    assert (
        drive(_coordinated(), [info(e, phase=0, time_s=e, presence=(0, 1, 0, 1)) for e in range(10, 500)])
        is None
    )


def test_coordinated_side_street_gaps_out_or_is_forced_off_at_its_split_end():
    controller = _coordinated()
    side = [info(e, phase=1, time_s=23 + e, presence=(1, 1, 1, 1)) for e in range(10, 60)]
    assert drive(controller, side) == 12  # forced off at 35 s although vehicles remain
    empties = [
        info(e, phase=1, time_s=23 + e, presence=NS_CALL if e < 11 else (0, 1, 0, 1)) for e in range(10, 60)
    ]
    assert drive(controller, empties) == 11  # gapped out: WE green from 39 s, early
    late = [info(e, phase=1, time_s=24 + e, presence=(1, 1, 1, 1)) for e in range(10, 60)]
    assert drive(controller, late) == 11  # started 1 s late (a late yield): still forced off at 35 s
    # After an early return, WE keeps its green to its yield point (58 s), not 18 s on from its start.
    back = [info(e, phase=0, time_s=38 + e, presence=NS_CALL) for e in range(10, 60)]
    assert drive(controller, back) == 20


def test_coordinated_phase_back_more_than_half_a_cycle_early_keeps_to_its_yield_point():
    # Cycle 70 s, WE 10 s from the local zero, NS 50 s from 15 s to its force-off at 65 s. NS gaps out
    # at 25 s: WE is green from 30 s, 40 s early, and holds to its yield point at 80 s.
    controller = _coordinated()
    controller.plans = [{"C": CoordinationPlan(70, (10, 50), 0, 0, 5)}]
    assert (
        drive(controller, [info(e, phase=0, time_s=30 + e, presence=NS_CALL) for e in range(10, 100)]) == 50
    )


def test_max_pressure_counts_every_vehicle_in_the_zone_less_the_downstream_ones():
    agents = ("J1", "J2")
    downstream = {"J1": (None, None, None, ("J2", 3)), "J2": (None, None, None, None)}
    controller = MaxPressureController()
    controller.reset(context(agents=agents, downstream=downstream))
    halted = {"J1": observation([1, 0, 0, 0]), "J2": observation([0, 0, 0, 0])}  # not what it reads
    # J1: WE lanes (1, 3) hold 2 + 6 = 8, but lane 3 feeds J2's lane 3 holding 5 -> pressure 3;
    # NS lanes hold 2 + 2 = 4 > 3 -> change. Without the downstream vehicles 8 > 4 -> keep. J2 is not
    # due (mid-change): its vehicles count as they are now.
    infos = {"J1": info(20, in_zone=(2, 2, 2, 6)), "J2": info(20, due=False, in_zone=(0, 0, 0, 5))}
    assert controller.act(halted, infos) == {"J1": 1, "J2": 0}
    infos["J2"] = info(20, due=False)
    assert controller.act(halted, infos)["J1"] == 0
    # A green's platoon still moving counts: one halted car on red does not cut it off.
    infos["J1"] = info(20, in_zone=(1, 5, 0, 4))
    assert controller.act(halted, infos)["J1"] == 0


def test_max_pressure_keeps_its_green_on_a_tie():
    controller = MaxPressureController()
    controller.reset(context())
    for in_zone in [(0, 0, 0, 0), (2, 1, 2, 3), (3, 3, 3, 3)]:  # empty, and equal pressures (N, E, S, W)
        assert controller.act({"C": observation([0] * 4)}, {"C": info(20, in_zone=in_zone)}) == {"C": 0}
    assert controller.act({"C": observation([0] * 4)}, {"C": info(20, in_zone=(2, 1, 2, 0))}) == {"C": 1}


def test_registry_of_controllers():
    assert set(BASELINES) <= set(controller_names())
    assert make_controller("actuated").name == "actuated"
    with pytest.raises(ConfigurationError, match="unknown controller 'actuatd'; valid: \\['pretimed'"):
        make_controller("actuatd")


def test_hold_group_changes_only_to_reach_its_group_and_then_keeps():
    hold_ns, hold_we, hold_other = (HoldGroupController(group) for group in ("NS", "WE", "EW"))
    for controller in (hold_ns, hold_we, hold_other):
        controller.reset(context())
    act = lambda c, i: c.act({"C": observation([5] * 4)}, {"C": i})["C"]  # noqa: E731
    assert act(hold_ns, info(10, phase=0)) == 1  # due on the other group's green: change
    assert act(hold_ns, info(10, phase=0, due=False)) == 0  # not due: nothing to decide
    assert act(hold_ns, info(500, phase=1, presence=(9, 9, 9, 9))) == 0  # its own green: keep forever
    assert act(hold_we, info(500, phase=0, presence=(9, 9, 9, 9))) == 0
    assert act(hold_other, info(10, phase=0)) == 0  # a group the plan does not have: never change
    assert hold_ns.name == "hold-NS"
