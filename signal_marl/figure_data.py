"""The numbers the evaluation figures draw, read from an evaluation folder (`load_plot_data`) and
computed from it, without matplotlib: periods on the clock, each agent's queue series, the queue
histograms and moving averages, the max-out countdowns' shared range.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from signal_marl.errors import ConfigurationError
from signal_marl.registry import PAPER_PERIODS
from signal_marl.results import (
    GREEN_FIELDS,
    QUEUE_SECONDS_FIELDS,
    STEP_FIELDS,
    SUMMARY_FIELDS,
    Table,
    read_columns,
)

GRID_S = 5.0
"""Spacing of the uniform grid queue series are resampled onto before the moving average."""
WINDOW = 100
"""Moving-average window, in grid samples."""
SUMMARY_COLUMNS = SUMMARY_FIELDS[:4]
"""The columns of ``summary.csv`` the figures read (of `SUMMARY_FIELDS`)."""
STEPS_COLUMNS = STEP_FIELDS[:6]
"""The columns of ``steps.csv`` the figures read, with every ``queue_<GROUP>`` column."""
GREENS_COUNTDOWN = GREEN_FIELDS[-1]
GREENS_COLUMNS = tuple(name for name in GREEN_FIELDS if name not in ("phase", GREENS_COUNTDOWN))
"""The columns of ``greens.csv`` the figures read, with `GREENS_COUNTDOWN`."""
QUEUE_SECONDS_COLUMNS = QUEUE_SECONDS_FIELDS
QUEUE_SHOWN = 0.995
"""Share of each controller's time (per group) the queue histograms' shared x axis covers."""
COUNTDOWN_SHOWN = 0.999
"""Share of each controller's greens the max-out figures' shared countdown axis covers."""


# ----------------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------------


def seed_key(seed: str) -> tuple[int, float | str]:
    """A sort key that orders seeds by number where they are numbers."""
    try:
        return (0, int(seed))
    except ValueError:
        return (1, seed)


def ordered(values: Iterable[str]) -> list[str]:
    """``values`` without repeats, in the order first seen."""
    return list(dict.fromkeys(values))


@dataclass(frozen=True)
class Period:
    name: str
    start_clock_s: float | None  # seconds after midnight; None when the period's clock time is unknown
    nominal_s: float  # the period's length by its definition (observed length when unknown)
    length_s: float  # the time axis: the nominal length, or longer if some data lie beyond it

    @property
    def label(self) -> str:
        """The period's name with its hours, for axes and titles."""
        if self.start_clock_s is None:
            return self.name
        return f"{self.name} ({clock(0, self.start_clock_s)}-{clock(self.nominal_s, self.start_clock_s)})"


def clock(t_s: float, start_clock_s: float | None) -> str:
    """``hh:mm`` of time ``t_s`` into a period; ``+h:mm`` since its start when its clock time is unknown."""
    if start_clock_s is None:
        minutes = round(t_s / 60)
        return f"+{minutes // 60}:{minutes % 60:02d}"
    minutes = round((start_clock_s + t_s) / 60) % (24 * 60)
    return f"{minutes // 60:02d}:{minutes % 60:02d}"


def period_of(name: str, observed_end_s: float) -> Period:
    """The period called ``name`` (one of the paper's, or an hour such as ``"1700"``), its time axis at
    least ``observed_end_s`` long."""
    hours: tuple[str, ...] | None = PAPER_PERIODS.get(name)
    if hours is None and re.fullmatch(r"[0-2]\d[0-5]\d", name):
        hours = (name,)
    if hours is None:
        return Period(name, None, observed_end_s, observed_end_s)
    start = int(hours[0][:2]) * 3600 + int(hours[0][2:]) * 60
    nominal = 3600.0 * len(hours)
    return Period(name, float(start), nominal, max(nominal, observed_end_s))


def sorted_periods(periods: Iterable[Period]) -> list[Period]:
    """The periods in the order of the day."""
    periods = list(periods)
    order = {p.name: i for i, p in enumerate(periods)}
    return sorted(periods, key=lambda p: (p.start_clock_s is None, p.start_clock_s or 0.0, order[p.name]))


@dataclass
class Series:
    """One agent's steps in one (controller, period, seed), sorted by time."""

    time_s: np.ndarray
    step_s: np.ndarray
    queues: dict[str, np.ndarray]


@dataclass
class PlotData:
    controllers: list[str]
    periods: list[Period]
    groups: list[str]
    summary: Table
    steps: dict[tuple[str, str, str, str], Series]  # (controller, period, seed, agent)
    greens: Table
    queue_seconds: Table
    max_green_s: float | None
    floor_s: dict[str, list[float]]  # period -> no-signal floor per seed (empty without floor.csv)


def load_plot_data(results_dir: Path) -> PlotData:
    """Read an evaluation folder (or a ``reproduce`` folder's ``evaluation/``) for the figures."""
    if not results_dir.is_dir():
        raise ConfigurationError(f"results folder {results_dir} does not exist (or is not a folder)")
    if not (results_dir / "summary.csv").exists() and (results_dir / "evaluation" / "summary.csv").is_file():
        raise ConfigurationError(
            f"{results_dir} holds a report, whose results are in {results_dir / 'evaluation'}: "
            f"plot that folder (its figures: --out {results_dir / 'figures'})"
        )
    summary = read_columns(results_dir / "summary.csv", SUMMARY_COLUMNS)
    steps_path = results_dir / "steps.csv"
    steps = read_columns(
        steps_path, STEPS_COLUMNS, lambda name: name.startswith("queue_") and name != "queue_veh"
    )
    queue_groups = [name[len("queue_") :] for name in steps.columns if name.startswith("queue_")]
    if not queue_groups:
        raise ConfigurationError(
            f"{steps_path} has no per-group queue column: expected queue_<GROUP> columns (e.g. queue_WE)"
        )
    summary.numbers("mean_delay_s")  # fail on a bad value before drawing anything
    greens = read_columns(results_dir / "greens.csv", (*GREENS_COLUMNS, GREENS_COUNTDOWN))
    if not (results_dir / "queue_seconds.csv").is_file():
        raise ConfigurationError(
            f"missing results file {results_dir / 'queue_seconds.csv'}: the queue histograms count every "
            "simulated second, which evaluations before it did not record; run the evaluation again"
        )
    queue_seconds = read_columns(results_dir / "queue_seconds.csv", QUEUE_SECONDS_COLUMNS)
    queue_seconds.numbers("queue_veh"), queue_seconds.numbers("seconds")  # fail on a bad value first
    groups = ordered([*queue_groups, *greens.text("group"), *queue_seconds.text("group")])

    series: dict[tuple[str, str, str, str], Series] = {}
    time_s, step_s = steps.numbers("time_s"), steps.numbers("step_s")
    queues = {g: steps.numbers(f"queue_{g}") for g in queue_groups}
    keys = list(zip(*(steps.text(c) for c in ("controller", "period", "seed", "agent")), strict=True))
    rows: dict[tuple[str, str, str, str], list[int]] = {}
    for row, key in enumerate(keys):
        rows.setdefault(key, []).append(row)
    for key, index in rows.items():
        index = np.array(index)[np.argsort(time_s[index], kind="stable")]
        series[key] = Series(time_s[index], step_s[index], {g: q[index] for g, q in queues.items()})

    ends: dict[str, float] = {}
    for (_, period, _, _), s in series.items():
        ends[period] = max(ends.get(period, 0.0), float(s.time_s.max()))
    for period, end in zip(greens.text("period"), greens.numbers("end_s"), strict=True):
        ends[period] = max(ends.get(period, 0.0), float(end))
    period_names = ordered([*summary.text("period"), *(k[1] for k in series), *greens.text("period")])
    periods = sorted_periods(period_of(name, ends.get(name, 0.0)) for name in period_names)
    controllers = ordered([*summary.text("controller"), *(k[0] for k in series), *greens.text("controller")])

    implied = greens.numbers("green_s") + greens.numbers(GREENS_COUNTDOWN)
    max_green = float(np.median(implied)) if np.allclose(implied, np.median(implied), atol=0.05) else None
    floor_s: dict[str, list[float]] = {}
    if (results_dir / "floor.csv").is_file():
        floor = read_columns(results_dir / "floor.csv", ("period", "floor_delay_s"))
        for period, value in zip(floor.text("period"), floor.numbers("floor_delay_s"), strict=True):
            floor_s.setdefault(period, []).append(float(value))
    return PlotData(controllers, periods, groups, summary, series, greens, queue_seconds, max_green, floor_s)


# ----------------------------------------------------------------------------------------------------
# Computation (pure; the CSVs beside the figures hold exactly these numbers)
# ----------------------------------------------------------------------------------------------------


def resample(
    time_s: np.ndarray, step_s: np.ndarray, values: np.ndarray, grid_s: float = GRID_S
) -> tuple[np.ndarray, np.ndarray]:
    """Values on the multiples of ``grid_s`` that the steps cover, each taken from the step covering
    that time (a step ending at ``t`` with length ``d`` covers ``(t - d, t]``)."""
    first = math.floor((time_s[0] - step_s[0]) / grid_s + 1e-9) + 1
    last = math.floor(time_s[-1] / grid_s + 1e-9)
    grid = grid_s * np.arange(first, last + 1)
    return grid, values[np.searchsorted(time_s, grid - 1e-9, side="left")]


def moving_average(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Trailing mean of the last ``window`` samples; NaN until ``window`` samples exist (as pandas'
    ``rolling(window).mean()``)."""
    out = np.full(len(values), np.nan)
    if len(values) >= window:
        cumulative = np.concatenate(([0.0], np.cumsum(values, dtype=float)))
        out[window - 1 :] = (cumulative[window:] - cumulative[:-window]) / window
    return out


def smallest_seed(seeds: Iterable[str]) -> str | None:
    """The smallest of ``seeds`` (by `seed_key`), or ``None`` for none."""
    seeds = list(seeds)
    return min(seeds, key=seed_key) if seeds else None


QueueHistogram = tuple[dict[str, dict[int, float]], int, list[str]]
"""Seconds at each queue length per group, the number of agents and the seeds (`queue_histogram`)."""


def queue_histogram(results: PlotData, controller: str) -> QueueHistogram:
    """Seconds spent at each queue length per group, pooled over periods, seeds and agents."""
    table = results.queue_seconds
    seconds: dict[str, dict[int, float]] = {}
    seeds: list[str] = []
    agents: set[str] = set()
    queues, times = table.numbers("queue_veh").astype(int).tolist(), table.numbers("seconds").tolist()
    names = (table.text(c) for c in ("controller", "seed", "agent", "group"))
    rows = zip(*names, queues, times, strict=True)
    for c, seed, agent, group, queue, time_s in rows:
        if c == controller and time_s > 0:
            seeds.append(seed)
            agents.add(agent)
            per_group = seconds.setdefault(group, {})
            per_group[queue] = per_group.get(queue, 0.0) + time_s
    return seconds, len(agents), ordered(seeds)


def queue_range(histograms: Iterable[QueueHistogram]) -> tuple[int, int]:
    """The queue histograms' (of `queue_histogram`) shared x range: from 0 to the smallest
    queue at or below which every controller spent `QUEUE_SHOWN` of its time, per group."""
    high = 1
    for seconds, _, _ in histograms:
        for per_group in seconds.values():
            values = np.array(sorted(per_group))
            covered = np.cumsum([per_group[v] for v in values]) / sum(per_group.values())
            high = max(high, int(values[np.searchsorted(covered, QUEUE_SHOWN - 1e-12)]))
    return 0, high


def queue_moving_average(
    results: PlotData, controller: str, period: str
) -> tuple[str | None, int, np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Seed, number of agents, grid, resampled queue and its moving average per group (agents averaged)."""
    seed = smallest_seed(k[2] for k in results.steps if k[0] == controller and k[1] == period)
    chosen = [s for k, s in results.steps.items() if k[:3] == (controller, period, seed)]
    if not chosen:
        return None, 0, np.empty(0), {}, {}
    resampled: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for s in chosen:
        for group, queue in s.queues.items():
            pair = resample(s.time_s, s.step_s, queue)
            if np.isfinite(queue).any() and len(pair[0]):  # else this agent has no such group
                resampled.setdefault(group, []).append(pair)
    pairs = [pair for per_group in resampled.values() for pair in per_group]
    start = max((grid[0] for grid, _ in pairs), default=0.0)
    stop = min((grid[-1] for grid, _ in pairs), default=-1.0)
    grid = GRID_S * np.arange(round(start / GRID_S), round(stop / GRID_S) + 1)  # times every agent covers

    def common(pair: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        first = round((start - pair[0][0]) / GRID_S)
        return pair[1][first : first + len(grid)]

    mean = {g: np.mean([common(p) for p in per_group], axis=0) for g, per_group in resampled.items()}
    return seed, len(chosen), grid, mean, {g: moving_average(v) for g, v in mean.items()}


def countdown_range(results: PlotData) -> tuple[float, float]:
    """The countdowns the max-out figures show: from the lowest one above which every controller has
    `COUNTDOWN_SHOWN` of its greens (a rare green far past max green, as one resting with no
    call, would squash every figure) to the highest, and 0 in any case."""
    values = results.greens.numbers(GREENS_COUNTDOWN)
    controllers = np.array(results.greens.text("controller"))
    known = np.isfinite(values)
    lows = [
        float(np.quantile(values[known & (controllers == c)], 1 - COUNTDOWN_SHOWN, method="lower"))
        for c in set(controllers[known].tolist())
    ]
    return min([0.0, *lows]), max([0.0, *values[known].tolist()])


def below_text(countdowns: np.ndarray, low: float) -> str:
    """How many of ``countdowns`` lie below the axis, and the lowest ("" when none)."""
    below = countdowns[countdowns < low]
    if not len(below):
        return ""
    greens = f"{len(below)} green{'s' if len(below) > 1 else ''}"
    return f"{greens} below {low:.3g} s not shown, the lowest {below.min():g} s"
