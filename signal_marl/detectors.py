"""Detectors laid out as in the paper, and per-lane readings over each agent's decision interval.

Per incoming lane of a signal:

- ``adv_<lane>``: induction loop 137.9 m upstream of the stop bar (advance detector);
- ``pres_<lane>``: 55 m lane-area (presence) detector ending at the stop bar (it can be left out
  where nothing reads it: SUMO updates every lane-area detector each step);
- ``sb_<lane>``: induction loop at the stop bar;
- ``q_<lane>``: lane-area detector from the advance detector to the stop bar, giving the halting
  (queued) vehicles;
- ``dis_<lane>``: induction loop at the start of the lane's exit lane (discharge detector);
- ``cell<k>_<lane>``: with ``cells``, :data:`CELLS` lane-area detectors of equal length tiling the
  zone from the advance detector to the stop bar (``k = 0`` at the stop bar), the vehicles by distance
  that a radar or video detector reports.

Readings come only through SUMO's detector APIs, sampled every simulated second and summed into
monotone counters (loops count the vehicles that reach them, as a loop's rising edges do); an
agent's interval is the difference of the counters between its decisions. Travel times pair the
advance and stop-bar loop counts first in, first out (one lane, no overtaking), as input-output
counting does in the field. The ``oracle`` mode reads the same quantities from ground truth (every
vehicle on the lane: positions and speeds, the queue not limited to the detection zone) for
comparison.
"""

from __future__ import annotations

import numbers
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from signal_marl.cache import write_by_content
from signal_marl.errors import ConfigurationError
from signal_marl.network import SignalTopology
from signal_marl.simulation import Simulation

SENSOR_MODES = ("detector", "oracle")
HALTING_SPEED_M_S = 5 / 3.6
"""A vehicle slower than this (SUMO's lane-area default, 5 km/h) counts as queued."""
CELLS = 6
"""Zones of equal length (23 m for the paper's 137.9 m) between the advance detector and the stop bar
that the ``cells`` readings count vehicles in."""
GAP_CAP_S = 60.0
"""``LaneReadings.since_arrival_s`` stops growing here (and starts here: no vehicle yet)."""


@dataclass(frozen=True)
class DetectorLayout:
    """Where the detectors sit, in metres."""

    advance_m: float = 137.9
    """Advance detector distance upstream of the stop bar."""
    presence_m: float = 55.0
    """Length of the stop-bar presence (gap-out) detector."""
    discharge_m: float = 1.0
    """Discharge detector distance downstream of the exit lane's start."""
    queue_m: float | None = None
    """Length of the queue detector ending at the stop bar; ``None``: up to the advance detector, as
    the paper's loops see it. Queues longer than this zone read as the zone's capacity (about 18
    vehicles for 137.9 m); a longer zone models queue sensing beyond the advance loop."""

    @property
    def queue_zone_m(self) -> float:
        return self.advance_m if self.queue_m is None else self.queue_m

    def __post_init__(self) -> None:
        for name in ("advance_m", "presence_m", "discharge_m", "queue_m"):
            value = getattr(self, name)
            if value is None and name == "queue_m":
                continue
            if not isinstance(value, numbers.Real) or isinstance(value, bool | np.bool_) or not value > 0:
                raise ConfigurationError(f"{name} must be a positive distance in metres, got {value!r}")
        if self.presence_m > self.advance_m:
            raise ConfigurationError(
                f"presence_m ({self.presence_m}) must not reach beyond advance_m ({self.advance_m})"
            )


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
    """Seconds since the advance loop last counted a vehicle, at most :data:`GAP_CAP_S` (the gap a
    fully actuated controller times on the green approach)."""
    oldest_wait_s: np.ndarray
    """Seconds since the oldest vehicle still between the loops passed the advance loop (0 when none):
    on a red approach, how long its first vehicle has been kept."""
    free_flow_travel_time_s: np.ndarray
    """Advance -> stop-bar distance over the speed limit: the desired travel time."""
    duration_s: int
    """Length of the interval."""
    cells: np.ndarray | None = None
    """Vehicles on each of the :data:`CELLS` zones between the stop bar and the advance detector at the
    interval's end, shape ``(lanes, CELLS)``, the stop bar's zone first (``None`` without them). A
    zone counts every vehicle on it, so one that straddles two zones counts in both."""


def stuck_vehicles(previous_queue: np.ndarray, discharged: np.ndarray, queue: np.ndarray) -> np.ndarray:
    """Vehicles queued at the previous decision that are still queued: ``min(L, max(0, L_prev - F))``."""
    return np.minimum(queue, np.maximum(0.0, previous_queue - discharged))


def check_layout(topology: SignalTopology, layout: DetectorLayout) -> None:
    """Refuse a layout that does not fit the signal's lanes."""
    for lane in topology.in_lanes:
        if topology.lane_length_m[lane] <= layout.advance_m:
            raise ConfigurationError(
                f"lane {lane} of signal {topology.tls_id} is {topology.lane_length_m[lane]:.1f} m long, "
                f"too short for an advance detector {layout.advance_m} m upstream of the stop bar"
            )
        if topology.lane_length_m[lane] < layout.queue_zone_m:
            raise ConfigurationError(
                f"lane {lane} of signal {topology.tls_id} is {topology.lane_length_m[lane]:.1f} m long, "
                f"shorter than the {layout.queue_zone_m} m queue detector"
            )
    for lane in topology.out_lanes:
        if topology.lane_length_m[lane] <= layout.discharge_m:
            raise ConfigurationError(f"exit lane {lane} is too short for the discharge detector")
    exits = [_exit_lane(topology, lane) for lane in topology.in_lanes]
    if len(set(exits)) != len(exits):
        raise ConfigurationError(
            f"signal {topology.tls_id}: an exit lane is fed by several incoming lanes, so its "
            "discharge detector cannot be attributed to one lane (only through movements are supported)"
        )


def _exit_lane(topology: SignalTopology, in_lane: str) -> str:
    outs = [link.out_lane for link in topology.links if link.in_lane == in_lane]
    if len(outs) != 1:
        raise ConfigurationError(
            f"lane {in_lane} of signal {topology.tls_id} feeds {len(outs)} exit lanes; "
            "only one movement per incoming lane is supported"
        )
    return outs[0]


def write_detector_file(
    folder: Path,
    topologies: Sequence[SignalTopology],
    layout: DetectorLayout,
    presence: bool = True,
    cells: bool = False,
) -> Path:
    """Write (once, named by its content) the SUMO additional file declaring every detector (the
    presence detectors only with ``presence``, the cells only with ``cells``)."""
    lines = ["<additional>"]
    for topology in topologies:
        check_layout(topology, layout)
        for lane in topology.in_lanes:
            end = topology.lane_length_m[lane]
            advance = end - layout.advance_m
            stop_bar = end - 0.1
            out = _exit_lane(topology, lane)
            lines.append(
                f'    <inductionLoop id="adv_{lane}" lane="{lane}" pos="{advance:.2f}" '
                'period="1" file="NUL"/>'
            )
            if presence:
                lines.append(
                    f'    <laneAreaDetector id="pres_{lane}" lane="{lane}" endPos="{end:.2f}" '
                    f'length="{layout.presence_m:.2f}" period="1" file="NUL"/>'
                )
            if cells:
                cell_m = layout.advance_m / CELLS
                lines += [
                    f'    <laneAreaDetector id="cell{k}_{lane}" lane="{lane}" '
                    f'endPos="{end - k * cell_m:.2f}" length="{cell_m:.2f}" period="1" file="NUL"/>'
                    for k in range(CELLS)
                ]
            lines += [
                f'    <laneAreaDetector id="q_{lane}" lane="{lane}" endPos="{end:.2f}" '
                f'length="{layout.queue_zone_m:.2f}" period="1" file="NUL" timeThreshold="0" '
                f'speedThreshold="{HALTING_SPEED_M_S:.4f}"/>',
                f'    <inductionLoop id="sb_{lane}" lane="{lane}" pos="{stop_bar:.2f}" '
                'period="1" file="NUL"/>',
                f'    <inductionLoop id="dis_{lane}" lane="{out}" pos="{layout.discharge_m:.2f}" '
                'period="1" file="NUL"/>',
            ]
    lines.append("</additional>")
    return write_by_content(folder, "detectors", ".add.xml", "\n".join(lines) + "\n")


def _entries(on_loops: dict[str, tuple[str, ...]], loop_id: str, now_on: tuple[str, ...]) -> int:
    """Vehicles that reached the loop in the last second, given the vehicles on it now (a field loop
    counts the rising edges of its presence signal; SUMO's interval count would count a vehicle
    standing on the loop again in every 1 s interval, so queues over a loop would count many times)."""
    before = on_loops[loop_id]
    on_loops[loop_id] = now_on
    if not before:
        return len(now_on)
    return sum(vehicle not in before for vehicle in now_on) if now_on else 0


class SensorBank:
    """Samples every detector each simulated second and serves each agent its interval readings
    (the presence readings only with ``presence``, the cells only with ``cells``; the detector file
    must match)."""

    def __init__(
        self,
        topologies: Sequence[SignalTopology],
        layout: DetectorLayout,
        mode: str = "detector",
        presence: bool = True,
        cells: bool = False,
    ) -> None:
        if mode not in SENSOR_MODES:
            raise ConfigurationError(f"sensors must be one of {SENSOR_MODES}, got {mode!r}")
        self.mode = mode
        self.presence = presence
        self.cells = cells
        self.layout = layout
        self.lanes: list[str] = []
        self.exit_lanes: list[str] = []
        self.slices: dict[str, slice] = {}
        self._speed_limit: list[float] = []
        self._advance_pos: dict[str, float] = {}
        self._queue_zone_start: dict[str, float] = {}
        for topology in topologies:
            check_layout(topology, layout)
            start = len(self.lanes)
            for lane in topology.in_lanes:
                self.lanes.append(lane)
                self.exit_lanes.append(_exit_lane(topology, lane))
                self._speed_limit.append(topology.lane_speed_m_s[lane])
                self._advance_pos[lane] = topology.lane_length_m[lane] - layout.advance_m
                self._queue_zone_start[lane] = topology.lane_length_m[lane] - layout.queue_zone_m
            self.slices[topology.tls_id] = slice(start, len(self.lanes))
        self.free_flow_travel_time_s = layout.advance_m / np.array(self._speed_limit)
        self._index = {lane: i for i, lane in enumerate(self.lanes)}
        self._ids = [(f"sb_{lane}", f"q_{lane}", f"dis_{lane}", f"adv_{lane}") for lane in self.lanes]
        self.reset(None)

    def reset(self, sim: Simulation | None) -> None:
        """Bind to a freshly started simulation and zero every counter."""
        self._sim = sim
        n = len(self.lanes)
        # Monotone per-lane totals since the start of the run, one list per quantity (plain lists:
        # they are updated every simulated second): travel-time sum, vehicles crossing the stop
        # bar, discharged, arrivals, halting vehicle-seconds, lost vehicle-seconds.
        self._totals = [[0.0] * n for _ in range(6)]
        self._halting = [0] * n
        self._snapshots = {tls: np.zeros((6, n)) for tls in self.slices}
        self._previous_queue = np.zeros(n)
        self._last_decision_s = dict.fromkeys(self.slices, 0)
        # Entry times at the advance detector of the vehicles still between it and the stop bar.
        # One lane is first-in first-out, so loop counts alone pair each crossing with its entry.
        self._in_zone: list[deque[int]] = [deque() for _ in range(n)]
        self._last_arrival_s = [-GAP_CAP_S] * n
        self._on_loops: dict[str, tuple[str, ...]] = {
            loop: () for ids in self._ids for loop in (ids[0], ids[2], ids[3])
        }
        self._entered: dict[str, dict[str, int]] = {lane: {} for lane in self.lanes}

    def sample(self) -> None:
        """Read every detector for the second just simulated."""
        if self.mode == "oracle":
            self._sample_oracle()
            return
        api = self._sim.api
        now = self._sim.time_s
        e2, e1 = api.lanearea, api.inductionloop
        tt_sum, crossed_total, discharged, arrivals, halting_s, time_loss_s = self._totals
        halting_now, speed_limit = self._halting, self._speed_limit
        on_loops, entries = self._on_loops, _entries
        ids_on = e1.getLastStepVehicleIDs
        for i, (sb_id, q_id, dis_id, adv_id) in enumerate(self._ids):
            zone = self._in_zone[i]
            entering = entries(on_loops, adv_id, ids_on(adv_id))
            if entering:
                arrivals[i] += entering
                zone.extend([now] * entering)
                self._last_arrival_s[i] = now
            crossed = entries(on_loops, sb_id, ids_on(sb_id))
            if crossed:
                crossed_total[i] += crossed
                for _ in range(crossed):
                    tt_sum[i] += now - (zone.popleft() if zone else now)
            discharged[i] += entries(on_loops, dis_id, ids_on(dis_id))
            halting = e2.getLastStepHaltingNumber(q_id)
            halting_now[i] = halting
            halting_s[i] += halting
            on_zone = e2.getLastStepVehicleNumber(q_id)
            if on_zone:
                time_loss_s[i] += on_zone * max(0.0, 1.0 - e2.getLastStepMeanSpeed(q_id) / speed_limit[i])

    def _sample_oracle(self) -> None:
        api = self._sim.api
        now = self._sim.time_s
        totals = self._totals
        for i, lane in enumerate(self.lanes):
            entered = self._entered[lane]
            ids = api.lane.getLastStepVehicleIDs(lane)
            present = set(ids)
            halting, lost = 0, 0.0
            for vid in ids:
                position = api.vehicle.getLanePosition(vid)
                if vid not in entered and position >= self._advance_pos[lane]:
                    entered[vid] = now
                    totals[3][i] += 1
                    self._last_arrival_s[i] = now
                speed = api.vehicle.getSpeed(vid)
                halting += speed < HALTING_SPEED_M_S
                if position >= self._queue_zone_start[lane]:  # on the queue detector
                    lost += max(0.0, 1.0 - speed / api.vehicle.getAllowedSpeed(vid))
            for vid in [v for v in entered if v not in present]:
                totals[0][i] += now - entered.pop(vid)
                totals[1][i] += 1
                totals[2][i] += 1
            self._halting[i] = halting
            totals[4][i] += halting
            totals[5][i] += lost
            self._in_zone[i] = deque(entered.values())

    def current_queue(self, lanes: Sequence[str]) -> np.ndarray:
        """The queue on ``lanes`` (any signal's) at the last sampled second."""
        return np.array([self._halting[self._index[lane]] for lane in lanes], dtype=float)

    def current_in_zone(self, tls_id: str) -> np.ndarray:
        """The vehicles between the advance loop and the stop bar of ``tls_id``'s lanes at the last
        sampled second (the loops' count: in first, out first)."""
        return np.array([len(zone) for zone in self._in_zone[self.slices[tls_id]]], dtype=float)

    def _presence(self, lanes: slice) -> np.ndarray:
        api = self._sim.api
        if self.mode == "oracle":
            counts = []
            for lane in self.lanes[lanes]:
                start = self._advance_pos[lane] + self.layout.advance_m - self.layout.presence_m
                ids = api.lane.getLastStepVehicleIDs(lane)
                counts.append(sum(api.vehicle.getLanePosition(v) >= start for v in ids))
            return np.array(counts, dtype=float)
        return np.array(
            [api.lanearea.getLastStepVehicleNumber(f"pres_{lane}") for lane in self.lanes[lanes]], dtype=float
        )

    def _cells(self, lanes: slice) -> np.ndarray:
        api = self._sim.api
        if self.mode == "oracle":  # each vehicle in the zone its front is on
            cell_m = self.layout.advance_m / CELLS
            counts = np.zeros((len(self.lanes[lanes]), CELLS))
            for row, lane in enumerate(self.lanes[lanes]):
                end = self._advance_pos[lane] + self.layout.advance_m
                for v in api.lane.getLastStepVehicleIDs(lane):
                    k = int((end - api.vehicle.getLanePosition(v)) // cell_m)
                    if 0 <= k < CELLS:
                        counts[row, k] += 1
            return counts
        count = api.lanearea.getLastStepVehicleNumber
        return np.array(
            [[count(f"cell{k}_{lane}") for k in range(CELLS)] for lane in self.lanes[lanes]], dtype=float
        )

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
        waited_s = np.array([sum(time_s - entry for entry in zone) for zone in waiting], dtype=float)
        in_zone = self.current_in_zone(tls_id)
        oldest_wait = np.array([time_s - zone[0] if zone else 0.0 for zone in waiting], dtype=float)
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
