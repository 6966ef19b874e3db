"""The training's log: one row per episode in ``training.csv`` (and TensorBoard's when installed),
from the episode statistics of the collected batches."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase

from signal_marl.cache import atomic_write_text
from signal_marl.torchrl_env import GROUP

LOG_FIELDS = ["episode", "frames", "updates", "return", "mean_queue_veh", "mean_delay_ratio", "epsilon",
              "loss", "validation_delay_s", "wall_s"]  # fmt: skip
"""The columns of ``training.csv``."""


class TrainingLog:
    """``OUT/training.csv`` and ``OUT/tensorboard``. A run resumed after ``resumed_from`` episodes
    drops the rows and purges the TensorBoard logs of the episodes after those (written past its
    checkpoint, before a hard kill): the resumed run redoes them."""

    def __init__(self, out: Path, resumed_from: int | None = None) -> None:
        self.path = Path(out) / "training.csv"
        if resumed_from is None or not self.path.exists():
            with open(self.path, "w", newline="") as handle:
                csv.writer(handle).writerow(LOG_FIELDS)
        else:
            _trim_log(self.path, resumed_from)
        self.board = _tensorboard(Path(out), resumed_from)

    def write(self, row: dict[str, Any]) -> None:
        """Append the row of one episode (`LOG_FIELDS`)."""
        with open(self.path, "a", newline="") as handle:
            csv.writer(handle).writerow([row[field] for field in LOG_FIELDS])
        if self.board is not None:
            for name in LOG_FIELDS[3:9]:
                if not math.isnan(row[name]):
                    self.board.add_scalar(name, row[name], row["episode"])

    def close(self) -> None:
        """Write TensorBoard's last events now, not at the writer's next flush."""
        if self.board is not None:
            self.board.close()


class EpisodeTracker:
    """``tracker(batch)``: the statistics of the episodes a collected batch ends (`episode_stats`),
    following every trajectory under way across batches."""

    def __init__(self, reward_scale: float) -> None:
        self.reward_scale = reward_scale
        self.under_way: dict[int, dict] = {}

    def __call__(self, batch: TensorDictBase) -> list[dict]:
        return episode_stats(batch, self.under_way, self.reward_scale)


def _trim_log(log_path: Path, episodes: int) -> None:
    """Keep the header and the rows of the first ``episodes`` episodes of ``training.csv``."""
    with open(log_path, newline="") as handle:
        header, *rows = list(csv.reader(handle))
    kept = [row for row in rows if row and int(row[0]) <= episodes]
    if len(kept) < len(rows):
        text = io.StringIO(newline="")
        csv.writer(text).writerows([header, *kept])
        atomic_write_text(log_path, text.getvalue())


def episode_stats(batch, running: dict[int, dict], reward_scale: float) -> list[dict]:
    """Accumulate each trajectory's per-step rewards and terms (the collector's workers take turns in
    the batches, so trajectories interleave); return the stats of every episode that ended. A step's
    queue and delay ratio are the mean over the agents whose readings it brought: those that were
    due, or all at the episode's end (the others' terms are 0 until their next decision)."""
    rewards = batch["next", GROUP, "reward"].sum((-1, -2)).tolist()
    read = (batch["next", GROUP, "due"] > 0) | batch["next", GROUP, "done"]
    readers = read.sum((-1, -2)).clamp(min=1)
    queues = ((batch["next", GROUP, "queue_veh"] * read).sum((-1, -2)) / readers).tolist()
    delays = ((batch["next", GROUP, "delay_ratio"] * read).sum((-1, -2)) / readers).tolist()
    dones = batch["next", "done"].reshape(-1).tolist()
    trajectories = batch["collector", "traj_ids"].reshape(-1).tolist()
    finished = []
    for trajectory, reward, queue, delay, done in zip(
        trajectories, rewards, queues, delays, dones, strict=True
    ):
        episode = running.setdefault(trajectory, {"return": 0.0, "queue": 0.0, "delay": 0.0, "steps": 0})
        episode["return"] += reward / reward_scale
        episode["queue"] += queue
        episode["delay"] += delay
        episode["steps"] += 1
        if done:
            steps = max(episode["steps"], 1)
            finished.append({"return": episode["return"], "queue": episode["queue"] / steps,
                             "delay": episode["delay"] / steps})  # fmt: skip
            del running[trajectory]
    return finished


def _tensorboard(out: Path, resumed_from: int | None):
    """A TensorBoard writer into ``OUT/tensorboard`` (``None`` without TensorBoard). A run resumed
    after ``resumed_from`` episodes purges its own logs of the episodes after those (written past its
    checkpoint, before a hard kill), as its ``training.csv`` is trimmed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    purge = None if resumed_from is None else resumed_from + 1
    return SummaryWriter(str(out / "tensorboard"), purge_step=purge)
