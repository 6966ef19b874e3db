"""Where the detectors lie along each incoming lane's approach, and the SUMO additional file that
declares them.

Per incoming lane of a signal:

- ``adv_<lane>``: induction loop 137.9 m upstream of the stop bar (advance detector);
- ``pres_<lane>``: 55 m lane-area (presence) detector ending at the stop bar (it can be left out
  where nothing reads it: SUMO updates every lane-area detector each step);
- ``sb_<lane>``: induction loop at the stop bar;
- ``q_<lane>``: lane-area detector from the advance detector to the stop bar, giving the halting
  (queued) vehicles;
- ``dis_<lane>``: induction loop at the start of the lane's exit lane (discharge detector);
- ``cell<k>_<lane>``: with ``cells``, `CELLS` lane-area detectors of equal length tiling the
  zone from the advance detector to the stop bar (``k = 0`` at the stop bar), the vehicles by distance
  that a radar or video detector reports.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from signal_marl.cache import write_by_content
from signal_marl.errors import ConfigurationError
from signal_marl.network import SignalTopology

HALTING_SPEED_M_S = 5 / 3.6
"""A vehicle slower than this (SUMO's lane-area default, 5 km/h) counts as queued."""
CELLS = 6
"""Zones of equal length (23 m for the paper's 137.9 m) between the advance detector and the stop bar
that the ``cells`` readings count vehicles in."""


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
        """The length of the queue detector's zone upstream of the stop bar."""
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


STOP_BAR_SETBACK_M = 0.1
"""The stop-bar loop sits this far upstream of the lane's end."""
MIN_APPROACH_M = 7.5
"""The shortest approach detectors can cover: one vehicle (5 m) and its gap (2.5 m), SUMO's defaults."""

Segment = tuple[str, float, float]
"""A stretch of one lane: ``(lane id, start position, end position)`` in metres along the lane."""


@dataclass(frozen=True)
class LanePlacement:
    """Where one incoming lane's detectors sit: distances from its stop bar upstream, along its
    approach (`approaches`). Each zone is cut where the
    approach ends; ``advance_m`` is then the real distance of the advance loop, not the layout's."""

    lane: str
    approach: tuple[str, ...]
    lengths_m: tuple[float, ...]
    advance_m: float
    presence_m: float
    queue_m: float
    exit_lanes: tuple[str, ...]

    @property
    def length_m(self) -> float:
        """The approach's length as followed upstream: the sum of its lanes' lengths."""
        return sum(self.lengths_m)

    def point(self, distance_m: float) -> tuple[str, float]:
        """The lane and position ``distance_m`` upstream of the stop bar (within the approach)."""
        for lane, length in zip(self.approach, self.lengths_m, strict=True):
            if distance_m <= length:
                return lane, length - distance_m
            distance_m -= length
        return self.approach[-1], 0.0

    def stretch(self, near_m: float, far_m: float) -> list[Segment]:
        """The lane stretches from ``far_m`` to ``near_m`` upstream of the stop bar, in driving order."""
        segments, start = [], 0.0
        for lane, length in zip(self.approach, self.lengths_m, strict=True):
            end = start + length  # this lane spans [start, end] upstream of the stop bar
            if far_m > start and near_m < end:
                segments.append((lane, max(0.0, end - far_m), length - max(0.0, near_m - start)))
            start = end
        return segments[::-1]


def lane_placements(topology: SignalTopology, layout: DetectorLayout) -> list[LanePlacement]:
    """Every incoming lane's `LanePlacement`; a lane whose approach cannot hold a vehicle
    between its detectors is refused by name."""
    placements = []
    for lane in topology.in_lanes:
        approach = topology.approaches.get(lane, (lane,))
        lengths = tuple(topology.lane_length_m[member] for member in approach)
        reach = sum(lengths)
        if reach < MIN_APPROACH_M:
            raise ConfigurationError(
                f"signal {topology.tls_id}: incoming lane {lane} is {reach:.1f} m long from where its road "
                f"begins to its stop bar, shorter than every detector needs ({MIN_APPROACH_M} m, one "
                "vehicle); lengthen it in the network"
            )
        exits = tuple(dict.fromkeys(link.out_lane for link in topology.links if link.in_lane == lane))
        advance = min(layout.advance_m, reach)
        queue = advance if layout.queue_m is None else min(layout.queue_m, reach)
        placements.append(
            LanePlacement(lane, approach, lengths, advance, min(layout.presence_m, reach), queue, exits)
        )
    return placements


def _area_detector(detector_id: str, segments: Sequence[Segment], extra: str = "") -> str:
    """A lane-area detector over ``segments`` (one lane, or a chain of lanes SUMO joins through the
    junctions between them)."""
    if len(segments) == 1:
        lane, start, end = segments[0]
        where = f'lane="{lane}" endPos="{end:.2f}" length="{end - start:.2f}"'
    else:
        lanes = " ".join(lane for lane, _, _ in segments)
        where = f'lanes="{lanes}" pos="{segments[0][1]:.2f}" endPos="{segments[-1][2]:.2f}"'
    return f'    <laneAreaDetector id="{detector_id}" {where} period="1" file="NUL"{extra}/>'


def advance_loops(placements: Sequence[LanePlacement]) -> dict[tuple[str, float], list[int]]:
    """Each advance loop's ``(lane, position)`` with the indices of the incoming lanes it counts for
    (several, where their approaches share the lane it lies on)."""
    loops: dict[tuple[str, float], list[int]] = {}
    for i, placement in enumerate(placements):
        lane, pos = placement.point(placement.advance_m)
        loops.setdefault((lane, round(pos, 2)), []).append(i)
    return loops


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
        placements = lane_placements(topology, layout)
        for (lane, pos), fed in advance_loops(placements).items():
            lines.append(
                f'    <inductionLoop id="adv_{placements[fed[0]].lane}" lane="{lane}" pos="{pos:.2f}" '
                'period="1" file="NUL"/>'
            )
        for placement in placements:
            lane = placement.lane
            end = topology.lane_length_m[lane]
            if presence:
                lines.append(_area_detector(f"pres_{lane}", placement.stretch(0.0, placement.presence_m)))
            if cells:
                cell_m = placement.advance_m / CELLS
                lines += [
                    _area_detector(f"cell{k}_{lane}", placement.stretch(k * cell_m, (k + 1) * cell_m))
                    for k in range(CELLS)
                ]
            lines += [
                _area_detector(
                    f"q_{lane}", placement.stretch(0.0, placement.queue_m),
                    f' timeThreshold="0" speedThreshold="{HALTING_SPEED_M_S:.4f}"',
                ),
                f'    <inductionLoop id="sb_{lane}" lane="{lane}" pos="{end - STOP_BAR_SETBACK_M:.2f}" '
                'period="1" file="NUL"/>',
            ]  # fmt: skip
        for out in dict.fromkeys(out for placement in placements for out in placement.exit_lanes):
            pos = min(layout.discharge_m, topology.lane_length_m[out] / 2)  # an exit lane may be short
            lines.append(
                f'    <inductionLoop id="dis_{out}" lane="{out}" pos="{pos:.2f}" period="1" file="NUL"/>'
            )
    lines.append("</additional>")
    return write_by_content(folder, "detectors", ".add.xml", "\n".join(lines) + "\n")
