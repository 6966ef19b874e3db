"""Figures of one evaluation folder: the paper's max-out, queue-histogram and moving-average figures.

`plot_results` reads the ``summary.csv``, ``steps.csv``, ``greens.csv`` and ``queue_seconds.csv``
an evaluation run wrote into one folder (one scenario, several controllers, periods and seeds) and
writes, per controller:

========================================  =====================================================
``maxout_timeline_<controller>.png``      max-out countdown of every green over the period
                                          (smallest seed), one panel per period
``maxout_histogram_<controller>.png``     histogram of the max-out countdown, 5 s bins, all seeds
``queue_histogram_<controller>.png``      queue-length histogram per direction group, one sample
                                          per simulated second, all seeds
``queue_moving_average_<controller>.png`` 100-sample moving average of the queue on a 5 s grid
========================================  =====================================================

plus ``delay_by_controller.png`` (mean delay per controller and period with 95 % Student-t intervals
over seeds, and the no-signal floor as a dashed line when the folder holds a ``floor.csv`` from
`delay_floor`). Every figure is a PNG (and a PDF or SVG too when asked,
for a paper), with a CSV of the plotted numbers with the same stem beside it. Direction groups are
read from the ``queue_<GROUP>`` columns of ``steps.csv`` and the ``group`` columns of ``greens.csv``
and ``queue_seconds.csv``. Axis ranges are shared across controllers
(histograms' x range, timelines' and moving averages' y range) so that the figures of different
controllers can be compared side by side; the queue histograms' x axis ends where every controller
has spent 99.5 % of its time, and each group's share of time beyond it is given in the legend; the
max-out figures' countdown axis ends where every controller has 99.9 % of its greens, and the greens
beyond it are counted on the figure.

matplotlib is imported when the function is called (it is an optional dependency), through its
object-oriented API only: no pyplot, no global backend switch.
"""

from __future__ import annotations

import itertools
import math
import re
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.errors import ConfigurationError
from signal_marl.figure_data import (
    GREENS_COUNTDOWN,
    GRID_S,
    WINDOW,
    Period,
    PlotData,
    QueueHistogram,
    below_text,
    clock,
    countdown_range,
    load_plot_data,
    ordered,
    queue_histogram,
    queue_moving_average,
    queue_range,
    smallest_seed,
)
from signal_marl.results import (
    Table,
    student_t_interval,
    write_csv,
)

MAXOUT_BIN_S = 5.0
"""Width of the max-out countdown histogram bins; bins are centred on multiples of it."""
DPI = 150
FIGURE_FORMATS = ("png", "pdf", "svg")
"""The formats `plot_results` writes: PNG for the screen and the report, the others for a paper."""
_VECTOR_RC = {"pdf.fonttype": 42, "svg.hashsalt": "signal_marl"}
"""TrueType fonts in PDFs (journals refuse Type 3 fonts); SVG ids that do not change from run to run."""
_NO_DATE = {".pdf": {"CreationDate": None}, ".svg": {"Date": None}}

FIGURE_CAPTIONS = {
    "maxout_timeline": "max-out countdown (50 s minus the green's extension; negative past the "
    "recommended max green, as when a green rests with no vehicle waiting on red) of every green over "
    "the period, smallest seed, one panel per period",
    "maxout_histogram": "histogram of the max-out countdown, 5 s bins, all seeds and periods",
    "queue_histogram": "histogram of the queue length per direction group, one sample per simulated "
    "second, all seeds and periods",
    "queue_moving_average": "100-sample moving average of the queue length on a 5 s grid, per period, "
    "smallest seed",
    "delay_by_controller": "mean delay per vehicle by controller and period, 95% confidence intervals "
    "over seeds (none from one seed); dashed: the no-signal floor",
}
"""What each figure shows, by file-name stem (the controller follows: ``queue_histogram_dqn``)."""


def caption(png: Path) -> str:
    """A one-line caption for a figure `plot_results` wrote (by its file name)."""
    for kind, text in FIGURE_CAPTIONS.items():
        if png.stem == kind:
            return text[0].upper() + text[1:] + "."
        if png.stem.startswith(kind + "_"):
            return f"{png.stem[len(kind) + 1 :]}: {text}."
    return png.stem


_GROUP_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
_GROUP_MARKERS = ("o", "x", "s", "+", "^", "v")
"""Hollow or open markers, one per group, so a group's greens stay visible under another's."""
_CONTROLLER_COLOURS = {
    "dqn": "tab:red", "pretimed": "tab:gray", "webster": "tab:brown", "actuated": "tab:blue",
    "sumo-actuated": "tab:green", "max-pressure": "tab:purple", "coordinated": "tab:cyan",
    "clairvoyant": "black",
}  # fmt: skip
"""Each known controller keeps its colour in every figure of every run (so figures sit side by side)."""
_OTHER_CONTROLLER_COLOURS = ("tab:orange", "tab:pink", "tab:olive")


# ----------------------------------------------------------------------------------------------------
# Drawing
# ----------------------------------------------------------------------------------------------------


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "controller"


def _figure(width_in: float, height_in: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def _time_axis(ax: Any, period: Period, longest_s: float, what: str = "time") -> None:
    """hh:mm ticks, spaced alike in every panel (at most 7 ticks on the longest period)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter

    step_min = next((m for m in (5, 10, 15, 20, 30, 60, 120, 180, 360) if longest_s / 60 / m <= 6), 720)
    ticks = np.arange(0.0, period.length_s + 1e-6, step_min * 60.0)
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda t, _: clock(t, period.start_clock_s)))
    ax.set_xlim(0.0, period.length_s)
    known = period.start_clock_s is not None
    ax.set_xlabel(f"{what} of day (hh:mm)" if known else f"{what} since period start (h:mm)")


def _no_data(ax: Any, message: str) -> None:
    ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes, color="gray")


def _colour(results: PlotData, group: str) -> str:
    return _GROUP_COLOURS[results.groups.index(group) % len(_GROUP_COLOURS)]


@dataclass(frozen=True)
class _Output:
    """Where and in which formats the figures are written: each figure in every format, and the CSV
    of its plotted numbers beside them."""

    folder: Path
    formats: tuple[str, ...] = ("png",)

    def write(
        self, fig: Any, name: str, header: Sequence[str], rows: Iterable[Sequence[object]]
    ) -> list[Path]:
        from matplotlib import rc_context

        # the name as a whole: a controller's may hold a dot (clairvoyant-...-sight-137.9m)
        paths = [self.folder / f"{name}.{kind}" for kind in self.formats]
        with rc_context(_VECTOR_RC):
            for path in paths:
                fig.savefig(path, dpi=DPI, metadata=_NO_DATE.get(path.suffix, {}))
        rows = (dict(zip(header, row, strict=True)) for row in rows)
        return [*paths, write_csv(self.folder / f"{name}.csv", header, rows, digits=None)]


def _checked_formats(formats: Sequence[str]) -> tuple[str, ...]:
    if isinstance(formats, str):
        raise ConfigurationError(
            f"formats is a sequence of format names, such as ('png', 'pdf'), got {formats!r}"
        )
    chosen = tuple(kind.strip().lower().lstrip(".") for kind in formats)
    unknown = [kind for kind in chosen if kind not in FIGURE_FORMATS]
    if unknown or not chosen:
        given = f"unknown figure format {', '.join(map(repr, unknown))}" if unknown else "no figure format"
        raise ConfigurationError(f"{given}: choose one or more of {', '.join(FIGURE_FORMATS)}")
    repeated = sorted({kind for kind in chosen if chosen.count(kind) > 1})
    if repeated:
        raise ConfigurationError(f"figure format {', '.join(repeated)} given twice")
    return chosen


def _max_green_text(results: PlotData) -> str:
    return f"{results.max_green_s:g} s" if results.max_green_s is not None else "max green"


def _countdown_limits(shown: tuple[float, float]) -> tuple[float, float]:
    """The timelines' y limits: the `countdown_range` ``shown``, padded."""
    lo, hi = shown
    pad = max(2.0, 0.05 * (hi - lo))
    return lo - pad, hi + pad


def _period_widths(results: PlotData) -> list[float]:
    """Panel widths proportional to period length, none narrower than half the longest."""
    longest = max(p.length_s for p in results.periods)
    return [max(p.length_s, longest / 2) for p in results.periods]


def _maxout_timeline(
    results: PlotData, controller: str, out: _Output, shown: tuple[float, float]
) -> list[Path]:
    g = results.greens
    cols = {name: g.text(name) for name in ("controller", "period", "seed", "agent", "group")}
    nums = {name: g.numbers(name) for name in ("start_s", "end_s", "green_s", GREENS_COUNTDOWN)}
    mine = [i for i in range(g.lines) if cols["controller"][i] == controller]
    n_panels = len(results.periods)
    fig = _figure(4.0 + 3.2 * n_panels, 4.4)
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False, width_ratios=_period_widths(results))[0]
    rows: list[list[object]] = []
    seeds: list[str] = []
    limits = _countdown_limits(shown)
    for ax, period in zip(axes, results.periods, strict=True):
        in_period = [i for i in mine if cols["period"][i] == period.name]
        seed = smallest_seed(cols["seed"][i] for i in in_period)
        chosen = [i for i in in_period if cols["seed"][i] == seed]
        ax.axhline(
            0.0,
            color="black",
            linestyle="--",
            linewidth=1.0,
            label=f"0 = recommended max green ({_max_green_text(results)}); below 0 = green longer than it",
        )
        for group in results.groups:
            index = [i for i in chosen if cols["group"][i] == group]
            if not index:
                continue
            index.sort(key=lambda i: nums["start_s"][i])
            x = nums["start_s"][index]
            y = nums[GREENS_COUNTDOWN][index]
            for agent in dict.fromkeys(cols["agent"][i] for i in index):  # one line per signal
                own = [k for k, i in enumerate(index) if cols["agent"][i] == agent]
                ax.plot(x[own], y[own], color=_colour(results, group), linewidth=0.6, alpha=0.5)
            marker = _GROUP_MARKERS[results.groups.index(group) % len(_GROUP_MARKERS)]
            ax.plot(x, y, marker, color=_colour(results, group), markersize=3.5, markerfacecolor="none",
                    label=f"{group} green")  # fmt: skip
            for i in index:
                rows.append(
                    [
                        period.name, cols["seed"][i], cols["agent"][i], group, float(nums["start_s"][i]),
                        float(nums["end_s"][i]), clock(float(nums["start_s"][i]), period.start_clock_s),
                        float(nums["green_s"][i]), float(nums[GREENS_COUNTDOWN][i]),
                    ]
                )  # fmt: skip
        if seed is None:
            _no_data(ax, "no greens recorded")
        else:
            seeds.append(seed)
            below = below_text(nums[GREENS_COUNTDOWN][chosen], limits[0])
            if below:
                ax.text(0.01, 0.02, below, transform=ax.transAxes, fontsize=8, color="gray")
        ax.set_title(f"{period.label}" + (f", seed {seed}" if seed is not None else ""), fontsize=10)
        _time_axis(ax, period, max(p.nominal_s for p in results.periods), "green start time")
        ax.grid(alpha=0.3)
        ax.set_ylim(*limits)
    axes[0].set_ylabel(f"max-out countdown (s) = {_max_green_text(results)} - green")
    handles, labels = _legend_entries(axes)
    _fitted_legend(fig, handles, labels, fontsize=9)
    n_agents = len(set(cols["agent"][i] for i in mine))
    signals = f", {n_agents} signals: one line each" if n_agents > 1 else ""
    fig.suptitle(f"{controller}: max-out countdown of each green ({_seed_note(seeds)}{signals})", fontsize=11)
    name = f"maxout_timeline_{_safe(controller)}"
    header = (
        "period",
        "seed",
        "agent",
        "group",
        "start_s",
        "end_s",
        "start_clock",
        "green_s",
        GREENS_COUNTDOWN,
    )
    return out.write(fig, name, header, rows)


def _seed_note(seeds: Sequence[str]) -> str:
    if not seeds:
        return "no data"
    return f"seed {seeds[0]} only" if len(set(seeds)) == 1 else "smallest seed of each period only"


def _fitted_legend(fig: Any, handles: list[Any], labels: list[str], **options: Any) -> None:
    """A legend below the panels in as many columns as the figure's width holds (one row if it can)."""
    for ncols in range(len(labels), 0, -1):
        legend = fig.legend(handles, labels, loc="outside lower center", ncols=ncols, **options)
        fig.draw_without_rendering()
        if ncols == 1 or legend.get_window_extent().width <= fig.bbox.width:
            return
        legend.remove()


def _periods_drawn(results: PlotData, controller: str, table: Table) -> str:
    """The periods of ``table``'s rows of ``controller``, for a title: their labels, or "all periods"
    when they are every one of several."""
    mine = {p for c, p in zip(table.text("controller"), table.text("period"), strict=True) if c == controller}
    drawn = [p for p in results.periods if p.name in mine]
    if len(drawn) > 1 and len(drawn) == len(results.periods):
        return f"all periods ({', '.join(p.name for p in drawn)})"
    return ", ".join(p.label for p in drawn) or "no period"


def _legend_entries(axes: Iterable[Any]) -> tuple[list[Any], list[str]]:
    entries: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    return list(entries.values()), list(entries)


def _maxout_bins(shown: tuple[float, float]) -> np.ndarray:
    """Bin edges over the `countdown_range` ``shown``."""
    lo, hi = shown
    half = MAXOUT_BIN_S / 2
    k_lo = math.floor((lo + half) / MAXOUT_BIN_S)
    k_hi = math.floor((hi + half) / MAXOUT_BIN_S)
    return MAXOUT_BIN_S * np.arange(k_lo, k_hi + 2) - half


def _maxout_histogram(
    results: PlotData, controller: str, out: _Output, shown: tuple[float, float]
) -> list[Path]:
    g = results.greens
    edges = _maxout_bins(shown)
    centres = (edges[:-1] + edges[1:]) / 2
    is_mine = np.array([c == controller for c in g.text("controller")])
    group_of = np.array(g.text("group"))
    countdown = g.numbers(GREENS_COUNTDOWN)
    seeds = ordered(s for s, m in zip(g.text("seed"), is_mine, strict=True) if m)
    fig = _figure(7.5, 4.6)
    ax = fig.subplots()
    present = [grp for grp in results.groups if np.any(is_mine & (group_of == grp))]
    width = 0.8 * MAXOUT_BIN_S / max(1, len(present))
    rows: list[list[object]] = []
    for j, group in enumerate(present):
        of_group = countdown[is_mine & (group_of == group)]
        counts, _ = np.histogram(of_group, bins=edges)
        offset = (j - (len(present) - 1) / 2) * width
        below = below_text(of_group, float(edges[0]))
        label = f"{group} greens" + (f"; {below}" if below else "")
        ax.bar(centres + offset, counts, width=width, color=_colour(results, group), label=label)
        total = int(np.isfinite(of_group).sum())
        rows += [
            [group, float(lo), float(hi), float(c), int(n), float(n / total)]
            for lo, hi, c, n in zip(edges[:-1], edges[1:], centres, counts, strict=True)
        ]
    if not present:
        _no_data(ax, "no greens recorded")
    ax.axvline(
        0.0,
        color="black",
        linestyle="--",
        linewidth=1.0,
        label=f"0 = recommended max green ({_max_green_text(results)})",
    )
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel(
        f"max-out countdown (s) = {_max_green_text(results)} - green; {MAXOUT_BIN_S:g} s bins "
        "(negative = longer than the recommended max)"
    )
    ax.set_ylabel("number of greens")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=9)
    ax.set_title(
        f"{controller}: max-out countdown histogram\n"
        f"{_periods_drawn(results, controller, g)}, {len(seeds)} seed{'s' if len(seeds) != 1 else ''}, "
        f"{int(is_mine.sum())} greens",
        fontsize=11,
    )
    name = f"maxout_histogram_{_safe(controller)}"
    header = ("group", "bin_low_s", "bin_high_s", "bin_centre_s", "greens", "share_of_group_greens")
    return out.write(fig, name, header, rows)


def _queue_histogram_figure(
    results: PlotData,
    controller: str,
    out: _Output,
    x_range: tuple[int, int],
    histogram: QueueHistogram,
) -> list[Path]:
    seconds, n_agents, seeds = histogram
    lo, hi = x_range
    values = np.arange(lo, hi + 1)
    fig = _figure(7.5, 4.6)
    ax = fig.subplots()
    present = [grp for grp in results.groups if grp in seconds]
    width = 0.8 / max(1, len(present))
    rows: list[list[object]] = []
    for j, group in enumerate(present):
        observed = np.array(sorted(seconds[group]))
        time_s = np.array([seconds[group][v] for v in observed])
        total = time_s.sum()
        mean = float(np.dot(observed, time_s) / total)
        beyond = time_s[observed > hi].sum() / total
        shown = np.array([seconds[group].get(int(v), 0.0) for v in values]) / total
        colour = _colour(results, group)
        offset = (j - (len(present) - 1) / 2) * width
        share = f"{beyond:.1%}" if beyond >= 0.0005 else "<0.1%"
        label = f"{group} (mean {mean:.1f} veh" + (f"; {share} of the time above {hi}" if beyond else "")
        ax.bar(values + offset, 100 * shown, width=width, color=colour, label=label + ")")
        ax.axvline(mean, color=colour, linestyle="--", linewidth=1.2, zorder=3)
        every = sorted({*values.tolist(), *observed.tolist()})
        rows += [[group, v, seconds[group].get(v, 0.0), seconds[group].get(v, 0.0) / total] for v in every]
    if not present:
        _no_data(ax, "no queue recorded")
    ax.set_xlim(lo - 0.5, hi + 0.5)
    ax.set_xlabel("queue length (veh), 1-vehicle bins; dashed lines = means")
    ax.set_ylabel("share of simulated time (%)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(title="direction group", fontsize=9, title_fontsize=9)
    pooled = f", {n_agents} intersections pooled" if n_agents > 1 else ""
    ax.set_title(
        f"{controller}: queue length per direction group, every simulated second\n"
        f"{_periods_drawn(results, controller, results.queue_seconds)}, {len(seeds)} "
        f"seed{'s' if len(seeds) != 1 else ''}{pooled}",
        fontsize=11,
    )
    name = f"queue_histogram_{_safe(controller)}"
    header = ("group", "queue_veh", "time_s", "share_of_time")
    return out.write(fig, name, header, rows)


def _queue_moving_average_figure(
    results: PlotData, controller: str, out: _Output, y_max: float, computed: dict[str, tuple]
) -> list[Path]:
    n_panels = len(results.periods)
    fig = _figure(4.0 + 3.2 * n_panels, 4.4)
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False, width_ratios=_period_widths(results))[0]
    rows: list[list[object]] = []
    agents_seen = 0
    seeds: list[str] = []
    for ax, period in zip(axes, results.periods, strict=True):
        seed, n_agents, grid, resampled, averaged = computed[period.name]
        agents_seen = max(agents_seen, n_agents)
        seeds += [seed] if seed is not None else []
        for group in results.groups:
            if group not in averaged:
                continue
            ax.plot(grid, averaged[group], color=_colour(results, group), linewidth=1.5, label=group)
            rows += [
                [
                    period.name,
                    seed,
                    group,
                    float(t),
                    clock(float(t), period.start_clock_s),
                    float(q),
                    float(m),
                ]
                for t, q, m in zip(grid, resampled[group], averaged[group], strict=True)
            ]
        if seed is None:
            _no_data(ax, "no steps recorded")
        elif len(grid) < WINDOW:
            _no_data(ax, f"fewer than {WINDOW} samples")
        ax.set_title(f"{period.label}" + (f", seed {seed}" if seed is not None else ""), fontsize=10)
        _time_axis(ax, period, max(p.nominal_s for p in results.periods))
        ax.grid(alpha=0.3)
        ax.set_ylim(0.0, y_max)
    axes[0].set_ylabel(
        f"queue length (veh),\n{WINDOW}-sample ({WINDOW * GRID_S:g} s) moving average", fontsize=9
    )
    handles, labels = _legend_entries(axes)
    fig.legend(
        handles, labels, loc="outside lower center", ncols=len(labels), title="direction group", fontsize=9
    )
    per = f", mean over {agents_seen} intersections" if agents_seen > 1 else ""
    fig.suptitle(
        f"{controller}: queue length per direction group over the period ({_seed_note(seeds)}{per})\n"
        f"resampled to a {GRID_S:g} s grid, then a trailing {WINDOW}-sample moving average",
        fontsize=11,
    )
    name = f"queue_moving_average_{_safe(controller)}"
    header = ("period", "seed", "group", "time_s", "clock", "queue_veh", "moving_average_veh")
    return out.write(fig, name, header, rows)


def _delay_figure(results: PlotData, out: _Output) -> list[Path]:
    s = results.summary
    delay = s.numbers("mean_delay_s")
    values: dict[tuple[str, str], list[float]] = {}
    for c, p, d in zip(s.text("controller"), s.text("period"), delay.tolist(), strict=True):
        values.setdefault((c, p), [])
        if math.isfinite(d):
            values[(c, p)].append(d)
    periods = [p for p in results.periods if any(k[1] == p.name for k in values)]
    controllers = [c for c in results.controllers if any(k[0] == c for k in values)]
    rows: list[list[object]] = []
    fig = _figure(max(6.5, 1.6 + 0.55 * len(periods) * len(controllers) + 1.8), 4.8)
    ax = fig.subplots()
    width = 0.8 / max(1, len(controllers))
    x = np.arange(len(periods))
    seed_counts = {len(v) for v in values.values() if v}
    lowest, highest = 0.0, 1.0
    others = itertools.cycle(_OTHER_CONTROLLER_COLOURS)
    for j, controller in enumerate(controllers):
        means, halves, counts = [], [], []
        for period in periods:
            ci = student_t_interval(values.get((controller, period.name), []))
            counts.append(ci.count)
            means.append(ci.mean)
            halves.append(ci.half_width)
            rows.append([period.name, controller, ci.count, ci.mean, ci.std, ci.t, ci.half_width,
                         ci.mean - ci.half_width, ci.mean + ci.half_width])  # fmt: skip
        colour = _CONTROLLER_COLOURS.get(controller) or next(others)
        xs = x + (j - (len(controllers) - 1) / 2) * width
        ax.bar(xs, means, width=width, color=colour, label=controller)
        errors = np.nan_to_num(np.array(halves), nan=0.0)
        has_ci = np.isfinite(np.array(halves))
        if has_ci.any():
            ax.errorbar(
                xs[has_ci],
                np.array(means)[has_ci],
                yerr=errors[has_ci],
                fmt="none",
                ecolor="black",
                capsize=4,
                linewidth=1.0,
            )
        lowest = min(lowest, float(np.nanmin(np.array(means) - errors, initial=0.0)))
        highest = max(highest, float(np.nanmax(np.array(means) + errors, initial=0.0)))
        if len(seed_counts) > 1:  # say how many seeds each bar averages when they differ
            for xi, m, e, n in zip(xs, means, errors, counts, strict=True):
                if n:
                    ax.annotate(
                        f"n={n}",
                        (xi, m + e),
                        xytext=(0, 4),
                        textcoords="offset points",
                        ha="center",
                        fontsize=8,
                    )
    floor_label = "no-signal floor (no vehicle meets a red)"
    for xi, period in zip(x, periods, strict=True):
        floors = results.floor_s.get(period.name)
        if floors:
            floor = statistics.fmean(floors)
            ax.hlines(floor, xi - 0.45, xi + 0.45, colors="black", linestyles="--", linewidth=1.2,
                      label=floor_label)  # fmt: skip
            floor_label = None
            rows.append([period.name, "no-signal floor", len(floors), floor] + [""] * 5)
    ax.set_xticks(x, [p.label.replace(" (", "\n(") for p in periods])
    ax.set_xlabel("evaluation period")
    ax.set_ylabel("mean delay per vehicle (s)")
    ax.set_ylim(1.05 * lowest, 1.1 * highest)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.grid(axis="y", alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), title="controller", loc="outside right center", fontsize=9)
    if len(seed_counts) <= 1:
        n = max(seed_counts, default=0)
        n_text = f"{n} seed" + ("s" if n != 1 else "")
    else:
        n_text = f"{min(seed_counts)}-{max(seed_counts)} seeds (n on each bar)"
    whiskers = "whiskers = 95% confidence interval of the mean (Student t over seeds)"
    if max(seed_counts, default=0) < 2:
        whiskers = "no whiskers: one seed gives no confidence interval"
    fig.suptitle(  # over the whole figure, above the legend: a one-period plot is narrow
        f"Mean delay per controller and period over {n_text}\n{whiskers}", fontsize=11
    )
    name = "delay_by_controller"
    header = (
        "period", "controller", "seeds", "mean_delay_s", "std_delay_s", "t_975", "ci95_half_width_s",
        "ci95_low_s", "ci95_high_s",
    )  # fmt: skip
    return out.write(fig, name, header, rows)


def plot_results(
    results_dir: Path, out_dir: Path | None = None, formats: Sequence[str] = ("png",)
) -> list[Path]:
    """Draw the evaluation figures of ``results_dir`` into ``out_dir`` (default ``results_dir/figures``).

    Reads ``summary.csv``, ``steps.csv``, ``greens.csv`` and ``queue_seconds.csv``; writes each figure
    in every one of ``formats`` (`FIGURE_FORMATS`: PNG, and PDF or SVG for a paper, the PDF's
    fonts embedded as TrueType, neither with a creation date, so that the same results give the same
    files) plus a CSV of the plotted numbers with the same stem, and returns the written paths (each
    figure's files in the order of ``formats``, then its CSV).
    Raises `ConfigurationError` for an unknown or repeated format, a missing
    folder or file, a missing column, a non-numeric value or a file without rows.
    """
    chosen = _checked_formats(formats)
    results_dir = Path(results_dir)
    results = load_plot_data(results_dir)
    out = _Output(results_dir / "figures" if out_dir is None else Path(out_dir), chosen)
    out.folder.mkdir(parents=True, exist_ok=True)

    histograms = {c: queue_histogram(results, c) for c in results.controllers}
    queues_shown = queue_range(histograms.values())
    countdowns = countdown_range(results)
    averages = {
        c: {p.name: queue_moving_average(results, c, p.name) for p in results.periods}
        for c in results.controllers
    }
    peak = [
        float(np.nanmax(m))
        for per in averages.values()
        for a in per.values()
        for m in a[4].values()
        if np.isfinite(m).any()
    ]
    y_max = max(1.0, 1.08 * max(peak)) if peak else 1.0

    written: list[Path] = []
    for controller in results.controllers:
        written += _maxout_timeline(results, controller, out, countdowns)
        written += _maxout_histogram(results, controller, out, countdowns)
        written += _queue_histogram_figure(results, controller, out, queues_shown, histograms[controller])
        written += _queue_moving_average_figure(results, controller, out, y_max, averages[controller])
    written += _delay_figure(results, out)
    return written
