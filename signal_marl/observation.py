"""The observation: a pure function of one agent's detector readings and its signal state.

Two layouts. ``"paper"`` (the default) is Tan et al.'s state. For an agent with ``n`` incoming lanes
and ``p`` phases (``float32``, all entries >= 0):

==================  ======  ==================================================================
slice               unit    meaning
==================  ======  ==================================================================
``[0, n)``          s       mean advance -> stop-bar travel time per lane (see ``LaneReadings``)
``[n, 2n)``         veh     queue per lane (halting vehicles in the detection zone)
``[2n, 2n + p)``    --      current phase, one-hot (the phase being served or being changed to)
``2n + p``          s       elapsed green of the current phase (0 during yellow / all-red)
==================  ======  ==================================================================

``"extended"`` appends what the same loops and the presence detector also tell, and what a fully
actuated controller acts on: whether vehicles are still coming on the green approach.

=============================  ======  ========================================================
slice                          unit    meaning
=============================  ======  ========================================================
``[2n + p + 1, 3n + p + 1)``   veh     vehicles on the 55 m stop-bar presence detector per lane
``[3n + p + 1, 4n + p + 1)``   veh     vehicles between the advance loop and the stop bar per
                                       lane (input-output count: moving or queued)
=============================  ======  ========================================================

``"timed"`` appends to ``"extended"`` when the same loops last counted: the gap a fully actuated
controller times, and how long the first vehicle of a red approach has waited.

=============================  ======  ========================================================
slice                          unit    meaning
=============================  ======  ========================================================
``[4n + p + 1, 5n + p + 1)``   s       since the advance loop last counted a vehicle (at most 60)
``[5n + p + 1, 6n + p + 1)``   s       since the oldest vehicle between the loops passed the
                                       advance loop (0 when none)
=============================  ======  ========================================================

``"radar"`` appends to ``"extended"`` where the vehicles between the loops are: the vehicles on each
of `CELLS` zones of equal length (23 m) from the stop bar to the advance
detector, as a radar or video detector reports them by distance (lane-area detectors in SUMO).

=========================================  ======  ============================================
slice                                      unit    meaning
=========================================  ======  ============================================
``[4n + p + 1, 4n + p + 1 + 6n)``          veh     per lane (lane by lane), the vehicles on each
                                                   zone, the stop bar's first
=========================================  ======  ============================================
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from gymnasium import spaces

from signal_marl.detectors import CELLS, LaneReadings
from signal_marl.errors import ConfigurationError

EXTRA_LANE_READINGS: dict[str, tuple[str, ...]] = {
    "paper": (),
    "extended": ("presence", "in_zone"),
    "timed": ("presence", "in_zone", "since_arrival_s", "oldest_wait_s"),
    "radar": ("presence", "in_zone", "cells"),
}
"""Per layout, the `LaneReadings` fields appended per lane after the elapsed green, in order."""
OBSERVATIONS = tuple(EXTRA_LANE_READINGS)


def extra_lane_readings(kind: str) -> tuple[str, ...]:
    """The readings layout ``kind`` appends to the paper's observation (see the tables above)."""
    if kind not in EXTRA_LANE_READINGS:
        raise ConfigurationError(f"observation must be one of {OBSERVATIONS}, got {kind!r}")
    return EXTRA_LANE_READINGS[kind]


def reads_presence(kind: str) -> bool:
    """Whether layout ``kind`` reads the 55 m presence detector."""
    return "presence" in extra_lane_readings(kind)


def reads_cells(kind: str) -> bool:
    """Whether layout ``kind`` reads the zones between the loops (see ``"radar"``)."""
    return "cells" in extra_lane_readings(kind)


def reading_width(name: str) -> int:
    """Entries per lane of an appended reading."""
    return CELLS if name == "cells" else 1


class Block(NamedTuple):
    """A run of observation entries: ``width`` per lane of the `LaneReadings` field ``name``
    (lane by lane), or, for the signal's own state (``per_lane=False``), ``width`` in all."""

    name: str
    width: int
    per_lane: bool = True


@functools.cache
def observation_blocks(num_phases: int, kind: str = "paper") -> tuple[Block, ...]:
    """The blocks of layout ``kind``, in order: the one description of the tables above that
    building, sizing, scaling and permuting an observation all follow."""
    return (
        Block("travel_time_s", 1),
        Block("queue", 1),
        Block("phase", num_phases, per_lane=False),
        Block("elapsed_green_s", 1, per_lane=False),
        *(Block(name, reading_width(name)) for name in extra_lane_readings(kind)),
    )


UNITS = {
    "travel_time_s": "s", "queue": "veh", "phase": "one-hot", "elapsed_green_s": "s", "presence": "veh",
    "in_zone": "veh", "since_arrival_s": "s", "oldest_wait_s": "s", "cells": "veh",
}  # fmt: skip
"""The unit of each block's entries."""


class LayoutEntry(NamedTuple):
    """Where one block lies in an agent's observation: entries ``[start, stop)``, in ``unit``; a
    per-lane block holds ``width`` entries for each of ``lanes`` in turn, the phase block one per
    phase of ``phases``."""

    name: str
    unit: str
    start: int
    stop: int
    width: int
    lanes: tuple[str, ...] = ()
    phases: tuple[str, ...] = ()


def observation_layout(lanes: Sequence[str], phases: Sequence[str], kind: str = "paper") -> list[LayoutEntry]:
    """The layout of the observation of an agent with incoming ``lanes`` and phases named ``phases``
    (see `signal_marl.SignalParallelEnv.observation_layout`)."""
    layout, start = [], 0
    for block in observation_blocks(len(phases), kind):
        stop = start + block_size(block, len(lanes))
        layout.append(
            LayoutEntry(
                block.name, UNITS[block.name], start, stop, block.width,
                tuple(lanes) if block.per_lane else (), tuple(phases) if block.name == "phase" else (),
            )
        )  # fmt: skip
        start = stop
    return layout


def block_size(block: Block, num_lanes: int) -> int:
    """Entries of ``block`` in the observation of an agent with ``num_lanes`` lanes."""
    return block.width * num_lanes if block.per_lane else block.width


def observation_size(num_lanes: int, num_phases: int, kind: str = "paper") -> int:
    """Number of entries of an agent's observation."""
    return sum(block_size(block, num_lanes) for block in observation_blocks(num_phases, kind))


def observation_space(num_lanes: int, num_phases: int, kind: str = "paper") -> spaces.Box:
    """The Box of an agent's observation."""
    size = observation_size(num_lanes, num_phases, kind)
    return spaces.Box(low=0.0, high=np.inf, shape=(size,), dtype=np.float32)


def build_observation(
    readings: LaneReadings, phase: int, num_phases: int, elapsed_green_s: float, kind: str = "paper"
) -> np.ndarray:
    """Concatenate travel times, queues, the one-hot phase and the elapsed green (and, ``extended``,
    presence and vehicles in the zone; ``timed``, also the two loop timers; ``radar``, the zones)."""
    one_hot = np.zeros(num_phases)
    one_hot[phase] = 1.0
    own = {"phase": one_hot, "elapsed_green_s": [float(elapsed_green_s)]}
    parts = [
        np.ravel(getattr(readings, block.name)) if block.per_lane else own[block.name]
        for block in observation_blocks(num_phases, kind)
    ]
    return np.concatenate(parts).astype(np.float32)


def lane_permutation(order: Sequence[int], num_phases: int, kind: str = "paper") -> list[int]:
    """Indices that rearrange an observation lane by lane: ``observation[indices]`` is the observation
    ``build_observation`` gives when lane ``i``'s readings are those of lane ``order[i]`` (the phase
    and the elapsed green stay)."""
    n = len(order)
    if sorted(order) != list(range(n)):
        raise ConfigurationError(f"order must be a permutation of range({n}), got {list(order)}")
    indices: list[int] = []
    for block in observation_blocks(num_phases, kind):
        start, width = len(indices), block.width
        if block.per_lane:
            indices += [start + lane * width + k for lane in order for k in range(width)]
        else:
            indices += range(start, start + width)
    return indices


def mirror_symmetries(
    phase_lanes: Sequence[Sequence[int]], num_lanes: int, kind: str = "paper"
) -> list[list[int]]:
    """The observation permutations (see `lane_permutation`) of the mirror images of a junction
    whose every phase serves two opposing approaches: each phase's two lanes swapped or not, every
    combination (four for a two-phase junction: as it is, west <-> east, north <-> south, both). An
    isolated junction whose opposing approaches are alike looks the same to its signal in each."""
    pairs = [tuple(lanes) for lanes in phase_lanes]
    served = sorted(lane for pair in pairs for lane in pair)
    if any(len(pair) != 2 for pair in pairs) or served != list(range(num_lanes)):
        raise ConfigurationError(
            "mirror symmetry needs every phase to serve two lanes (opposing approaches) and every lane "
            f"to be served by one phase; the phases serve lanes {[list(pair) for pair in pairs]}"
        )
    symmetries = []
    for swaps in itertools.product((False, True), repeat=len(pairs)):
        order = list(range(num_lanes))
        for (a, b), swap in zip(pairs, swaps, strict=True):
            if swap:
                order[a], order[b] = b, a
        symmetries.append(lane_permutation(order, len(pairs), kind))
    return symmetries
