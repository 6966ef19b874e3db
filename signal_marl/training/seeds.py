"""The seed scheme: training episode ``k`` of a run with seed ``s`` runs demand seed ``s * 1000003 + k``.

The collector's workers deal the episodes out in turn (worker ``j`` of ``n`` runs ``j, j + n, ...``
from the first index no batch had reached) and run at their own pace, so one may deliver frames of
an episode ahead of the others: every index one could reach counts as used. The held-out seeds of
``signal-marl reproduce`` (10000-10004) and the validation's (20000) lie outside a run's own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from signal_marl.training.config import DQNConfig

SEED_STRIDE = 1_000_003
"""Run seed ``s`` starts its episodes' demand seeds at ``s * SEED_STRIDE``."""


def seed_base(config: DQNConfig) -> int:
    """The demand seed of training episode 0 (episode ``k``'s is this plus ``k``)."""
    return config.seed * SEED_STRIDE


def next_episode(counters: dict[str, Any], workers: int) -> int:
    """The first episode index no collected batch had reached when ``counters`` were saved. A
    checkpoint from before it was kept gives an index no worker could have reached: its workers
    started from the count of finished episodes, each stepping by the number of workers."""
    return counters.get("next_episode", workers * (counters["episodes"] + 1))


def training_seeds(config: DQNConfig, counters: dict[str, Any] | None = None) -> range:
    """The demand seeds of every episode index a run of ``config`` could reach from a checkpoint with
    ``counters`` (``None``: from the start) until it has ``config.episodes`` episodes."""
    counters = counters or {"episodes": 0, "next_episode": 0}
    workers = max(config.collector_workers, 1)
    end = next_episode(counters, workers) + workers * (max(config.episodes - counters["episodes"], 0) + 1)
    return range(seed_base(config), seed_base(config) + end)


def seeds_used(config: DQNConfig, counters: dict[str, Any] | None = None) -> set[int]:
    """The demand seeds a run of ``config`` trains and validates on until it has ``config.episodes``
    episodes, from the start or from a checkpoint with ``counters``: its training seeds, and its
    ``validation_seeds`` when it validates."""
    used = set(training_seeds(config, counters))
    return used | (set(config.validation_seeds) if config.validate_every else set())


def validation_overlap(config: DQNConfig, counters: dict[str, Any] | None = None) -> str:
    """Why the validation seeds of ``config`` would be among its training seeds, from the start or from
    a checkpoint with ``counters`` (``""``: they are not, or it does not validate)."""
    if not config.validate_every:
        return ""
    training = training_seeds(config, counters)
    among = sorted(seed for seed in set(config.validation_seeds) if seed in training)
    if not among:
        return ""
    return (
        f"validation_seeds {among} lie among the run's training seeds {training.start}-{training.stop - 1} "
        f"(seed {config.seed}, {config.episodes} episodes, {config.collector_workers} collector workers): "
        "choose validation seeds outside them, fewer episodes or another seed"
    )
