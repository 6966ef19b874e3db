"""The training curve: ``training_curve.png`` from ``training.csv``."""

from __future__ import annotations

import csv
from pathlib import Path

import signal_marl
from signal_marl.sumo_files import ROUTE_FILES_DEMAND
from signal_marl.training.config import DQNConfig, training_demand


def plot_training_curve(
    log_path: Path, png_path: Path, title: str, reward: str = "paper", validated_on: str = ""
) -> Path:
    """Episode return and mean queue against episodes (with a 20-episode moving average), and the
    validation delay when the run validated (collapsed policies marked at the top edge; its axis
    names ``validated_on``, the validation's seeds and periods)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    with open(log_path) as handle:
        rows = list(csv.DictReader(handle))
    episodes = np.array([int(r["episode"]) for r in rows])
    validation = np.array([float(r.get("validation_delay_s") or "nan") for r in rows])
    validated = ~np.isnan(validation)
    panels = [
        ("return", f"episode return ({reward} reward)"),
        ("mean_queue_veh", "mean detector queue (veh)"),
    ]
    fig, axes = plt.subplots(1, 2 + bool(validated.any()), figsize=(16 if validated.any() else 11, 4),
                             constrained_layout=True)  # fmt: skip
    for ax, (key, label) in zip(axes, panels, strict=False):
        values = np.array([float(r[key]) for r in rows])
        ax.plot(episodes, values, color="0.75", lw=0.8, label="per episode")
        if len(values) >= 20:
            smooth = np.convolve(values, np.ones(20) / 20, mode="valid")
            ax.plot(episodes[19:], smooth, color="C0", lw=2, label="20-episode moving average")
        ax.set_ylabel(label)
        ax.legend()
    if validated.any():
        ax = axes[2]
        best = np.nanargmin(validation)
        # The scale shows the good policies apart; a collapsed one (often 100 times the delay) or a
        # failed validation (inf) is drawn at the top edge as a triangle instead of squashing them flat.
        found = np.isfinite(validation[best])  # a run whose validations all failed keeps no best.pt
        low = validation[best] if found else 1.0
        top = 1.3 * low
        shown = np.minimum(validation[validated], top)
        ax.plot(episodes[validated], shown, "o-", color="C1", label="greedy policy")
        off = validation[validated] > top
        if off.any():
            ax.plot(episodes[validated][off], shown[off], "^", color="C3", ms=9,
                    label=f"> {top:.1f} s or failed")  # fmt: skip
        if found:
            ax.plot(episodes[best], validation[best], "*", color="C3", ms=14, label="kept (best.pt)")
        ax.set_ylim(0.97 * low, 1.15 * top)  # room for the legend above the top edge
        ax.set_ylabel(f"validation mean delay (s){', ' if validated_on else ''}{validated_on}")
        ax.legend(loc="upper center", ncols=3, fontsize="small")
    for ax in axes:
        ax.set_xlabel("training episode (1 simulated hour each)")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.savefig(png_path, dpi=130)
    plt.close(fig)
    return png_path


def draw_training_curve(config: DQNConfig, out: Path) -> Path:
    """``OUT/training_curve.png`` from ``OUT/training.csv``, titled with the preset and demand."""
    low, high = config.train_range_veh_h or signal_marl.spec(config.scenario).train_range_veh_h
    demand = {
        "train": f"random demand U({low:g}, {high:g}) veh/h per approach",
        "train-hours": "the volume table's hours, each approach scaled by U(0.75, 1.25)",
        ROUTE_FILES_DEMAND: "the scenario's own routes",
    }[training_demand(config)]
    title = f"DQN training ({config.preset} preset) on {demand}"
    seeds = sorted(config.validation_seeds)
    listed = ", ".join(map(str, seeds)) if len(seeds) <= 3 else f"{len(seeds)} from {seeds[0]} to {seeds[-1]}"
    validated_on = f"seed(s) {listed}"
    if list(config.validation_periods) != ["all"]:
        validated_on += f" of {', '.join(config.validation_periods)}"
    return plot_training_curve(
        out / "training.csv", out / "training_curve.png", title, config.reward, validated_on
    )
