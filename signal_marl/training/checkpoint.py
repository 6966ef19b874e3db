"""The checkpoint format: what a training saves (``checkpoint.pt``, ``best.pt``, ``replay.pt``) and
how it is read back.

A checkpoint is a ``torch.save`` of a dict of tensors and plain containers, tagged with
`CHECKPOINT_FORMAT`, and is read with ``torch.load(weights_only=True)``: a file from a
stranger cannot run code. Every file is written atomically (a crash leaves the old one whole), and
`save_keeping_previous` keeps the file it replaces as ``NAME.prev.pt``, so that a checkpoint
damaged after it was written still leaves the one before it.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torchrl.data import ReplayBuffer

from signal_marl.cache import atomic_path
from signal_marl.errors import ConfigurationError

CHECKPOINT_FORMAT = "signal_marl.dqn/1"
"""The ``format`` entry of every checkpoint this package writes and reads."""


def save_checkpoint(path: Path, payload: Mapping[str, Any]) -> None:
    """Write ``payload`` with torch.save to ``path`` atomically (a crash leaves the old file)."""
    with atomic_path(path) as tmp:
        torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)


def previous_path(path: Path) -> Path:
    """Where `save_keeping_previous` keeps the file ``path`` held before: ``NAME.prev.pt``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def save_keeping_previous(path: Path, payload: Mapping[str, Any]) -> None:
    """`save_checkpoint`, keeping the file it replaces as `previous_path`. At every moment
    ``path`` holds a whole file (the old one, then the new one)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)
        if path.is_file():
            _keep(path, previous_path(path))


def _keep(path: Path, kept: Path) -> None:
    """Make ``kept`` a copy of ``path``, atomically: a hard link (no data written) where the file
    system has them."""
    with atomic_path(kept) as tmp:
        tmp.unlink()
        try:
            os.link(path, tmp)
        except OSError:  # no hard links here
            shutil.copyfile(path, tmp)


def load_checkpoint(path: Path, scenario_id: str | None = None, holds: str = "policy") -> dict[str, Any]:
    """Read a checkpoint; a missing, corrupted or foreign file, another scenario's, or one that does
    not hold ``holds`` (``"policy"``: a training's checkpoint or best policy; ``"buffer"``: its replay
    buffer) is refused."""
    path = Path(path)
    if path.is_dir():
        raise ConfigurationError(
            f"checkpoint {path} is a folder: give a file in it, such as {path / 'best.pt'}"
        )
    if not path.is_file():
        raise ConfigurationError(f"checkpoint {path} does not exist")
    try:  # weights_only: tensors and plain containers only, so a stranger's file cannot run code
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigurationError(
            f"checkpoint {path} is not readable ({type(exc).__name__}: {reason})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigurationError(f"{path} is not a signal_marl DQN checkpoint")
    if holds not in payload:
        what = "a replay buffer" if "buffer" in payload else "a training's checkpoint"
        wanted = "a trained policy (checkpoint.pt or best.pt)" if holds == "policy" else "a replay buffer"
        raise ConfigurationError(f"{path} holds {what}, not {wanted}")
    if scenario_id is not None and payload["scenario"] != scenario_id:
        raise ConfigurationError(
            f"checkpoint {path} was trained on {payload['scenario']!r}, not {scenario_id!r}"
        )
    return payload


def restore_replay(buffer: ReplayBuffer, path: Path, scenario: str, frames: int) -> None:
    """Refill ``buffer`` from the replay file saved with the checkpoint of ``frames`` frames; without
    one (a run from before replay files, or a file that does not match), say it starts empty."""
    try:
        saved = load_checkpoint(path, scenario, holds="buffer")
    except ConfigurationError as error:
        reason = str(error)
    else:
        if saved["frames"] == frames:
            buffer.load_state_dict(saved["buffer"])
            return
        reason = f"{path} holds the buffer of frame {saved['frames']}, not the checkpoint's {frames}"
    print(f"resuming with an empty replay buffer ({reason}); it refills before learning resumes",
          file=sys.stderr)  # fmt: skip
