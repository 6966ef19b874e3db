"""Simple built-in policies over the environment's observations (no learning)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from signal_marl.signals import CHANGE, KEEP


class GreedyQueuePolicy:
    """Change when the lanes waiting at red hold more queued vehicles than the lanes at green.

    It uses only what an agent observes (per-lane queues, current phase) and the paper's keep /
    change semantics, so it is a fair, sensor-based reference point.
    """

    def __init__(self, phase_lanes: Mapping[str, Sequence[Sequence[int]]]) -> None:
        self.phase_lanes = {agent: [list(p) for p in phases] for agent, phases in phase_lanes.items()}

    def __call__(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, dict]) -> dict[str, int]:
        actions = {}
        for agent, obs in observations.items():
            phases = self.phase_lanes[agent]
            num_lanes = (len(obs) - len(phases) - 1) // 2
            queue = obs[num_lanes : 2 * num_lanes]
            phase = int(infos[agent]["phase"])
            served = queue[phases[phase]].sum()
            waiting = queue[phases[(phase + 1) % len(phases)]].sum()
            actions[agent] = CHANGE if infos[agent]["due"] and waiting > served else KEEP
        return actions
