"""The log's episode statistics and the training curve."""

from __future__ import annotations

import csv
import math

import pytest
import torch
from tensordict import TensorDict

from signal_marl import training
from signal_marl.torchrl_env import GROUP
from signal_marl.training import logger


def test_episode_stats_follow_each_trajectory_and_average_the_agents_that_read():
    """Two workers' steps interleave in a batch; a step's queue is the mean over the agents due."""
    # steps: trajectory, reward per agent, due per agent, queue per agent, episode done
    steps = [
        (0, (-1.0, -2.0), (1, 1), (4.0, 2.0), False),
        (1, (-10.0, 0.0), (1, 0), (6.0, 0.0), False),
        (0, (-3.0, 0.0), (1, 0), (8.0, 2.0), True),  # the end: every agent's readings count
        (1, (-20.0, -5.0), (0, 0), (2.0, 4.0), True),
    ]
    n = len(steps)
    done = torch.tensor([d for *_, d in steps]).reshape(n, 1)
    batch = TensorDict(
        {"collector": {"traj_ids": torch.tensor([t for t, *_ in steps])},
         "next": {"done": done, GROUP: {
             "reward": torch.tensor([r for _, r, *_ in steps]).reshape(n, 2, 1),
             "due": torch.tensor([d for _, _, d, *_ in steps], dtype=torch.float32).reshape(n, 2, 1),
             "queue_veh": torch.tensor([q for *_, q, _ in steps]).reshape(n, 2, 1),
             "delay_ratio": torch.ones(n, 2, 1),
             "done": done.reshape(n, 1, 1).expand(n, 2, 1)}}},
        batch_size=[n],
    )  # fmt: skip
    running: dict = {}
    finished = logger.episode_stats(batch, running, reward_scale=0.5)
    # trajectory 0: return (-3 - 3) / 0.5 = -12; queues (4 + 2) / 2 = 3 and (8 + 2) / 2 = 5 -> 4
    # trajectory 1: return (-10 - 25) / 0.5 = -70; queues 6 and (2 + 4) / 2 = 3 -> 4.5
    assert finished == [
        {"return": -12.0, "queue": 4.0, "delay": 1.0},
        {"return": -70.0, "queue": 4.5, "delay": 1.0},
    ]
    assert running == {}


def test_training_curve_reads_good_validations_beside_a_collapse(tmp_path, monkeypatch):
    import matplotlib.figure

    fields = ["episode", "frames", "updates", "return", "mean_queue_veh", "mean_delay_ratio", "epsilon",
              "loss", "validation_delay_s", "wall_s"]  # fmt: skip
    validations = {25: 1800.0, 50: 15.0, 75: math.inf, 100: 14.0}  # a collapse and a failed run
    with open(tmp_path / "training.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(fields)
        for episode in range(1, 101):
            writer.writerow([episode, 100 * episode, 90 * episode, -1000.0, 3.0, 1.5, 0.1, 2.0,
                             validations.get(episode, math.nan), float(episode)])  # fmt: skip
    figures = []
    save = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(
        matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: (figures.append(fig), save(fig, *a, **k))
    )
    training.plot_training_curve(tmp_path / "training.csv", tmp_path / "curve.png", "test")
    ax = figures[0].axes[2]
    low, high = ax.get_ylim()
    assert low < 14.0 < 15.0 < 1.3 * 14.0 < high < 25.0  # 14 and 15 s stay apart, not squashed by 1800 s
    lines = {line.get_label(): line.get_ydata() for line in ax.get_lines()}
    assert list(lines["greedy policy"]) == pytest.approx([1.3 * 14.0, 15.0, 1.3 * 14.0, 14.0])
    assert list(lines["> 18.2 s or failed"]) == pytest.approx([1.3 * 14.0] * 2)
    assert list(lines["kept (best.pt)"]) == [14.0]
