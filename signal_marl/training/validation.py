"""Validation during training: the greedy policy on the scenario's real periods, on seeds the run
never trains on; the best one is kept as ``best.pt``."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import signal_marl
from signal_marl.training.config import DQNConfig


def validate(save: Callable[[Path], None], out: Path, config: DQNConfig, in_process: bool) -> float:
    """Mean delay per vehicle (s) of the current greedy policy (written by ``save`` to a file in
    ``out``) over the validation's periods and seeds; ``inf`` if a run failed.

    ``in_process`` runs them in this process, which is free of SUMO when the collector's environments
    run in workers of their own; starting a worker costs about 4 s, most of a validation's time."""
    candidate = out / "validation.pt"
    save(candidate)
    try:
        result = signal_marl.evaluate("dqn", config.scenario, periods=config.validation_periods,
                                      seeds=config.validation_seeds, workers=0 if in_process else 1,
                                      progress=False, checkpoint=candidate)  # fmt: skip
    finally:
        candidate.unlink()
    if result.failures:
        return math.inf
    return sum(run["mean_delay_s"] for run in result.summary) / len(result.summary)
