"""The environment's dynamics over SUMO: step timing, determinism, multi-agent semantics, sensors."""

from __future__ import annotations

import gc
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import signal_marl
from signal_marl.controllers import MaxPressureController
from signal_marl.detectors import CELLS, HALTING_SPEED_M_S
from signal_marl.runner import controller_context
from tests.conftest import run_episode


def keep(observations, infos):
    return dict.fromkeys(observations, 0)


def alternate_every(seconds: int):
    """Change whenever the current green has lasted at least ``seconds``."""

    def policy(observations, infos):
        return {a: int(i["due"] and i["elapsed_green_s"] >= seconds) for a, i in infos.items()}

    return policy


def test_single_agent_steps_last_3_or_15_seconds(make_env):
    env = make_env(demand="1700")
    _, infos = env.reset(seed=1)
    assert infos["C"]["time_s"] == 10.0  # phase 0's minimum green has been served
    for action, duration in [(0, 3), (1, 15), (0, 3), (0, 3), (1, 15), (1, 15)]:
        before = env.time_s
        _, _, _, _, infos = env.step({"C": action})
        assert env.time_s - before == duration
        assert infos["C"]["due"] == 1.0
        assert infos["C"]["action_mask"].tolist() == [1, 1]
    assert infos["C"]["elapsed_green_s"] == 10.0
    assert infos["C"]["phase"] == 1.0  # three changes in a two-phase plan: 2+6 -> 4+8 -> 2+6 -> 4+8


def test_episode_length_follows_demand_and_ends_in_truncation(make_env):
    env = make_env(demand="1700")
    trajectory = run_episode(env, keep)
    assert env.time_s == 3600
    assert env.agents == []
    with pytest.raises(signal_marl.EnvStateError, match="ended"):
        env.step({"C": 0})
    assert len(trajectory) > 1000
    env.close()
    evening = make_env(demand="evening")
    evening.reset(seed=0)
    assert evening.schedule.duration_s == 3 * 3600


def _trajectory_digest(seed: int, scenario: str = "douglas-70th-v0") -> list:
    env = signal_marl.parallel_env(scenario, demand="1700")
    try:
        rng = np.random.default_rng(123)
        trajectory = run_episode(
            env, lambda o, i: {a: int(rng.integers(2)) for a in o}, seed=seed, max_steps=300
        )
        return [
            [[float(x) for x in obs[a]] for a in sorted(obs)] + [sorted(rewards.items())]
            for obs, rewards, _ in trajectory
        ]
    finally:
        env.close()


def test_same_seed_same_trajectory_different_seed_different_one():
    first, again, other = _trajectory_digest(7), _trajectory_digest(7), _trajectory_digest(8)
    assert first == again
    assert first != other


def test_libsumo_is_deterministic_across_processes():
    code = "import json, tests.test_env_behaviour as t; print(json.dumps(t._trajectory_digest(7)))"
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    assert json.loads(out.stdout) == json.loads(json.dumps(_trajectory_digest(7)))


def test_training_demand_is_drawn_from_the_seed(make_env):
    env = make_env()  # demand="train"
    env.reset(seed=3)
    rates = dict(env.schedule.blocks[0])
    env.reset(seed=3)
    assert dict(env.schedule.blocks[0]) == rates
    env.reset(seed=4)
    seeded = dict(env.schedule.blocks[0])
    assert seeded != rates
    env.reset()  # no seed: the stream continues, new rates again
    unseeded = dict(env.schedule.blocks[0])
    assert unseeded != seeded and all(135 <= v <= 2400 for v in unseeded.values())
    env.reset()
    assert dict(env.schedule.blocks[0]) not in (seeded, unseeded)
    assert env.schedule.duration_s == 3600


def test_training_range_override(make_env):
    env = make_env(train_range_veh_h=(100, 200))
    rates = []
    for seed in range(20):
        env.reset(seed=seed)
        rates += list(env.schedule.blocks[0].values())
    assert 100 <= min(rates) and max(rates) <= 200
    assert max(rates) - min(rates) > 50


def test_paper_reward_matches_its_terms_in_infos(make_env):
    env = make_env(demand="1700")
    w = signal_marl.PaperWeights()
    steps = run_episode(env, alternate_every(70), max_steps=200)[1:]  # greens past the 60 s max
    assert {s[2]["C"]["counter"] > 0 for s in steps} == {True, False}  # the discharge term is discounted
    for obs, rewards, infos in steps:
        i = infos["C"]
        expected = (
            w.queue * i["queue_veh"] + w.delay * i["delay_ratio"]
            + w.discharged * i["discharged_veh"] * i["penalty"] + w.stuck * i["stuck_veh"]
        )  # fmt: skip
        assert rewards["C"] == pytest.approx(expected)
        assert i["penalty"] == pytest.approx(0.9 ** i["counter"])
        assert i["stuck_veh"] <= i["queue_veh"]
        assert obs["C"][4:8].sum() == i["queue_veh"]


def test_the_stuck_term_counts_the_vehicles_still_queued_since_the_last_decision(make_env):
    """S = min(L, max(0, L_prev - F)) per lane, from one decision's readings to the next; the side
    street held red keeps its queue, so S is far from zero."""
    env = make_env(demand="1700")
    env.reset(seed=0)
    previous = env._previous["C"].queue.copy()
    total = 0.0
    for step in range(120):
        _, _, _, _, infos = env.step({"C": int(step % 20 == 19)})
        readings = env._previous["C"]
        expected = np.minimum(readings.queue, np.maximum(0.0, previous - readings.discharged))
        assert readings.stuck == pytest.approx(expected)
        assert infos["C"]["stuck_veh"] == pytest.approx(expected.sum())
        previous = readings.queue.copy()
        total += infos["C"]["stuck_veh"]
    assert total > 100


def test_an_agent_not_due_gets_its_last_observation_as_a_new_array(make_env):
    env = make_env("arterial-3-v0", demand="1700")
    observations, infos = env.reset(seed=0)
    seen_not_due = 0
    for step in range(40):
        before = {a: o.copy() for a, o in observations.items()}
        for o in observations.values():
            o *= 2.0  # a caller that scales in place
        actions = {a: int((step + k) % (4 + k) == 0) for k, a in enumerate(env.agents)}  # out of step
        observations, _, _, _, infos = env.step(actions)
        for agent, info in infos.items():
            if not info["due"]:
                seen_not_due += 1
                assert np.array_equal(observations[agent], before[agent])  # unscaled: not the caller's array
    assert seen_not_due > 10


def test_the_queue_log_holds_every_second_of_each_step(make_env):
    env = make_env(demand="1700", measure=True)
    env.reset(seed=0)
    assert env.queue_log["C"].shape == (10, 4)  # the first minimum green, served by reset
    ends = [10]
    means = []
    for step in range(60):
        _, _, _, _, infos = env.step({"C": int(step % 8 == 0)})
        ends.append(env.time_s)
        means.append(infos["C"]["true_queue_veh"])
    log = env.queue_log["C"]
    assert log.shape == (ends[-1], 4) and log.dtype == np.int32 and log.sum() > 100
    for start, end, mean in zip(ends[:-1], ends[1:], means, strict=True):  # the infos' mean is of its seconds
        assert log[start:end].mean(axis=0) == pytest.approx(mean, abs=1e-6)
    env.reset(seed=1)
    assert env.queue_log["C"].shape == (10, 4)
    with pytest.raises(signal_marl.EnvStateError, match="only with measure=True"):
        _ = make_env(demand="1700").queue_log


def test_infos_give_every_agent_its_vehicles_between_the_loops_at_every_step(make_env):
    env = make_env("arterial-3-v0", demand="1700", observation="extended")
    _, infos = env.reset(seed=0)
    moved = set()
    for step in range(80):
        before = {a: infos[a]["in_zone_veh"].copy() for a in env.agents}
        actions = {a: int((step + k) % 5 == 0) for k, a in enumerate(env.agents)}  # out of step
        observations, _, _, _, infos = env.step(actions)
        for agent, info in infos.items():
            assert info["in_zone_veh"].dtype == np.float32 and info["in_zone_veh"].shape == (4,)
            if info["due"]:  # the observation's own count (its last block), taken at this second
                assert observations[agent][-4:].tolist() == info["in_zone_veh"].tolist()
            elif not np.array_equal(info["in_zone_veh"], before[agent]):
                moved.add(agent)  # a signal that is not due still sees its count change
    assert moved


def test_penalty_counter_grows_past_max_green(make_env):
    env = make_env(demand="1700")
    env.reset(seed=0)
    counters = []
    for _ in range(25):
        _, _, _, _, infos = env.step({"C": 0})
        counters.append((infos["C"]["elapsed_green_s"], infos["C"]["counter"]))
    # elapsed green 13, 16, ... ; decisions beyond 60 s count 1, 2, ...
    assert [c for e, c in counters if e <= 60] == [0.0] * 16
    assert [c for e, c in counters if e > 60] == [float(k) for k in range(1, 10)]


def test_multi_agent_decisions_out_of_step(make_env):
    env = make_env("arterial-3-v0", demand="1700")
    _, infos = env.reset(seed=0)
    assert env.possible_agents == ["J1", "J2", "J3"]
    assert all(i["due"] == 1.0 for i in infos.values())
    # J1 changes (15 s), the others keep (3 s): the env advances 3 s and J1 is not due.
    _, rewards, _, _, infos = env.step({"J1": 1, "J2": 0, "J3": 0})
    assert env.time_s == 13
    assert infos["J1"]["due"] == 0.0 and infos["J1"]["action_mask"].tolist() == [1, 0]
    assert rewards["J1"] == 0.0
    assert infos["J2"]["due"] == 1.0
    # A change sent to J1 while it is not due is taken as keep: J1 still heads for phase 1 once.
    phases = []
    for _ in range(4):
        _, rewards, _, _, infos = env.step({"J1": 1, "J2": 0, "J3": 0})
        phases.append((env.time_s, infos["J1"]["due"], infos["J1"]["phase"]))
    assert phases == [(16, 0.0, 1.0), (19, 0.0, 1.0), (22, 0.0, 1.0), (25, 1.0, 1.0)]
    assert infos["J1"]["elapsed_green_s"] == 10.0


def test_detectors_agree_with_oracle_on_light_demand(make_env):
    results = {}
    for mode in ("detector", "oracle"):
        env = make_env(demand="0800", sensors=mode, observation="timed")
        steps = run_episode(env, alternate_every(20), seed=5)[1:]
        results[mode] = steps
        env.close()
    detector, oracle = results["detector"], results["oracle"]
    assert len(detector) == len(oracle)
    queue_d = np.array([s[2]["C"]["queue_veh"] for s in detector])
    queue_o = np.array([s[2]["C"]["queue_veh"] for s in oracle])
    assert np.abs(queue_d - queue_o).max() <= 1  # short queues sit inside the detection zone
    assert np.mean(queue_d == queue_o) > 0.95
    discharged_d = sum(s[2]["C"]["discharged_veh"] for s in detector)
    discharged_o = sum(s[2]["C"]["discharged_veh"] for s in oracle)
    assert discharged_d > 900
    assert abs(discharged_d - discharged_o) <= 4
    tt_d = np.array([s[0]["C"][:4] for s in detector])
    tt_o = np.array([s[0]["C"][:4] for s in oracle])
    assert ((tt_d > 0) & (tt_o > 0)).sum() > 500
    # Both see the same vehicles in the zone, up to the 1 s resolution of the loop counts.
    assert np.mean((tt_d > 0) != (tt_o > 0)) < 0.05
    assert np.median(np.abs(tt_d - tt_o)) < 1.0
    assert np.mean(np.abs(tt_d - tt_o)) < 1.5
    # Extended observation: presence and vehicles between the loops (input-output counts).
    for entries in (slice(11, 15), slice(15, 19)):
        d = np.array([s[0]["C"][entries] for s in detector])
        o = np.array([s[0]["C"][entries] for s in oracle])
        assert d.sum() > 1000
        assert np.abs(d - o).max() <= 2
        assert np.mean(d == o) > 0.85  # a vehicle on an edge of a zone: 1 s and 1 vehicle-length resolution
    # Timed observation: the advance loop's gap and the oldest wait between the loops.
    for entries in (slice(19, 23), slice(23, 27)):
        d = np.array([s[0]["C"][entries] for s in detector])
        o = np.array([s[0]["C"][entries] for s in oracle])
        assert d.mean() > 5
        assert np.abs(d - o).max() <= 1  # both time the same crossings of the advance position
        assert np.mean(d == o) > 0.99


def test_time_loss_reading_agrees_with_oracle_and_bounds_halting_time(make_env):
    rewards = {}
    for mode in ("detector", "oracle"):
        env = make_env(demand="0800", sensors=mode, reward="time-loss")
        rewards[mode] = np.array([-s[1]["C"] for s in run_episode(env, alternate_every(20), seed=5)[1:]])
        env.close()
    detector, oracle = rewards["detector"], rewards["oracle"]
    assert detector.sum() > 3000  # vehicle-seconds lost in the zones over the hour
    # An estimate from count and mean speed against the limit, over vehicles partly in the zone too,
    # against every vehicle's own time loss (6% apart here).
    assert abs(detector.sum() - oracle.sum()) < 0.1 * oracle.sum()
    assert np.corrcoef(detector, oracle)[0, 1] > 0.95
    # A halting vehicle (< 5 km/h at a 56 km/h limit) loses at least 91% of each second (in sum:
    # a vehicle above the limit offsets a little of a slow one's loss on the same lane and second).
    env = make_env(demand="0800")
    seen, policy = [], alternate_every(20)

    def record(observations, infos):
        seen.append(env._previous["C"])
        return policy(observations, infos)

    run_episode(env, record, seed=5)
    lost, halting = (np.array([getattr(r, k).sum() for r in seen[1:]]) for k in ("time_loss_s", "halting_s"))
    least_lost = 1 - HALTING_SPEED_M_S / 15.65  # per halting vehicle-second, at the 56 km/h limit
    assert halting.sum() > 1000
    assert lost.sum() >= least_lost * halting.sum()
    assert np.mean(lost >= least_lost * halting) > 0.99


def test_each_observation_appends_to_the_simpler_one(make_env):
    runs = {}
    for kind in ("paper", "extended", "timed"):
        env = make_env(demand="1700", observation=kind)
        runs[kind] = run_episode(env, alternate_every(20), seed=4, max_steps=200)
        env.close()
    for (obs_p, _, _), (obs_e, _, _), (obs_t, _, _) in zip(*runs.values(), strict=True):
        paper, extended, timed = obs_p["C"], obs_e["C"], obs_t["C"]
        assert (paper.shape, extended.shape, timed.shape) == ((11,), (19,), (27,))
        np.testing.assert_array_equal(extended[:11], paper)
        np.testing.assert_array_equal(timed[:19], extended)
        presence, in_zone = extended[11:15], extended[15:19]
        # The zones lie inside the loops' zone; a lane-area detector also counts a vehicle standing over
        # a loop, which the loop counts only once it has left it (one per loop).
        assert np.all(presence <= in_zone + 1)
        assert np.all(extended[4:8] <= in_zone + 2)
        since, oldest = timed[19:23], timed[23:27]
        assert np.all((since >= 0) & (since <= 60))
        assert np.all(oldest[in_zone == 0] == 0)
        # The oldest vehicle between the loops passed the advance loop no later than the newest one.
        assert np.all(oldest[in_zone > 0] >= since[in_zone > 0])


@pytest.mark.parametrize("sensors", ["detector", "oracle"])
def test_radar_zones_tile_the_loops_zone(make_env, sensors):
    runs = []
    for kind in ("radar", "extended"):
        env = make_env(demand="1700", observation=kind, sensors=sensors)
        runs.append(run_episode(env, alternate_every(20), seed=4, max_steps=200))
        env.close()
    steps, extended_steps = runs
    busy = 0
    for (obs, _, _), (extended, _, _) in zip(steps, extended_steps, strict=True):
        radar = obs["C"]
        assert radar.shape == (19 + 4 * CELLS,)
        np.testing.assert_array_equal(radar[:19], extended["C"])
        in_zone, cells = radar[15:19], radar[19:].reshape(4, CELLS)
        presence = radar[11:15]
        busy += int(cells.sum())
        if sensors == "oracle":  # every vehicle between the loops in the zone its front is on
            np.testing.assert_array_equal(cells.sum(axis=1), in_zone)
        else:  # a zone counts a vehicle that straddles it and the next one, or stands on a loop
            assert np.all(cells.sum(axis=1) >= in_zone - 1)
            assert np.all(cells.sum(axis=1) <= in_zone + CELLS + 1)
        # The 55 m presence detector covers the first two zones and part of the third (46 m).
        assert np.all(cells[:, :2].sum(axis=1) <= presence + 2)
    assert busy > 1000


def test_radar_zones_fill_from_the_stop_bar_on_a_lane_held_at_red(make_env):
    env = make_env(demand="1700", observation="radar")
    env.reset(seed=0)
    north = env.sensor_lanes["C"].index("N2C_0")
    for _ in range(60):  # keep phase 0 (west-east) green: the north queue grows from its stop bar
        obs, *_ = env.step({"C": 0})
    cells = obs["C"][19:].reshape(4, CELLS)[north]
    queue = obs["C"][4 + north]
    assert queue >= 6
    filled = int(np.ceil(queue / 3))  # a 23 m zone holds three queued cars (5 m long, 2.5 m gaps)
    assert np.all(cells[:filled] >= 2), cells
    assert np.all(cells[filled + 1 :] <= 1), cells  # beyond the queue, at most one car still coming


def test_loop_timers_of_a_lane_held_at_red(make_env):
    env = make_env(demand="1700", observation="timed")
    env.reset(seed=0)
    north = env.sensor_lanes["C"].index("N2C_0")
    steps = []
    for _ in range(80):  # keep phase 0 (west-east) green: nothing leaves the north zone
        obs, *_ = env.step({"C": 0})
        steps.append((obs["C"][15 + north], obs["C"][19 + north], obs["C"][23 + north]))
    first = next(k for k, (in_zone, _, _) in enumerate(steps) if in_zone > 0)
    oldest = [o for _, _, o in steps[first:]]
    # The first vehicle waits at the stop bar: its wait grows by the 3 s of every step.
    np.testing.assert_array_equal(np.diff(oldest), 3.0)
    # The gap timer restarts (at most 3 s) exactly when the zone gains vehicles, else grows by 3 s.
    for (zone_before, since_before, _), (zone_now, since_now, _) in itertools.pairwise(steps):
        if zone_now > zone_before:
            assert since_now < 3
        else:
            assert since_now == min(since_before + 3, 60)


def test_training_network_trims_only_what_no_detector_sees(make_env):
    full = make_env(demand="0800")
    trimmed = make_env(demand="0800", network="training")
    assert full.net_file != trimmed.net_file
    lengths = {}
    for name, env in (("full", full), ("trimmed", trimmed)):
        topology = signal_marl.network.read_topology(env.net_file)["C"]
        lengths[name] = topology.lane_length_m
    for lane in full.sensor_lanes["C"]:
        assert lengths["trimmed"][lane] == pytest.approx(lengths["full"][lane] - 570, abs=1)
        assert lengths["trimmed"][lane] > 137.9 + 30  # room to enter upstream of the advance loop
    for exit_lane in full._sensors.exit_lanes:
        assert lengths["trimmed"][exit_lane] == pytest.approx(lengths["full"][exit_lane] - 150, abs=1)
    steps = run_episode(trimmed, alternate_every(20), seed=1)
    assert sum(s[2]["C"]["discharged_veh"] for s in steps) > 900
    trimmed.close()
    # The grid's: its approaches into the grid 320 m shorter, its exits 100 m; the links between
    # its signals unchanged.
    grid = {n: make_env("grid-3x3-v0", network=n).net_file for n in ("full", "training")}
    lengths = {n: signal_marl.network.read_topology(net) for n, net in grid.items()}
    for tls_id, topology in lengths["full"].items():
        trimmed_lengths = lengths["training"][tls_id].lane_length_m
        for lane, length in topology.lane_length_m.items():
            outer = lane[0] in "NSWE" or lane.split("to")[1][0] in "NSWE"  # enters or leaves the grid
            cut = (320 if lane[0] in "NSWE" else 100) if outer else 0
            assert trimmed_lengths[lane] == pytest.approx(length - cut, abs=1), lane
            assert trimmed_lengths[lane] > 137.9 + 30 or lane[0] not in "NSWE"
    # A scenario without a training network trains on its own.
    arterial = [make_env("arterial-3-v0", network=n).net_file for n in ("full", "training")]
    assert arterial[0] == arterial[1]
    with pytest.raises(signal_marl.ConfigurationError, match="network must be one of"):
        make_env(network="short")


def test_cheaper_sumo_settings_leave_the_traffic_unchanged(make_env, monkeypatch, tmp_path):
    """Entering one-lane edges on "the first" lane instead of "the best" one, and skipping collision
    checks when no statistics are written, simulate the very same traffic (an oversaturated hour)."""

    def trajectory(**overrides):
        env = make_env(demand="train", train_range_veh_h=(1500, 2400), network="training",
                       max_insertion_delay_s=120, **overrides)  # fmt: skip
        steps = run_episode(env, alternate_every(30), seed=3)
        pending = len(env.pending_vehicles())
        env.close()
        return [(s[0]["C"].tolist(), s[1].get("C")) for s in steps], pending

    real_routes_xml = signal_marl.environment.routes_xml
    written = []
    monkeypatch.setattr(
        signal_marl.environment, "routes_xml", lambda *a: written.append(real_routes_xml(*a)) or written[-1]
    )
    fast, pending = trajectory()
    assert 'departLane="first"' in written[-1] and 'departLane="best"' not in written[-1]
    assert pending > 20  # the entries are blocked: insertion is retried every second
    with_collision_checks, _ = trajectory(output_dir=tmp_path)
    assert (tmp_path / "statistics.xml").is_file()
    monkeypatch.setattr(signal_marl.environment, "routes_xml", lambda s, r, lanes: real_routes_xml(s, r))
    best_lane, _ = trajectory()
    assert fast == with_collision_checks == best_lane


def test_leaving_out_the_presence_detector_changes_nothing_but_presence(make_env):
    """Detectors never move a vehicle: without the presence detectors the paper observation, the
    reward and every other info are the same step for step; only ``presence_veh`` is gone."""
    runs = {}
    for presence in (True, False):
        env = make_env(demand="1700", presence_detector=presence)
        detectors = env.detector_file.read_text()
        assert ('id="pres_' in detectors) is presence
        runs[presence] = run_episode(env, alternate_every(20), seed=5, max_steps=250)
        env.close()
    assert len(runs[True]) == len(runs[False]) == 251
    for (obs_a, rew_a, info_a), (obs_b, rew_b, info_b) in zip(runs[True], runs[False], strict=True):
        np.testing.assert_array_equal(obs_a["C"], obs_b["C"])
        assert rew_a == rew_b
        assert "presence_veh" in info_a["C"] and "presence_veh" not in info_b["C"]
        rest = {k: v for k, v in info_a["C"].items() if k != "presence_veh"}
        assert rest.keys() == info_b["C"].keys()
        for key, value in rest.items():
            np.testing.assert_array_equal(value, info_b["C"][key], err_msg=key)
    assert max(info["C"]["presence_veh"].max() for _, _, info in runs[True]) >= 3  # it did see queues
    with pytest.raises(signal_marl.ConfigurationError, match="extended observation reads the presence"):
        make_env(observation="extended", presence_detector=False)


def test_max_pressure_beats_keeping_one_phase(make_env):
    controller = MaxPressureController()
    env = make_env(demand="1700", action=controller.action)  # it chooses phases; 0 keeps phase 0
    env.reset(seed=2)
    controller.reset(controller_context(env))
    queue = {}
    for name, policy in (("max-pressure", controller.act), ("keep", keep)):
        steps = run_episode(env, policy, seed=2)[1:]
        queue[name] = np.mean([s[2]["C"]["queue_veh"] for s in steps])
    assert queue["max-pressure"] < queue["keep"] / 3


def test_traci_backend_runs_several_envs_at_once(make_env):
    a, b, c = (make_env(demand="1700", backend="traci") for _ in range(3))
    a.reset(seed=1)
    b.reset(seed=1)
    c.reset(seed=2)
    history = {"a": [], "b": [], "c": []}
    for k in range(60):
        for name, env in (("a", a), ("b", b), ("c", c)):
            obs, *_ = env.step({"C": int(k % 7 == 0)})
            history[name].append(obs["C"])
    np.testing.assert_array_equal(np.array(history["a"]), np.array(history["b"]))
    assert not np.array_equal(np.array(history["a"]), np.array(history["c"]))


def test_generated_files_live_outside_the_package(make_env):
    env = make_env(demand="1700")
    env.reset(seed=0)
    package = Path(signal_marl.__file__).resolve().parent
    project = package.parent
    for path in (env.net_file, env.detector_file, *env.route_file.parent.iterdir()):
        assert not path.resolve().is_relative_to(project), path
    folder = env.route_file.parent
    env.close()
    assert not folder.exists()


def test_temporary_dir_holds_the_runs_temporary_files_until_close(make_env, tmp_path):
    env = make_env(demand="1700", temporary_dir=tmp_path)
    env.reset(seed=0)
    env.step({"C": 0})
    made = sorted(path.name.split("-")[1] for path in tmp_path.iterdir())
    assert made == ["routes", "sumo"]  # the episode's routes folder and SUMO's log, nothing else
    assert env.route_file.parent.parent == tmp_path and env._sim._error_log.parent == tmp_path
    env.close()
    assert not list(tmp_path.iterdir())


def test_an_unclosed_environment_removes_its_files_when_collected():
    env = signal_marl.parallel_env("douglas-70th-v0", demand="1700")
    env.reset(seed=0)
    env.step({"C": 0})
    files = [env.route_file.parent, env._sim._error_log]
    assert all(path.exists() for path in files)
    del env
    gc.collect()
    assert not any(path.exists() for path in files)


def test_travel_time_of_a_lane_held_at_red_is_positive_and_grows(make_env):
    env = make_env(demand="1700")
    env.reset(seed=0)
    lanes = env.sensor_lanes["C"]
    north = lanes.index("N2C_0")
    readings = []
    for _ in range(80):  # keep phase 0 (west-east) green: the north approach waits at red
        obs, *_ = env.step({"C": 0})
        readings.append((obs["C"][north], obs["C"][4 + north]))
    waiting = [(tt, q) for tt, q in readings if q > 0]
    assert len(waiting) > 40
    assert all(tt > 0 for tt, _ in waiting)
    assert waiting[-1][0] > waiting[0][0] + 60
