"""Per-lane readings over each agent's decision interval, from the detectors laid out as in the paper
(`signal_marl.detector_layout`).

Readings come only through SUMO's detector APIs, sampled every simulated second and summed into
monotone counters (loops count the vehicles that reach them, as a loop's rising edges do); an
agent's interval is the difference of the counters between its decisions. Travel times pair the
advance and stop-bar loop counts first in, first out (one lane, no overtaking), as input-output
counting does in the field. The ``oracle`` mode reads the same quantities from ground truth (every
vehicle on the lane: positions and speeds, the queue not limited to the detection zone) for
comparison. Detector faults (`signal_marl.faults`) act on each second's raw readings.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from signal_marl.detector_layout import (
    CELLS,
    HALTING_SPEED_M_S,
    DetectorLayout,
    LanePlacement,
    advance_loops,
    lane_placements,
)
from signal_marl.diagnostics import DetectorDiagnostics, DiagnosticsMonitor
from signal_marl.errors import ConfigurationError
from signal_marl.faults import DetectorFault, FaultLayer
from signal_marl.network import SignalTopology
from signal_marl.simulation import Simulation

__all__ = ["CELLS", "GAP_CAP_S", "HALTING_SPEED_M_S", "SENSOR_MODES", "DetectorLayout", "LaneReadings",
           "SensorBank", "stuck_vehicles"]  # fmt: skip

SENSOR_MODES = ("detector", "oracle")
DIAGNOSED = ("advance", "stopbar", "queue", "presence")
"""The detector kinds diagnostics watch, in the order of their detector numbers."""
GAP_CAP_S = 60.0
"""``LaneReadings.since_arrival_s`` stops growing here (and starts here: no vehicle yet)."""


@dataclass(frozen=True)
class LaneReadings:
    """One agent's per-incoming-lane readings over its last decision interval (arrays, lane order)."""

    queue: np.ndarray
    """Vehicles slower than 5 km/h on the queue detector (by default from the advance detector to the
    stop bar) at the interval's end."""
    travel_time_s: np.ndarray
    """Mean time from the advance detector to the stop bar over the vehicles that crossed the stop bar
    in the interval (their whole travel time) and those still in the zone (their time so far, so a
    queue held at red shows a growing value); 0 when there are none."""
    discharged: np.ndarray
    """Vehicles counted by the discharge detector in the interval."""
    stuck: np.ndarray
    """Vehicles queued at the previous decision and still queued now."""
    arrivals: np.ndarray
    """Vehicles counted by the advance detector in the interval."""
    halting_s: np.ndarray
    """Halting vehicle-seconds in the detection zone over the interval."""
    time_loss_s: np.ndarray
    """Vehicle-seconds lost on the queue detector over the interval, estimated every second from its
    vehicle count and mean speed: ``count * (1 - mean speed / speed limit)``. The oracle sums each
    vehicle's own time loss in the zone (``1 - speed / its allowed speed``, SUMO's definition)."""
    presence: np.ndarray | None
    """Vehicles on the 55 m stop-bar presence detector at the interval's end (``None`` without one)."""
    in_zone: np.ndarray
    """Vehicles between the advance loop and the stop bar at the interval's end (advance count minus
    stop-bar count: input-output counting), moving or queued."""
    since_arrival_s: np.ndarray
    """Seconds since the advance loop last counted a vehicle, at most `GAP_CAP_S` (the gap a
    fully actuated controller times on the green approach)."""
    oldest_wait_s: np.ndarray
    """Seconds since the oldest vehicle still between the loops passed the advance loop (0 when none):
    on a red approach, how long its first vehicle has been kept."""
    free_flow_travel_time_s: np.ndarray
    """Advance -> stop-bar distance over the speed limit: the desired travel time."""
    duration_s: int
    """Length of the interval."""
    cells: np.ndarray | None = None
    """Vehicles on each of the `CELLS` zones between the stop bar and the advance detector at the
    interval's end, shape ``(lanes, CELLS)``, the stop bar's zone first (``None`` without them). A
    zone counts every vehicle on it, so one that straddles two zones counts in both."""


def stuck_vehicles(previous_queue: np.ndarray, discharged: np.ndarray, queue: np.ndarray) -> np.ndarray:
    """Vehicles queued at the previous decision that are still queued: ``min(L, max(0, L_prev - F))``."""
    return np.minimum(queue, np.maximum(0.0, previous_queue - discharged))


STALE_ORACLE_S = 10
"""The oracle forgets a vehicle last seen upstream on an approach and missing this long (it left the
approach, or turned off it, without crossing a stop bar)."""


def _entering(on_loops: dict[str, tuple[str, ...]], loop_id: str, now_on: tuple[str, ...]) -> list[str]:
    """The vehicles that reached the loop in the last second, given the vehicles on it now (a field
    loop counts the rising edges of its presence signal; SUMO's interval count would count a vehicle
    standing on the loop again in every 1 s interval, so queues over a loop would count many times)."""
    before = on_loops[loop_id]
    on_loops[loop_id] = now_on
    if not before:
        return list(now_on)
    return [vehicle for vehicle in now_on if vehicle not in before]


def _groups(placements: Sequence[LanePlacement], edge_of: Sequence[str]) -> list[int]:
    """Per incoming lane, the index of its pairing group: lanes on one edge, or whose approaches share
    a lane, in one group (a vehicle may change lanes between them before the stop bar)."""
    parent = list(range(len(placements)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    first: dict[str, int] = {}
    for i, placement in enumerate(placements):
        for key in (f"edge {edge_of[i]}", *placement.approach):
            if key in first:
                parent[root(i)] = root(first[key])
            else:
                first[key] = i
    return [root(i) for i in range(len(placements))]


def _oracle_lanes(placement: LanePlacement) -> list[tuple[str, float, float]]:
    """The lanes the oracle reads for one incoming lane, each with where on it the zone between the
    loops and the queue detector's zone begin (``inf``: not on this lane)."""
    zone = {lane: start for lane, start, _ in placement.stretch(0.0, placement.advance_m)}
    queue = {lane: start for lane, start, _ in placement.stretch(0.0, placement.queue_m)}
    return [
        (lane, zone.get(lane, math.inf), queue.get(lane, math.inf)) for lane in dict.fromkeys([*zone, *queue])
    ]


class SensorBank:
    """Samples every detector each simulated second and serves each agent its interval readings
    (the presence readings only with ``presence``, the cells only with ``cells``; the detector file
    must match).

    Travel times pair each vehicle's stop-bar crossing with its passage of the advance loop. On a lane
    that no vehicle joins or leaves between the loops this is first-in, first-out pairing of the two
    loops' counts, as input-output counting does in the field; where vehicles change lanes between
    them (an approach of several lanes, a turn bay) the pairing re-identifies the vehicle, as
    signature-matching loops, Bluetooth or plate readers do, and credits the lane of its stop bar. A
    vehicle counts as between the loops of the lane whose advance loop counted it, until it crosses
    any stop bar of its approach. Counts are reconciled with the queue detector where it covers the
    zone whole, so a vehicle that vanished between the loops (parked, or missed by a loop) is not
    counted for ever: a zone whose queue detector reads empty is emptied, and a count above the
    vehicles the queue detectors see drops its oldest vehicles (the first in, most likely gone): a
    lane's count, on a lane that no vehicle can leave for another between the loops (alone in its
    pairing group), else the pairing group's count against the sum of its lanes' queue detectors.
    """

    def __init__(
        self,
        topologies: Sequence[SignalTopology],
        layout: DetectorLayout,
        mode: str = "detector",
        presence: bool = True,
        cells: bool = False,
        faults: Sequence[DetectorFault] = (),
        diagnostics: DetectorDiagnostics | None = None,
    ) -> None:
        if mode not in SENSOR_MODES:
            raise ConfigurationError(f"sensors must be one of {SENSOR_MODES}, got {mode!r}")
        self.mode = mode
        self.presence = presence
        self.cells = cells
        self.layout = layout
        self.lanes: list[str] = []
        self.exit_lanes: list[str] = []
        """Per incoming lane, its first exit lane (by link index)."""
        self.placements: list[LanePlacement] = []
        self.slices: dict[str, slice] = {}
        self._speed_limit: list[float] = []
        self._advance_loops: list[tuple[str, list[int]]] = []
        self._edges: list[str] = []
        for topology in topologies:
            start = len(self.lanes)
            placements = lane_placements(topology, layout)
            for (_, _), fed in advance_loops(placements).items():
                self._advance_loops.append((f"adv_{placements[fed[0]].lane}", [start + i for i in fed]))
            for placement in placements:
                self.lanes.append(placement.lane)
                self.exit_lanes.append(placement.exit_lanes[0])
                self._speed_limit.append(topology.lane_speed_m_s[placement.lane])
                self._edges.append(next(k.in_edge for k in topology.links if k.in_lane == placement.lane))
            self.placements += placements
            self.slices[topology.tls_id] = slice(start, len(self.lanes))
        self.advance_m = np.array([p.advance_m for p in self.placements])
        """Per incoming lane, the distance of its advance loop upstream of the stop bar (the layout's,
        or less where the approach is shorter)."""
        self.free_flow_travel_time_s = self.advance_m / np.array(self._speed_limit)
        self._index = {lane: i for i, lane in enumerate(self.lanes)}
        self._group = _groups(self.placements, self._edges)
        self._stop_bars = [(f"sb_{lane}", f"q_{lane}") for lane in self.lanes]
        self._exits = [
            f"dis_{out}" for out in dict.fromkeys(o for p in self.placements for o in p.exit_lanes)
        ]
        self._faults = FaultLayer(faults, self._detector_ids())
        self.diagnosed = DIAGNOSED if presence else tuple(k for k in DIAGNOSED if k != "presence")
        """The detector kinds whose diagnostics `diagnostics` reports."""
        self._diagnostics = (
            None if diagnostics is None else DiagnosticsMonitor(diagnostics, 4 * len(self.lanes))
        )
        self._exit_credit = {}
        """Per exit loop, the incoming lane its spurious passages are discharges of (the first it feeds)."""
        for i, placement in enumerate(self.placements):
            for out in placement.exit_lanes:
                self._exit_credit.setdefault(f"dis_{out}", i)
        # a zone's count can be reconciled with its queue detector only where that detector covers it
        self._reconciles = [p.queue_m >= p.advance_m for p in self.placements]
        # and kept no higher than the vehicles it sees where no vehicle can move to another zone
        self._alone = [self._group.count(g) == 1 for g in self._group]
        members: dict[int, list[int]] = {}
        for i, g in enumerate(self._group):
            members.setdefault(g, []).append(i)
        self._shared_groups = [
            (g, lanes)
            for g, lanes in members.items()
            if len(lanes) > 1 and all(self._reconciles[i] for i in lanes)
        ]
        """The pairing groups of several lanes whose counts are reconciled with their queue detectors."""
        self._oracle_lanes = [_oracle_lanes(p) for p in self.placements]
        self._zone_lanes: dict[str, list[tuple[int, float]]] = {}
        """Per lane of some zone between the loops: each incoming lane whose zone it is in, and where on
        it that zone begins."""
        for i, lanes in enumerate(self._oracle_lanes):
            for lane, zone_start, _ in lanes:
                if zone_start != math.inf:
                    self._zone_lanes.setdefault(lane, []).append((i, zone_start))
        self.reset(None)

    def _detector_ids(self) -> dict[str, dict[str, str]]:
        """Per detector kind (`DETECTORS`), each lane's detector id."""
        ids = {
            "advance": {self.lanes[i]: loop for loop, fed in self._advance_loops for i in fed},
            "stopbar": {lane: f"sb_{lane}" for lane in self.lanes},
            "queue": {lane: f"q_{lane}" for lane in self.lanes},
            "exit": {out: f"dis_{out}" for p in self.placements for out in p.exit_lanes},
        }
        ids["presence"] = {lane: f"pres_{lane}" for lane in self.lanes} if self.presence else {}
        return ids

    def reset(self, sim: Simulation | None, fault_rng: np.random.Generator | None = None) -> None:
        """Bind to a freshly started simulation and zero every counter; ``fault_rng`` draws the
        episode's faults (none without it)."""
        self._sim = sim
        self._faults.reset(fault_rng)
        faulted = self._faults.faulted
        diagnosed = self.presence and self._diagnostics is not None
        self._presence_each_second = [(i, f"pres_{lane}") for i, lane in enumerate(self.lanes)
                                      if diagnosed or f"pres_{lane}" in faulted]  # fmt: skip
        self._presence_read = [0] * len(self.lanes)  # what those presence detectors read now
        self._presence_sampled = [False] * len(self.lanes)  # whether lane i's is among them
        for i, _ in self._presence_each_second:
            self._presence_sampled[i] = True
        if self._diagnostics is not None:
            self._diagnostics.reset()
        self._spurious = 0  # spurious advance passages so far (each counted in under its own id)
        n = len(self.lanes)
        # Monotone per-lane totals since the start of the run, one list per quantity (plain lists:
        # they are updated every simulated second): travel-time sum, vehicles crossing the stop
        # bar, discharged, arrivals, halting vehicle-seconds, lost vehicle-seconds.
        self._totals = [[0.0] * n for _ in range(6)]
        self._halting = [0] * n
        self._on_zone = [0] * n  # the vehicles on each queue detector at the last sampled second
        self._snapshots = {tls: np.zeros((6, n)) for tls in self.slices}
        self._previous_queue = np.zeros(n)
        self._last_decision_s = dict.fromkeys(self.slices, 0)
        # The vehicles between the advance loops and the stop bars: per pairing group, each vehicle's
        # entry time and the lanes whose advance loop counted it; per lane, its vehicles by entry time.
        self._entries: dict[int, dict[str, tuple[int, list[int]]]] = {g: {} for g in set(self._group)}
        self._in_zone: list[dict[str, int]] = [{} for _ in range(n)]
        self._crossed_at: dict[str, int] = {}  # vehicles past a stop bar, not yet at their exit's loop
        self._last_arrival_s = [-GAP_CAP_S] * n
        self._on_loops: dict[str, tuple[str, ...]] = dict.fromkeys(
            [loop for loop, _ in self._advance_loops] + [sb for sb, _ in self._stop_bars] + self._exits, ()
        )
        self._seen: list[dict[str, tuple[int, bool]]] = [{} for _ in range(n)]  # oracle: last seen, where

    def sample(self) -> None:
        """Read every detector for the second just simulated."""
        if self.mode == "oracle":
            self._sample_oracle()
            return
        api = self._sim.api
        now = self._sim.time_s
        e2, e1 = api.lanearea, api.inductionloop
        tt_sum, crossed_total, discharged, arrivals, halting_s, time_loss_s = self._totals
        halting_now, speed_limit, group = self._halting, self._speed_limit, self._group
        on_loops, entering, ids_on = self._on_loops, _entering, e1.getLastStepVehicleIDs
        entries, in_zone, crossed_at = self._entries, self._in_zone, self._crossed_at
        faults, faulted = self._faults, self._faults.faulted
        diagnose, n, on_zone_now = self._diagnostics, len(self.lanes), self._on_zone
        for loop_id, fed in self._advance_loops:
            now_on = ids_on(loop_id)
            vehicles, shown = entering(on_loops, loop_id, now_on), None
            if loop_id in faulted:
                vehicles, spurious, shown = faults.loop(loop_id, vehicles, now)
                vehicles += [f"spurious|{self._spurious + k}" for k in range(spurious)]
                self._spurious += spurious
                if shown:  # a vehicle stands on it: no gap
                    for i in fed:
                        self._last_arrival_s[i] = now
            if diagnose is not None:
                for i in fed:
                    diagnose.loop(i, bool(now_on) if shown is None else shown, len(vehicles), now)
            if not vehicles:
                continue
            self._count_in(vehicles, fed, now)
            for i in fed:
                arrivals[i] += len(vehicles)
                self._last_arrival_s[i] = now
        if self._zone_lanes:
            for vehicle in api.simulation.getDepartedIDList():
                fed = self._zones_at(api.vehicle.getLaneID(vehicle), api.vehicle.getLanePosition(vehicle))
                if fed:  # inserted between the loops, where the network's edge cuts the approach
                    self._count_in([vehicle], fed, now)
        for i, (sb_id, q_id) in enumerate(self._stop_bars):
            now_on = ids_on(sb_id)
            vehicles, spurious, shown = entering(on_loops, sb_id, now_on), 0, None
            if sb_id in faulted:
                vehicles, spurious, shown = faults.loop(sb_id, vehicles, now)
                crossed_total[i] += spurious  # as vehicles not counted in: no travel time
            if diagnose is not None:
                diagnose.loop(n + i, bool(now_on) if shown is None else shown, len(vehicles) + spurious, now)
            if vehicles:
                pending = entries[group[i]]
                crossed_total[i] += len(vehicles)
                for vehicle in vehicles:
                    crossed_at[vehicle] = i
                    record = pending.pop(vehicle, None)
                    if record is None:
                        continue  # not counted in: its travel time reads 0
                    tt_sum[i] += now - record[0]
                    for k in record[1]:
                        in_zone[k].pop(vehicle, None)
            halting = e2.getLastStepHaltingNumber(q_id)
            on_zone = e2.getLastStepVehicleNumber(q_id)
            speed = None
            if q_id in faulted:
                halting, on_zone, speed = faults.area(
                    q_id, (halting, on_zone, e2.getLastStepMeanSpeed(q_id)), now
                )
            halting_now[i] = halting
            halting_s[i] += halting
            if on_zone:
                speed = e2.getLastStepMeanSpeed(q_id) if speed is None else speed
                time_loss_s[i] += on_zone * max(0.0, 1.0 - speed / speed_limit[i])
            excess = len(in_zone[i]) - on_zone
            if excess > 0 and self._reconciles[i] and (self._alone[i] or not on_zone):
                self._forget(i, excess)
            on_zone_now[i] = on_zone
            if diagnose is not None:
                diagnose.area(2 * n + i, on_zone, now)
        for g, lanes in self._shared_groups:
            excess = len(entries[g]) - sum(on_zone_now[i] for i in lanes)
            if excess > 0:
                self._forget_in_group(g, excess)
        for i, pres_id in self._presence_each_second:
            vehicles = e2.getLastStepVehicleNumber(pres_id)
            if pres_id in faulted:
                vehicles = faults.area(pres_id, (0, vehicles, -1.0), now)[1]
            self._presence_read[i] = vehicles
            if diagnose is not None:
                diagnose.area(3 * n + i, vehicles, now)
        for dis_id in self._exits:
            vehicles = entering(on_loops, dis_id, ids_on(dis_id))
            if dis_id in faulted:
                vehicles, spurious, _ = faults.loop(dis_id, vehicles, now)
                discharged[self._exit_credit[dis_id]] += spurious
            for vehicle in vehicles:
                lane = crossed_at.pop(vehicle, None)
                if lane is not None:
                    discharged[lane] += 1

    def _count_in(self, vehicles: Sequence[str], fed: Sequence[int], now: int) -> None:
        """Count ``vehicles`` into the zones of incoming lanes ``fed`` (one pairing group) at ``now``."""
        pending = self._entries[self._group[fed[0]]]
        for vehicle in vehicles:
            record = pending.get(vehicle)
            if record is None:
                pending[vehicle] = (now, list(fed))
            else:  # counted again (by a second approach's loop): it is between both
                record[1].extend(i for i in fed if i not in record[1])
            for i in fed:
                self._in_zone[i].setdefault(vehicle, now)

    def _zones_at(self, lane: str, position_m: float) -> list[int]:
        """The incoming lanes whose zone between the loops holds ``position_m`` on ``lane``."""
        return [i for i, start in self._zone_lanes.get(lane, ()) if position_m >= start]

    def _forget(self, i: int, excess: int) -> None:
        """Take the ``excess`` oldest vehicles out of lane ``i``'s zone (its queue detector sees that
        many fewer vehicles on it than its count)."""
        pending, zone = self._entries[self._group[i]], self._in_zone[i]
        for vehicle in list(itertools.islice(zone, excess)):
            del zone[vehicle]
            record = pending.get(vehicle)
            if record is not None:
                record[1].remove(i)
                if not record[1]:
                    del pending[vehicle]

    def _forget_in_group(self, g: int, excess: int) -> None:
        """Take the ``excess`` oldest vehicles out of group ``g``'s zones (its queue detectors together
        see that many fewer vehicles than it counts)."""
        pending = self._entries[g]
        for vehicle in list(itertools.islice(pending, excess)):
            for k in pending.pop(vehicle)[1]:
                self._in_zone[k].pop(vehicle, None)

    def _sample_oracle(self) -> None:
        api = self._sim.api
        now = self._sim.time_s
        totals = self._totals
        for i, placement in enumerate(self.placements):
            seen, zone = self._seen[i], self._in_zone[i]
            halting, lost, present = 0, 0.0, set()
            for lane, zone_start, queue_start in self._oracle_lanes[i]:
                at_stop_bar = lane == placement.lane
                for vid in api.lane.getLastStepVehicleIDs(lane):
                    position = api.vehicle.getLanePosition(vid)
                    if position >= zone_start:
                        present.add(vid)
                        if vid not in seen:
                            totals[3][i] += 1
                            self._last_arrival_s[i] = now
                            zone[vid] = now
                        seen[vid] = (now, at_stop_bar)
                    if at_stop_bar or position >= queue_start:  # the whole lane's queue, beyond the zone too
                        speed = api.vehicle.getSpeed(vid)
                        halting += speed < HALTING_SPEED_M_S
                        if position >= queue_start:  # on the queue detector
                            lost += max(0.0, 1.0 - speed / api.vehicle.getAllowedSpeed(vid))
            for vid in [v for v in seen if v not in present]:
                last_s, at_stop_bar = seen[vid]
                if at_stop_bar:  # it left the lane over the stop bar
                    totals[0][i] += now - zone.pop(vid)
                    totals[1][i] += 1
                    totals[2][i] += 1
                    del seen[vid]
                elif now - last_s >= STALE_ORACLE_S:  # it left the approach upstream
                    del zone[vid], seen[vid]
            self._halting[i] = halting
            totals[4][i] += halting
            totals[5][i] += lost

    @property
    def active_faults(self) -> tuple[DetectorFault, ...]:
        """The faults drawn active for the episode since the last reset."""
        return self._faults.drawn

    def diagnostics(self, tls_id: str, time_s: int) -> dict[str, np.ndarray]:
        """With diagnostics: per diagnosed detector kind, ``<kind>_diagnostic``, the flags of each of
        ``tls_id``'s lanes' detector at ``time_s`` (`signal_marl.diagnostics`)."""
        if self._diagnostics is None:
            return {}
        flags, lanes, n = (
            self._diagnostics.flags,
            range(len(self.lanes))[self.slices[tls_id]],
            len(self.lanes),
        )
        return {
            f"{kind}_diagnostic": np.array([flags(k * n + i, time_s) for i in lanes], dtype=np.float32)
            for k, kind in enumerate(DIAGNOSED)
            if kind in self.diagnosed
        }

    def current_queue(self, lanes: Sequence[str]) -> np.ndarray:
        """The queue on ``lanes`` (any signal's) at the last sampled second."""
        return np.array([self._halting[self._index[lane]] for lane in lanes], dtype=float)

    def current_in_zone(self, tls_id: str) -> np.ndarray:
        """The vehicles between the advance loop and the stop bar of ``tls_id``'s lanes at the last
        sampled second (the loops' count: in first, out first)."""
        return np.array([len(zone) for zone in self._in_zone[self.slices[tls_id]]], dtype=float)

    def _presence(self, lanes: slice) -> np.ndarray:
        if self.mode == "oracle":
            return np.array(
                [self._vehicles_within(p, 0.0, p.presence_m) for p in self.placements[lanes]], dtype=float
            )
        count, sampled = self._sim.api.lanearea.getLastStepVehicleNumber, self._presence_sampled
        return np.array(
            [self._presence_read[i] if sampled[i] else count(f"pres_{self.lanes[i]}")
             for i in range(len(self.lanes))[lanes]],
            dtype=float,
        )  # fmt: skip

    def _cells(self, lanes: slice) -> np.ndarray:
        if self.mode == "oracle":  # each vehicle in the zone its front is on
            return np.array(
                [[self._vehicles_within(p, k * p.advance_m / CELLS, (k + 1) * p.advance_m / CELLS, front=True)
                  for k in range(CELLS)] for p in self.placements[lanes]],
                dtype=float,
            )  # fmt: skip
        count = self._sim.api.lanearea.getLastStepVehicleNumber
        return np.array(
            [[count(f"cell{k}_{lane}") for k in range(CELLS)] for lane in self.lanes[lanes]], dtype=float
        )

    def _vehicles_within(
        self, placement: LanePlacement, near_m: float, far_m: float, front: bool = False
    ) -> int:
        """Ground truth: vehicles from ``far_m`` to ``near_m`` upstream of the stop bar (by their front
        with ``front``, else any part of them past ``far_m``'s point)."""
        api = self._sim.api
        count = 0
        for lane, start, end in placement.stretch(near_m, far_m):
            for vid in api.lane.getLastStepVehicleIDs(lane):
                position = api.vehicle.getLanePosition(vid)
                count += start <= position < end if front else position >= start
        return count

    def take(self, tls_id: str, time_s: int) -> LaneReadings:
        """Readings of ``tls_id``'s lanes since its previous ``take``; starts its next interval."""
        lanes = self.slices[tls_id]
        totals = np.array(self._totals)
        delta = totals[:, lanes] - self._snapshots[tls_id][:, lanes]
        self._snapshots[tls_id] = totals
        tt_sum, crossed, discharged, arrivals, halting_s, time_loss_s = delta
        queue = np.array(self._halting[lanes], dtype=float)
        presence = self._presence(lanes) if self.presence else None
        waiting = self._in_zone[lanes]
        waited_s = np.array([sum(time_s - entry for entry in zone.values()) for zone in waiting], dtype=float)
        in_zone = self.current_in_zone(tls_id)
        oldest_wait = np.array(
            [time_s - next(iter(zone.values())) if zone else 0.0 for zone in waiting], dtype=float
        )
        since_arrival = np.minimum(time_s - np.array(self._last_arrival_s[lanes], dtype=float), GAP_CAP_S)
        counted = crossed + in_zone
        travel_time = np.where(counted > 0, (tt_sum + waited_s) / np.maximum(counted, 1), 0.0)
        stuck = stuck_vehicles(self._previous_queue[lanes], discharged, queue)
        self._previous_queue[lanes] = queue
        duration = time_s - self._last_decision_s[tls_id]
        self._last_decision_s[tls_id] = time_s
        return LaneReadings(
            queue=queue,
            travel_time_s=travel_time,
            discharged=discharged,
            stuck=stuck,
            arrivals=arrivals,
            halting_s=halting_s,
            time_loss_s=time_loss_s,
            presence=presence,
            in_zone=in_zone,
            since_arrival_s=since_arrival,
            oldest_wait_s=oldest_wait,
            free_flow_travel_time_s=self.free_flow_travel_time_s[lanes],
            duration_s=duration,
            cells=self._cells(lanes) if self.cells else None,
        )
