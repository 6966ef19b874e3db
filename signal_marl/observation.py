"""The observation: a pure function of one agent's detector readings and its signal state.

Layout for an agent with ``n`` incoming lanes and ``p`` phases (``float32``, all entries >= 0):

==================  ======  ==================================================================
slice               unit    meaning
==================  ======  ==================================================================
``[0, n)``          s       mean advance -> stop-bar travel time per lane (see ``LaneReadings``)
``[n, 2n)``         veh     queue per lane (halting vehicles in the detection zone)
``[2n, 2n + p)``    --      current phase, one-hot (the phase being served or being changed to)
``2n + p``          s       elapsed green of the current phase (0 during yellow / all-red)
==================  ======  ==================================================================
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from signal_marl.detectors import LaneReadings


def observation_space(num_lanes: int, num_phases: int) -> spaces.Box:
    """The Box of an agent's observation."""
    size = 2 * num_lanes + num_phases + 1
    return spaces.Box(low=0.0, high=np.inf, shape=(size,), dtype=np.float32)


def build_observation(
    readings: LaneReadings, phase: int, num_phases: int, elapsed_green_s: float
) -> np.ndarray:
    """Concatenate travel times, queues, the one-hot phase and the elapsed green."""
    one_hot = np.zeros(num_phases)
    one_hot[phase] = 1.0
    return np.concatenate([readings.travel_time_s, readings.queue, one_hot, [float(elapsed_green_s)]]).astype(
        np.float32
    )
