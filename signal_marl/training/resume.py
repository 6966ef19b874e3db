"""A run's folder: refusing to overwrite one, reading the configuration of the run it holds, and the
checks before resuming it (a resumed run keeps its configuration; only ``episodes`` may change)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

from signal_marl.errors import ConfigurationError
from signal_marl.registry import spec
from signal_marl.training.checkpoint import load_checkpoint, previous_path
from signal_marl.training.config import DQNConfig
from signal_marl.training.seeds import seeds_used, validation_overlap

CHECKPOINT, BEST, REPLAY, LOG, CURVE = (
    "checkpoint.pt",
    "best.pt",
    "replay.pt",
    "training.csv",
    "training_curve.png",
)
"""The files a run writes into its folder (and ``NAME.prev.pt`` beside each checkpoint and replay file)."""
RUN_FILES = (CHECKPOINT, previous_path(Path(CHECKPOINT)).name, REPLAY, previous_path(Path(REPLAY)).name, BEST,
             LOG, CURVE)  # fmt: skip
"""Every file of a run, which ``restart`` removes."""


def stored_config(state: dict[str, Any], path: Path) -> DQNConfig:
    """The configuration the checkpoint ``state`` (read from ``path``) was trained with."""
    try:
        return DQNConfig(**state["config"])
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(
            f"the configuration of {path} is not one this package trains ({exc})"
        ) from None


def checkpoint_config(path: Path) -> DQNConfig:
    """The configuration the checkpoint at ``path`` was trained with."""
    return stored_config(load_checkpoint(path), path)


def run_config(out: Path) -> DQNConfig | None:
    """The configuration of the training run in ``out`` (``None``: there is none). An unreadable
    checkpoint is refused with the ways out: the previous checkpoint, the best policy, or a restart."""
    path = Path(out) / CHECKPOINT
    if not path.exists():
        return None
    try:
        return checkpoint_config(path)
    except ConfigurationError as exc:
        raise ConfigurationError(
            f"{exc}: the run in {out} cannot be resumed from it. {_ways_out(Path(out))}"
        ) from None


def _ways_out(out: Path) -> str:
    """What a user can do with the run in ``out`` whose checkpoint cannot be read."""
    ways = []
    previous = previous_path(out / CHECKPOINT)
    try:
        episodes = load_checkpoint(previous)["counters"]["episodes"]
    except (ConfigurationError, KeyError):
        pass
    else:
        replay = previous_path(out / REPLAY)
        ways.append(
            f"resume from the previous checkpoint (episode {episodes}): move {previous} to {out / CHECKPOINT}"
            + (f" and {replay} to {out / REPLAY}" if replay.exists() else "")
            + ", then run again with --resume"
        )
    if (out / BEST).exists():
        ways.append(
            f"take its best policy so far: evaluate it with --checkpoint {out / BEST}, or copy it to "
            f"{out / CHECKPOINT} and run again with --resume (its replay buffer refills first)"
        )
    ways.append(
        "start over: run again with --restart (which removes this run's files), or train into another folder"
    )
    return "Ways out: " + "; or ".join(ways) + "."


def refuse_existing_run(out: Path) -> None:
    """Raise `ConfigurationError` if ``out`` holds a training run: a new run never
    overwrites one."""
    if (Path(out) / CHECKPOINT).exists():
        run_config(out)  # an unreadable one is refused with the way out, not sent to --resume
        raise ConfigurationError(
            f"{out} holds a training run already ({CHECKPOINT}); continue it with --resume, start over "
            "with --restart (which removes its files), or choose another folder"
        )


def remove_run(out: Path) -> None:
    """Remove the files of the run in ``out`` (`RUN_FILES` and its TensorBoard logs), to start over."""
    for name in RUN_FILES:
        (Path(out) / name).unlink(missing_ok=True)
    shutil.rmtree(Path(out) / "tensorboard", ignore_errors=True)


def check_resume(out: Path, settings: dict[str, Any]) -> DQNConfig:
    """The configuration of the training run in ``out`` to resume, refusing ``settings`` (fields of
    `DQNConfig`) that differ from it: a resumed run keeps its configuration, only ``episodes``
    may change."""
    run = run_config(out)
    if run is None:
        raise ConfigurationError(f"nothing to resume in {out}: it holds no {CHECKPOINT}")
    differ = [
        f"{key}={getattr(run, key)!r} (given {value!r})"
        for key, value in settings.items()
        if key != "episodes" and _as_stored(value) != _as_stored(getattr(run, key))
    ]
    if differ:
        raise ConfigurationError(
            f"the run in {out} was trained with {', '.join(differ)}: a resumed run keeps its configuration "
            "(only the episodes may change); drop those settings, or train into another folder"
        )
    return run


def _as_stored(value: object) -> object:
    return list(value) if isinstance(value, tuple) else value


def run_seeds(config: DQNConfig, resume: Path | None = None) -> set[int]:
    """`seeds_used` by a run of ``config`` until it has
    ``config.episodes`` episodes: from the start, or resuming the run in the folder ``resume`` (with
    its own configuration but the episodes)."""
    if resume is None:
        return seeds_used(config)
    state = load_checkpoint(Path(resume) / CHECKPOINT)
    stored = stored_config(state, Path(resume) / CHECKPOINT)
    return seeds_used(dataclasses.replace(stored, episodes=config.episodes), state["counters"])


def checkpoint_seeds(path: Path) -> set[int]:
    """The seeds the training of the checkpoint at ``path`` used, as far as it had gone."""
    state = load_checkpoint(path)
    counters = state["counters"]
    return seeds_used(
        dataclasses.replace(stored_config(state, path), episodes=counters["episodes"]), counters
    )


def open_run(
    config: DQNConfig, out: Path, resume: bool = False, restart: bool = False
) -> tuple[DQNConfig, dict[str, Any] | None]:
    """The configuration to train into ``out`` and the checkpoint to continue from (``None``: from
    the start): a new run refuses a folder that holds one (``restart`` removes its files first); a
    resumed one takes its own configuration with ``config.episodes``, refusing validation seeds its
    workers may have reached meanwhile."""
    out = Path(out)
    spec(config.scenario)  # an unknown scenario fails before anything is written or removed
    if resume and restart:
        raise ConfigurationError("resume continues the run in the folder and restart removes it: give one")
    if restart:
        remove_run(out)
    if not resume:
        refuse_existing_run(out)
        return config, None
    check_resume(out, {})  # no run, or an unreadable checkpoint, is refused (with the ways out)
    state = load_checkpoint(out / CHECKPOINT, config.scenario)
    config = dataclasses.replace(stored_config(state, out / CHECKPOINT), episodes=config.episodes)
    if state["counters"]["episodes"] < config.episodes:
        overlap = validation_overlap(config, state["counters"])  # its workers may have run ahead
        if overlap:
            raise ConfigurationError(overlap)
    return config, state
