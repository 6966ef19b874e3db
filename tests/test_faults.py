"""Detector faults: each mode on hand-computed cases (the fault layer alone, then in the environment),
ground truth untouched, windows, per-episode draws from the seed, and bad input refused."""

from __future__ import annotations

import numpy as np
import pytest

import signal_marl
from signal_marl import ConfigurationError, DetectorFault
from signal_marl.controllers import ActuatedController, ControllerContext
from signal_marl.diagnostics import (
    ERRATIC,
    MAX_PRESENCE,
    NO_ACTIVITY,
    DetectorDiagnostics,
    DiagnosticsMonitor,
)
from signal_marl.faults import EMPTY, STUCK_ON, FaultLayer
from signal_marl.simulation import lane_length

LANES = ["E2C_0", "S2C_0", "W2C_0", "N2C_0"]  # douglas-70th-v0's incoming lanes, in observation order
N = len(LANES)
QUEUE, TRAVEL = slice(N, 2 * N), slice(0, N)
W = LANES.index("W2C_0")


def layer(*faults: DetectorFault, seed: int = 0) -> FaultLayer:
    """A fault layer over one loop ``L`` and one lane-area detector ``A`` of lane ``x``, reset."""
    detectors = {"advance": {"x": "L"}, "queue": {"x": "A"}, "stopbar": {"x": "L"}}
    faults_layer = FaultLayer(faults, detectors)
    faults_layer.reset(np.random.default_rng(seed))
    return faults_layer


# -- the fault layer alone ----------------------------------------------------------------------------


def test_a_delayed_loop_reports_each_passage_exactly_delay_s_later_even_past_the_window():
    faults = layer(DetectorFault(detector="advance", mode="delay", delay_s=3, start_s=5, end_s=9))
    reported = {t: faults.loop("L", [f"v{t}"], t)[0] for t in range(1, 16)}
    assert reported == {
        1: ["v1"], 2: ["v2"], 3: ["v3"], 4: ["v4"],  # before the window: on time
        5: [], 6: [], 7: [],
        8: ["v5"], 9: ["v6", "v9"], 10: ["v7", "v10"], 11: ["v8", "v11"],  # v9 on: after the window
        12: ["v12"], 13: ["v13"], 14: ["v14"], 15: ["v15"],
    }  # fmt: skip


def test_a_delayed_lane_area_detector_reads_delay_s_seconds_back_within_its_window():
    faults = layer(DetectorFault(detector="queue", mode="delay", delay_s=2, start_s=1, end_s=6))
    read = [faults.area("A", (t, t + 1, float(t)), t)[0] for t in range(8)]
    assert read == [0, 0, 0, 1, 2, 3, 6, 7]  # t=1: two seconds back is before the start: empty


def test_stuck_loops_read_no_passage_and_stuck_on_shows_a_vehicle():
    off = layer(DetectorFault(detector="advance", mode="stuck-off"))
    on = layer(DetectorFault(detector="advance", mode="stuck-on"))
    assert off.loop("L", ["a", "b"], 3) == ([], 0, False)
    assert on.loop("L", ["a", "b"], 3) == ([], 0, True)
    assert layer(DetectorFault(detector="queue", mode="stuck-off")).area("A", (4, 5, 1.0), 3) == EMPTY
    assert layer(DetectorFault(detector="queue", mode="stuck-on")).area("A", (4, 5, 1.0), 3) == STUCK_ON


def test_chatter_at_3600_per_hour_adds_one_passage_and_one_stopped_vehicle_a_second():
    faults = layer(DetectorFault(detector="advance", mode="chatter", rate_veh_h=3600))
    assert [faults.loop("L", ["a"] * (t % 2), t) for t in range(3)] == [([], 1, None), (["a"], 1, None),
                                                                          ([], 1, None)]  # fmt: skip
    area = layer(DetectorFault(detector="queue", mode="chatter", rate_veh_h=3600))
    assert area.area("A", (1, 3, 8.0), 0) == (2, 4, 6.0)  # the spurious vehicle stands: mean 3 * 8 / 4
    assert area.area("A", EMPTY, 1) == (1, 1, 0.0)
    silent = layer(DetectorFault(detector="advance", mode="chatter", rate_veh_h=0))
    assert all(silent.loop("L", [], t) == ([], 0, None) for t in range(100))


def test_count_noise_is_whole_vehicles_never_negative_and_at_most_k_off():
    k = 2
    faults = layer(DetectorFault(detector="queue", mode="count-noise", noise_veh=k))
    errors = []
    for t in range(2000):
        halting, vehicles = t % 4, t % 4 + t % 3
        read_halting, read_vehicles, _ = faults.area("A", (halting, vehicles, 3.0), t)
        assert 0 <= read_halting <= read_vehicles
        assert abs(read_vehicles - vehicles) <= k and abs(read_halting - halting) <= k
        errors.append(read_vehicles - vehicles)
    assert set(errors) == set(range(-k, k + 1))
    loop = layer(DetectorFault(detector="advance", mode="count-noise", noise_veh=1))
    counts = []
    for t in range(2000):
        kept, spurious, _ = loop.loop("L", ["a"], t)
        assert kept in ([], ["a"]) and spurious >= 0
        counts.append(len(kept) + spurious)
    assert set(counts) == {0, 1, 2}  # each passage counted 1 + e times, e in {-1, 0, 1}
    assert abs(np.mean(counts) - 1) < 0.1


def test_a_dropped_reading_repeats_the_last_one_and_a_dropped_loop_second_loses_its_passages():
    faults = layer(DetectorFault(detector="queue", mode="drop", drop_probability=1, start_s=2))
    assert [faults.area("A", (t, t, 1.0), t)[0] for t in range(6)] == [0, 1, 1, 1, 1, 1]
    loop = layer(DetectorFault(detector="advance", mode="drop", drop_probability=0.5))
    lost = sum(not loop.loop("L", ["a"], t)[0] for t in range(4000))
    assert 1800 < lost < 2200


def test_faults_on_one_detector_compose_in_order():
    faults = layer(
        DetectorFault(detector="queue", mode="stuck-on"),
        DetectorFault(detector="queue", mode="chatter", rate_veh_h=3600),
    )
    assert faults.area("A", (5, 6, 2.0), 0) == (2, 2, 0.0)


def test_each_fault_is_drawn_per_episode_with_its_probability():
    faults = FaultLayer(
        [DetectorFault(detector="advance", mode="stuck-off", probability=0.25)], {"advance": {"x": "L"}}
    )
    rng = np.random.default_rng(0)
    active = []
    for _ in range(400):
        faults.reset(rng)
        active.append(bool(faults.drawn))
        assert faults.faulted == ({"L"} if faults.drawn else set())
    assert 0.2 < np.mean(active) < 0.3
    faults.reset(None)
    assert faults.drawn == () and not faults.faulted


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"detector": "loop", "mode": "drop"}, "unknown detector 'loop'; valid: ['advance', 'stopbar'"),
        ({"detector": "queue", "mode": "broken"}, "unknown fault mode 'broken'; valid: ['stuck-off'"),
        ({"detector": "queue", "mode": "stuck-on", "start_s": 60, "end_s": 30},
         "end_s must be after start_s (60) or None (for the whole episode), got 30"),
        ({"detector": "queue", "mode": "stuck-on", "start_s": -1}, "start_s must be seconds >= 0, got -1"),
        ({"detector": "queue", "mode": "stuck-on", "probability": 1.5},
         "probability must be a probability from 0 to 1, got 1.5"),
        ({"detector": "queue", "mode": "drop", "drop_probability": -0.1},
         "drop_probability must be a probability from 0 to 1, got -0.1"),
        ({"detector": "queue", "mode": "count-noise", "noise_veh": -1},
         "noise_veh must be a whole number >= 0, got -1"),
        ({"detector": "queue", "mode": "count-noise", "noise_veh": 1.5},
         "noise_veh must be a whole number >= 0, got 1.5"),
        ({"detector": "queue", "mode": "delay", "delay_s": -2},
         "delay_s must be a whole number >= 0, got -2"),
        ({"detector": "queue", "mode": "chatter", "rate_veh_h": 4000},
         "rate_veh_h must be from 0 to 3600 per hour, got 4000"),
        ({"detector": "queue", "mode": "delay"}, "a delay fault needs delay_s"),
        ({"detector": "queue", "mode": "stuck-off", "delay_s": 3},
         "delay_s is the delay mode's parameter; a stuck-off fault takes no parameter: leave delay_s out"),
        ({"detector": "queue", "mode": "drop", "drop_probability": 0.5, "noise_veh": 1},
         "noise_veh is the count-noise mode's parameter; a drop fault takes drop_probability"),
        ({"detector": "queue", "mode": "drop", "drop_probability": 0.5, "lane": 3},
         "lane must be a lane id or None (every lane), got 3"),
    ],
)  # fmt: skip
def test_bad_fault_specs_are_refused_saying_what_is_valid(kwargs, message):
    with pytest.raises(ConfigurationError) as error:
        DetectorFault(**kwargs)
    assert message in str(error.value)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"faults": DetectorFault(detector="queue", mode="stuck-on")},
         "faults must be a tuple of DetectorFault"),
        ({"faults": ["stuck-on"]}, "faults must hold DetectorFault specs only, got ['stuck-on']"),
        ({"faults": (DetectorFault(detector="queue", mode="stuck-on"),), "sensors": "oracle"},
         "faults act on detectors, and sensors='oracle' reads ground truth"),
        ({"faults": (DetectorFault(detector="queue", lane="W2C_1", mode="stuck-on"),)},
         "a queue fault on lane 'W2C_1': no such lane has a queue detector; valid lanes: ['E2C_0', "
         "'N2C_0', 'S2C_0', 'W2C_0']"),
        ({"faults": (DetectorFault(detector="exit", lane="W2C_0", mode="stuck-on"),)},
         "valid lanes: ['C2E_0', 'C2N_0', 'C2S_0', 'C2W_0']"),
        ({"faults": (DetectorFault(detector="presence", mode="stuck-on"),), "presence_detector": False},
         "a presence fault: this environment has no presence detector (presence_detector=False)"),
    ],
)  # fmt: skip
def test_bad_faults_overrides_are_refused_when_the_env_is_built(overrides, message):
    with pytest.raises(ConfigurationError) as error:
        signal_marl.parallel_env("douglas-70th-v0", **overrides)
    assert message in str(error.value)


def test_faults_may_be_given_as_a_list():
    fault = DetectorFault(detector="queue", mode="stuck-on")
    assert signal_marl.EnvConfig(faults=[fault]).faults == (fault,)


# -- in the environment ---------------------------------------------------------------------------


def keep_steps(env, steps: int, seed: int = 0, change_every: int = 0) -> list[tuple[dict, dict]]:
    """(observation, info) of agent C at reset and after each step (keep, or change every
    ``change_every`` steps)."""
    observations, infos = env.reset(seed=seed)
    record = [(observations["C"], infos["C"])]
    for step in range(steps):
        action = int(change_every > 0 and step % change_every == change_every - 1)
        observations, _, _, _, infos = env.step({"C": action})
        record.append((observations["C"], infos["C"]))
    return record


def readings(make_env, faults, steps: int, seed: int = 0, change_every: int = 0, **overrides):
    """:func:`keep_steps` on douglas-70th-v0 at 17:00 with ``faults``, its env closed after."""
    env = make_env(demand="1700", faults=faults, **overrides)
    record = keep_steps(env, steps, seed, change_every)
    env.close()
    return record


def test_ground_truth_is_the_same_with_and_without_faults_and_the_readings_are_not(make_env, tmp_path):
    every_mode = (
        DetectorFault(detector="advance", mode="stuck-off", lane="W2C_0"),
        DetectorFault(detector="stopbar", mode="stuck-on", lane="E2C_0"),
        DetectorFault(detector="queue", mode="count-noise", noise_veh=2),
        DetectorFault(detector="presence", mode="chatter", rate_veh_h=1200),
        DetectorFault(detector="exit", mode="drop", drop_probability=0.3),
        DetectorFault(detector="advance", mode="delay", delay_s=4, lane="N2C_0"),
    )
    runs = []
    for name, faults in (("clean", ()), ("faulty", every_mode)):
        env = make_env(demand="1700", duration_s=400, measure=True, faults=faults, output_dir=tmp_path / name)
        record = keep_steps(env, 40, change_every=5)
        runs.append((record, env.queue_log["C"].copy(), env.pending_vehicles()))
        env.close()
    (clean, clean_log, clean_pending), (faulty, faulty_log, faulty_pending) = runs
    assert [i["true_queue_veh"].tolist() for _, i in clean] == [
        i["true_queue_veh"].tolist() for _, i in faulty
    ]
    np.testing.assert_array_equal(clean_log, faulty_log)
    assert clean_pending == faulty_pending
    trips = [
        [line for line in (tmp_path / name / "tripinfo.xml").read_text().splitlines() if "<tripinfo " in line]
        for name in ("clean", "faulty")
    ]
    assert trips[0] == trips[1] and len(trips[0]) > 50
    assert any(not np.array_equal(a, b) for (a, _), (b, _) in zip(clean, faulty, strict=True))
    for key in ("in_zone_veh", "presence_veh"):
        assert any(not np.array_equal(a[key], b[key]) for (_, a), (_, b) in zip(clean, faulty, strict=True))


def test_a_stuck_off_advance_loop_zeroes_its_lane_and_leaves_the_others_as_they_were(make_env):
    runs = [
        readings(make_env, faults, 60, change_every=6)
        for faults in ((), (DetectorFault(detector="advance", lane="W2C_0", mode="stuck-off"),))
    ]
    others = [k for k in range(N) if k != W]
    for (clean_obs, clean_info), (obs, info) in zip(*runs, strict=True):
        assert obs[W] == 0 and info["in_zone_veh"][W] == 0  # its travel time and count read nothing
        np.testing.assert_array_equal(obs[others], clean_obs[others])
        np.testing.assert_array_equal(obs[QUEUE], clean_obs[QUEUE])  # its queue detector still works
        np.testing.assert_array_equal(info["in_zone_veh"][others], clean_info["in_zone_veh"][others])
    assert max(clean_info["in_zone_veh"][W] for _, clean_info in runs[0]) >= 3


def test_a_delayed_queue_detector_reads_the_queue_of_delay_s_seconds_before(make_env):
    # every step keeps for 3 s: a 3 s delay reads the previous step's queue
    delayed = DetectorFault(detector="queue", mode="delay", delay_s=3, start_s=40)
    clean, faulty = (readings(make_env, f, 40) for f in ((), (delayed,)))
    times = [info["time_s"] for _, info in clean]
    assert times[:3] == [10, 13, 16]
    for k, time_s in enumerate(times):
        expected = clean[k - 1][0][QUEUE] if time_s >= 40 else clean[k][0][QUEUE]
        np.testing.assert_array_equal(faulty[k][0][QUEUE], expected)
    assert max(obs[QUEUE].max() for obs, _ in clean) >= 5


def test_a_fault_acts_only_from_start_s_to_end_s(make_env):
    window = DetectorFault(detector="queue", mode="stuck-on", start_s=40, end_s=100)
    clean, faulty = (readings(make_env, f, 40) for f in ((), (window,)))
    for (clean_obs, info), (obs, _) in zip(clean, faulty, strict=True):
        expected = np.ones(N) if 40 <= info["time_s"] < 100 else clean_obs[QUEUE]
        np.testing.assert_array_equal(obs[QUEUE], expected)
    assert any(obs[QUEUE].max() > 1 for obs, info in clean if 40 <= info["time_s"] < 100)


def test_a_dropped_queue_detector_holds_its_last_reading(make_env):
    # from t = 59 every second's reading is missing: it holds t = 58's, a decision time (10 + 3 * 16)
    dropped = DetectorFault(detector="queue", mode="drop", drop_probability=1, start_s=59)
    clean, faulty = (readings(make_env, f, 30) for f in ((), (dropped,)))
    at_58 = next(obs[QUEUE] for obs, info in clean if info["time_s"] == 58)
    for (clean_obs, info), (obs, _) in zip(clean, faulty, strict=True):
        np.testing.assert_array_equal(obs[QUEUE], at_58 if info["time_s"] > 58 else clean_obs[QUEUE])
    assert not all(np.array_equal(obs[QUEUE], at_58) for obs, info in clean if info["time_s"] > 58)


def test_a_stuck_on_advance_loop_holds_the_gap_at_zero_and_counts_nobody(make_env):
    stuck = DetectorFault(detector="advance", lane="W2C_0", mode="stuck-on")
    env = make_env(demand="1700", observation="timed", faults=(stuck,))
    entry = next(entry for entry in env.observation_layout("C") if entry.name == "since_arrival_s")
    since = slice(entry.start, entry.stop)
    record = keep_steps(env, 30)
    for obs, info in record[1:]:
        assert obs[since][W] == 0 and info["in_zone_veh"][W] == 0
        assert obs[since].max() > 0


def test_a_chattering_exit_loop_counts_one_spurious_discharge_a_second(make_env):
    chatter = DetectorFault(detector="exit", lane="C2E_0", mode="chatter", rate_veh_h=3600)
    clean, faulty = (readings(make_env, f, 20) for f in ((), (chatter,)))
    for (_, clean_info), (_, info) in zip(clean[1:], faulty[1:], strict=True):
        assert info["discharged_veh"] == clean_info["discharged_veh"] + 3  # 3 s per keep step


def test_random_faults_are_drawn_from_the_seed_at_each_reset(make_env):
    faults = tuple(
        DetectorFault(detector="queue", lane=lane, mode="stuck-on", probability=0.5) for lane in LANES
    )
    env = make_env(demand="1700", duration_s=30, faults=faults)
    draws = []
    for seed in (0, 0, 1, 2, 3):
        observations, _ = env.reset(seed=seed)
        draws.append(tuple(fault.lane for fault in env.active_faults))
        stuck = [LANES[k] for k in range(N) if observations["C"][QUEUE][k] == 1]
        assert set(draws[-1]) <= set(stuck)
    assert draws[0] == draws[1] and len(set(draws)) > 1

    def next_draws() -> list[tuple]:
        env.reset(seed=0)
        return [env.reset() and tuple(fault.lane for fault in env.active_faults) for _ in range(3)]

    assert next_draws() == next_draws()  # the draws of the resets without a seed follow from it too


def test_same_seed_same_faults_same_readings(make_env):
    noisy = (
        DetectorFault(detector="queue", mode="count-noise", noise_veh=1, probability=0.7),
        DetectorFault(detector="advance", mode="chatter", rate_veh_h=600),
    )
    runs = [readings(make_env, noisy, 40, seed=3, change_every=4) for _ in range(2)]
    for (a, info_a), (b, info_b) in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(info_a["in_zone_veh"], info_b["in_zone_veh"])


def test_counts_between_the_loops_reconcile_after_vehicles_vanish_between_them(make_env):
    # the issue's probe: vehicles taken out between the loops mid-episode; at 17:00 the west approach
    # is never empty, so emptying a zone only when its queue detector reads empty left them counted
    env = make_env(demand="1700")
    sim = env._sim
    keep_steps(env, 60, change_every=8)
    advance_at = [lane_length(lane) - d for lane, d in zip(LANES, env.advance_m["C"], strict=True)]

    def between_loops() -> list[list[str]]:
        return [[v for v, at in sim.lane_vehicles(lane).items() if at >= start]
                for lane, start in zip(LANES, advance_at, strict=True)]  # fmt: skip

    vanishing = between_loops()
    assert len(vanishing[W]) >= 10 and sum(map(len, vanishing)) >= 20
    sim.remove_vehicles([v for vehicles in vanishing for v in vehicles])
    for step in range(100):
        _, _, _, _, infos = env.step({"C": int(step % 8 == 7)})
        truth = [len(vehicles) for vehicles in between_loops()]
        np.testing.assert_array_equal(infos["C"]["in_zone_veh"], truth)


def test_a_stuck_off_stop_bar_loop_leaves_the_count_bounded_by_the_queue_detector(make_env):
    # no vehicle is counted out, but the count cannot exceed what the queue detector sees: it overcounts
    # only the vehicles that crossed the stop bar and are still on the detector
    stuck = DetectorFault(detector="stopbar", lane="W2C_0", mode="stuck-off")
    clean, faulty = (readings(make_env, f, 80, change_every=6) for f in ((), (stuck,)))
    over = [info["in_zone_veh"][W] - clean_info["in_zone_veh"][W] for (_, clean_info), (_, info) in
            zip(clean, faulty, strict=True)]  # fmt: skip
    assert 0 <= min(over) and max(over) <= 1
    assert max(info["in_zone_veh"][W] for _, info in clean) >= 5


# -- diagnostics ------------------------------------------------------------------------------------


def test_a_detector_held_on_is_flagged_max_presence_once_it_has_been_on_that_long():
    monitor = DiagnosticsMonitor(DetectorDiagnostics(max_presence_s=5, no_activity_s=100), 1)
    flags = []
    for t in range(1, 12):
        monitor.loop(0, occupied=t not in (3,), passages=0, now=t)
        flags.append(monitor.flags(0, t))
    assert flags == [0] * 8 + [MAX_PRESENCE] * 3  # on again from t = 4 after a break: flagged from t = 9


def test_a_detector_that_counts_nobody_is_flagged_no_activity_from_the_start_or_its_last_count():
    monitor = DiagnosticsMonitor(DetectorDiagnostics(no_activity_s=10), 1)
    flags = {}
    for t in range(1, 30):
        monitor.loop(0, occupied=False, passages=int(t == 12), now=t)
        flags[t] = monitor.flags(0, t)
    assert [t for t, f in flags.items() if f == NO_ACTIVITY] == [10, 11, *range(22, 30)]


def test_a_detector_counting_too_many_a_minute_is_flagged_erratic_until_they_age_out():
    monitor = DiagnosticsMonitor(DetectorDiagnostics(erratic_per_min=10), 1)
    flags = {}
    for t in range(1, 80):
        monitor.loop(0, occupied=False, passages=int(t <= 11), now=t)  # 11 passages, one a second
        flags[t] = monitor.flags(0, t)
    assert [t for t, f in flags.items() if f & ERRATIC] == list(range(11, 61))  # t = 61: the first aged out


def test_a_lane_area_detector_counts_the_rises_of_its_vehicle_count():
    monitor = DiagnosticsMonitor(DetectorDiagnostics(erratic_per_min=3, no_activity_s=4), 1)
    for t, vehicles in enumerate([1, 1, 3, 2, 3, 3], start=1):
        monitor.area(0, vehicles, t)
    assert monitor.flags(0, 6) == ERRATIC  # rises of 1, 2 and 1: 4 in the minute; the last at t = 5
    assert monitor.flags(0, 9) == ERRATIC | NO_ACTIVITY


@pytest.mark.parametrize("name", ["max_presence_s", "no_activity_s", "erratic_per_min"])
def test_bad_diagnostics_thresholds_are_refused(name):
    with pytest.raises(ConfigurationError, match=f"{name} must be a positive number, got 0"):
        DetectorDiagnostics(**{name: 0})
    with pytest.raises(ConfigurationError, match="diagnostics act on detectors"):
        signal_marl.parallel_env("douglas-70th-v0", sensors="oracle", diagnostics=DetectorDiagnostics())


def test_the_diagnostics_flag_the_failed_detectors_in_the_infos(make_env):
    faults = (
        DetectorFault(detector="advance", lane="W2C_0", mode="stuck-off"),
        DetectorFault(detector="stopbar", lane="E2C_0", mode="chatter", rate_veh_h=3600),
        DetectorFault(detector="presence", lane="N2C_0", mode="stuck-on"),
    )
    thresholds = DetectorDiagnostics(max_presence_s=60, no_activity_s=60, erratic_per_min=45)
    record = readings(make_env, faults, 60, change_every=6, diagnostics=thresholds)
    keys = ("advance_diagnostic", "stopbar_diagnostic", "queue_diagnostic", "presence_diagnostic")
    assert all(set(keys) <= set(info) for _, info in record)
    E, N = LANES.index("E2C_0"), LANES.index("N2C_0")
    for _, info in record:
        t = info["time_s"]
        assert info["advance_diagnostic"][W] == (NO_ACTIVITY if t >= 60 else 0)
        assert int(info["stopbar_diagnostic"][E]) & ERRATIC == (ERRATIC if t >= 46 else 0)
        assert int(info["presence_diagnostic"][N]) & MAX_PRESENCE == (MAX_PRESENCE if t >= 61 else 0)
    _, last = record[-1]
    assert last["time_s"] > 200 and not np.delete(last["advance_diagnostic"], W).any()
    # a queue detector over a busy approach is never empty for a minute: max presence, rightly
    assert not (last["queue_diagnostic"].astype(int) & (NO_ACTIVITY | ERRATIC)).any()


def test_actuated_places_a_recall_on_the_lanes_of_a_flagged_presence_detector():
    context = ControllerContext(
        agents=("C",), timings=signal_marl.Timings(), phase_lanes={"C": ((0, 2), (1, 3))},
        lane_volumes_veh_h={"C": np.zeros((1, N))}, downstream={"C": (None,) * N},
    )  # fmt: skip

    def first_change(diagnostic: tuple[int, ...] | None) -> float | None:
        controller = ActuatedController()
        controller.reset(context)
        for elapsed in range(10, 120):
            info = {"elapsed_green_s": float(elapsed), "presence_veh": np.zeros(N), "phase": 0.0, "due": 1.0,
                    "time_s": float(elapsed), "in_zone_veh": np.zeros(N, dtype=np.float32)}  # fmt: skip
            if diagnostic is not None:
                info["presence_diagnostic"] = np.array(diagnostic, dtype=np.float32)
            if controller.act({"C": np.zeros(11)}, {"C": info})["C"] != 0:
                return elapsed
        return None

    assert first_change(None) is None  # no vehicle anywhere: it rests in green
    assert first_change((0, NO_ACTIVITY, 0, 0)) == 10  # a failed detector of phase 1 calls it
    assert first_change((NO_ACTIVITY, NO_ACTIVITY, 0, 0)) == 60  # and one of the green's holds it to max-out


def actuated_queue_on(make_env, lane: str, **overrides) -> float:
    """The mean true queue on ``lane`` over 15 minutes at 17:00 under ``actuated``."""
    controller = ActuatedController()
    env = make_env(demand="1700", duration_s=900, measure=True, action="phase",
                   timings=signal_marl.Timings().for_agent(controller.decision_s, controller.max_out),
                   **overrides)  # fmt: skip
    observations, infos = env.reset(seed=0)
    controller.reset(ControllerContext(
        agents=("C",), timings=env.timings, phase_lanes=env.phase_lanes,
        lane_volumes_veh_h=env.lane_volumes_veh_h(), downstream=env.downstream_lanes,
        phase_cycle=env.phase_cycle,
    ))  # fmt: skip
    while env.agents:
        observations, _, _, _, infos = env.step(controller.act(observations, infos))
    queue = float(env.queue_log["C"][:, LANES.index(lane)].mean())
    env.close()
    return queue


def test_actuated_serves_a_phase_whose_presence_detectors_died_once_the_diagnostics_flag_them(make_env):
    dead = tuple(
        DetectorFault(detector="presence", lane=lane, mode="stuck-off") for lane in ("N2C_0", "S2C_0")
    )
    clean = actuated_queue_on(make_env, "N2C_0")
    never_called = actuated_queue_on(make_env, "N2C_0", faults=dead)
    recalled = actuated_queue_on(
        make_env, "N2C_0", faults=dead, diagnostics=DetectorDiagnostics(no_activity_s=60)
    )
    assert never_called > 5 * max(clean, 1.0)  # nobody calls the north-south phase
    assert recalled < 2 * max(clean, 1.0)


def test_a_pairing_group_of_several_lanes_counts_no_more_than_its_queue_detectors_see(make_env):
    # vehicles taken out between the loops of the turn lanes, whose vehicles change lanes between the
    # loops: the group's count (its vehicles counted in, not yet out) is reconciled as a whole
    env = make_env("douglas-70th-turns-v0", demand="1700")
    keep_steps(env, 150, change_every=8)
    bank, sim = env._sensors, env._sim
    groups = bank._shared_groups
    assert len(groups) == 4

    def zone_vehicles(lanes: list[int]) -> set[str]:
        return {
            v
            for i in lanes
            for lane, start, end in bank.placements[i].stretch(0.0, bank.placements[i].advance_m)
            for v, at in sim.lane_vehicles(lane).items()
            if start <= at <= end
        }

    vanished = [v for _, lanes in groups for v in zone_vehicles(lanes)]
    assert len(vanished) >= 10
    sim.remove_vehicles(vanished)
    for step in range(40):
        env.step({"C": int(step % 8 == 7)})
        for g, lanes in groups:
            assert len(bank._entries[g]) <= sum(bank._on_zone[i] for i in lanes)
