"""Diagrams of an evaluation folder beside the paper's figures (`signal_marl.figures`), drawn by
``signal-marl plot``:

=============================================  ===================================================
``queue_moving_average_by_controller.png``     every controller's queue moving average on one set
                                               of axes, one panel per period
``delay_over_time_by_controller.png``          mean delay of the vehicles departing in each 15 min,
                                               every controller on one set of axes (vehicles.csv)
``signal_timing_<controller>.png``             the greens of every signal over a 15-minute window
                                               of each period (greens.csv), one row per signal
``network.png``                                the network with its signals and detectors
``time_space_<controller>.png``                on a corridor (a route through two signals or more),
                                               every vehicle's trajectory and the signals' colours
=============================================  ===================================================

The last two start SUMO on the scenario named in ``evaluation.json``. The evaluation records no
trajectories (its files stay as they are); the time-space diagram re-simulates the window of the
smallest seed of the first period, which takes about a second per controller on ``arterial-3-v0``,
and checks that the greens it re-simulates are the ones in ``greens.csv`` (it says so on the figure
when they are not). A trained policy is re-simulated from its ``checkpoint``; ``clairvoyant``
controllers are not re-simulated (they plan by simulating, as slowly as their evaluation).
"""

from __future__ import annotations

import csv
import itertools
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.errors import ConfigurationError
from signal_marl.figure_data import Period, PlotData, load_plot_data, queue_moving_average, smallest_seed
from signal_marl.figures import (  # the figures' shared reading and drawing helpers
    _CONTROLLER_COLOURS,
    _GROUP_COLOURS,
    _OTHER_CONTROLLER_COLOURS,
    DPI,
    _checked_formats,
    _figure,
    _fitted_legend,
    _no_data,
    _Output,
    _safe,
    _time_axis,
)
from signal_marl.registry import Scenario, spec
from signal_marl.rendering import SIGNAL_COLOURS, NetworkGeometry, draw_network, unit_rgb
from signal_marl.signals import Timings

_MISMATCH = "the re-simulated greens differ from greens.csv (software or controller changed since?)"
WINDOW_S = 900.0
"""The signal-timing and time-space diagrams show this long a window of the period (15 min) ..."""
WINDOW_START_S = 600.0
"""... starting this far into it (traffic has built up by then), or at its start if it is short."""
DELAY_BIN_S = 900.0
"""The delay-over-time figure averages the vehicles departing in each such bin (15 min)."""
POINT_PX = 72.0 / DPI
"""Points per pixel in the figures (line widths are in points)."""
NETWORK_ZOOM_M = 170.0
"""The network picture's close-up shows this far around the first signal (m): its detectors."""


def plot_diagrams(
    results_dir: Path,
    out_dir: Path | None = None,
    formats: Sequence[str] = ("png",),
    checkpoint: Path | str | None = None,
    say: Callable[[str], None] = lambda text: print(text, file=sys.stderr),
) -> list[Path]:
    """Draw the diagrams of ``results_dir`` (an evaluation folder) into ``out_dir`` (default
    ``results_dir/figures``), each in every one of ``formats`` with a CSV of its numbers beside it;
    returns the written paths. What cannot be drawn (no ``vehicles.csv``, no corridor, a trained
    policy without its ``checkpoint``) is left out, and ``say`` tells why."""
    chosen = _checked_formats(formats)
    results_dir = Path(results_dir)
    results = load_plot_data(results_dir)
    out = _Output(results_dir / "figures" if out_dir is None else Path(out_dir), chosen)
    out.folder.mkdir(parents=True, exist_ok=True)
    scenario = _scenario(results_dir)
    timings = scenario.timings if scenario is not None else Timings()
    window = _window(results.periods[0])
    written = _queue_overlay(results, out)
    if (results_dir / "vehicles.csv").is_file():
        written += _delay_over_time(results, _read_vehicles(results_dir / "vehicles.csv"), out)
    else:
        say(f"delay_over_time_by_controller: not drawn: {results_dir} holds no vehicles.csv")
    for controller in results.controllers:
        written += _signal_timing(results, controller, timings, out)
    if scenario is None:
        say(f"network, time_space: not drawn: {results_dir} holds no evaluation.json naming its scenario")
        return written
    geometry, corridors = _network(scenario)
    written += _network_figure(scenario, geometry, out)
    if not corridors:
        say(f"time_space: not drawn: {scenario.id} has no corridor (a route through two signals or more)")
        return written
    from signal_marl.evaluation import resolve_controllers

    period = results.periods[0]
    for name in results.controllers:
        seed = smallest_seed(s for c, p, s in _greens_keys(results) if c == name and p == period.name)
        if name.startswith("clairvoyant") or seed is None:
            why = "it plans by simulating, as slowly as its evaluation" if seed is not None else "no greens"
            say(f"time_space_{_safe(name)}: not drawn: {why}")
            continue
        try:
            [controller] = resolve_controllers(name, checkpoint, scenario)
        except ConfigurationError as error:
            say(f"time_space_{_safe(name)}: not drawn: {error}")
            continue
        trace = _simulate_corridors(controller, scenario, corridors, period.name, int(seed), window)
        matched = _greens_match(results, name, seed, period.name, trace, window[1])
        if not matched:
            say(f"time_space_{_safe(name)}: {_MISMATCH}")
        written += _time_space_figure(results, name, seed, trace, window, matched, out)
    return written


def _scenario(results_dir: Path) -> Scenario | None:
    if not (results_dir / "evaluation.json").is_file():
        return None
    from signal_marl.results import load_record

    return spec(load_record(results_dir)["scenario"])


def _window(period: Period) -> tuple[float, float]:
    start = WINDOW_START_S if period.length_s >= WINDOW_START_S + WINDOW_S else 0.0
    return start, min(start + WINDOW_S, period.length_s)


def _controller_colours(controllers: Sequence[str]) -> dict[str, str]:
    others = itertools.cycle(_OTHER_CONTROLLER_COLOURS)
    return {c: _CONTROLLER_COLOURS.get(c) or next(others) for c in controllers}


def _greens_keys(results: PlotData) -> list[tuple[str, str, str]]:
    g = results.greens
    return list(zip(g.text("controller"), g.text("period"), g.text("seed"), strict=True))


# ----------------------------------------------------------------------------------------------------
# From the result files
# ----------------------------------------------------------------------------------------------------


def _overlay(
    results: PlotData,
    out: _Output,
    name: str,
    texts: tuple[str, str, str],
    header: Sequence[str],
    draw: Callable[[Any, Period, str, str], list[list[object]]],
) -> list[Path]:
    """One panel per period with every controller on its axes: ``draw(ax, period, controller, colour)``
    draws one controller's line and returns its CSV rows; ``texts`` are the title, the y label and what
    the time axis counts."""
    title, y_label, what = texts
    fig = _figure(4.0 + 3.2 * len(results.periods), 4.4)
    axes = fig.subplots(1, len(results.periods), sharey=True, squeeze=False)[0]
    colours = _controller_colours(results.controllers)
    rows: list[list[object]] = []
    for ax, period in zip(axes, results.periods, strict=True):
        for controller in results.controllers:
            rows += draw(ax, period, controller, colours[controller])
        if not ax.lines:
            _no_data(ax, "no data recorded")
        ax.set_title(period.label, fontsize=10)
        _time_axis(ax, period, max(p.nominal_s for p in results.periods), what)
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(y_label, fontsize=9)
    handles, labels = axes[0].get_legend_handles_labels()
    if labels:
        _fitted_legend(fig, handles, labels, title="controller", fontsize=9)
    fig.suptitle(title, fontsize=11)
    return out.write(fig, name, header, rows)


def _queue_overlay(results: PlotData, out: _Output) -> list[Path]:
    """Every controller's queue moving average (all groups, mean over the intersections, smallest
    seed) on one set of axes per period."""

    def draw(ax: Any, period: Period, controller: str, colour: str) -> list[list[object]]:
        seed, _, grid, _, averaged = queue_moving_average(results, controller, period.name)
        if seed is None or not averaged:
            return []
        total = np.sum(list(averaged.values()), axis=0)
        ax.plot(grid, total, color=colour, linewidth=1.5, label=controller)
        return [[period.name, controller, seed, float(t), float(q)] for t, q in zip(grid, total, strict=True)]

    texts = ("Queue length by controller\nmoving average, smallest seed of each",
             "queue per intersection (veh),\nall directions, moving average", "time")  # fmt: skip
    header = ("period", "controller", "seed", "time_s", "moving_average_veh")
    return _overlay(results, out, "queue_moving_average_by_controller", texts, header, draw)


@dataclass(frozen=True)
class _Vehicle:
    controller: str
    period: str
    depart_s: float
    delay_s: float


def _read_vehicles(path: Path) -> list[_Vehicle]:
    """The demanded vehicles of ``vehicles.csv`` that entered the network or waited to."""
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        missing = {"controller", "period", "depart_s", "delay_s"} - set(reader.fieldnames or ())
        if missing:
            raise ConfigurationError(f"{path} lacks the column(s) {sorted(missing)}")
        vehicles = []
        for number, row in enumerate(reader, start=2):
            try:
                depart, delay = float(row["depart_s"] or "nan"), float(row["delay_s"] or "nan")
            except ValueError:
                raise ConfigurationError(
                    f"{path}: line {number}: depart_s and delay_s must be numbers"
                ) from None
            if math.isfinite(depart) and math.isfinite(delay):
                vehicles.append(_Vehicle(row["controller"], row["period"], depart, delay))
    return vehicles


def _delay_over_time(results: PlotData, vehicles: Sequence[_Vehicle], out: _Output) -> list[Path]:
    """Mean delay of the vehicles departing in each `DELAY_BIN_S`, all seeds pooled, every
    controller on one set of axes per period."""

    def draw(ax: Any, period: Period, controller: str, colour: str) -> list[list[object]]:
        mine = [v for v in vehicles if v.controller == controller and v.period == period.name]
        if not mine:
            return []
        edges = np.arange(0.0, period.length_s + DELAY_BIN_S, DELAY_BIN_S)
        depart = np.array([v.depart_s for v in mine])
        counts, _ = np.histogram(depart, bins=edges)
        sums, _ = np.histogram(depart, bins=edges, weights=[v.delay_s for v in mine])
        means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
        centres = (edges[:-1] + edges[1:]) / 2
        ax.plot(centres, means, "o-", color=colour, linewidth=1.5, markersize=4, label=controller)
        return [
            [period.name, controller, float(lo), float(hi), int(n), float(m)]
            for lo, hi, n, m in zip(edges[:-1], edges[1:], counts, means, strict=True)
        ]

    texts = (f"Mean delay by departure time ({DELAY_BIN_S / 60:g} min bins, all seeds pooled)",
             "mean delay per vehicle (s)", "departure time")  # fmt: skip
    header = ("period", "controller", "depart_from_s", "depart_to_s", "vehicles", "mean_delay_s")
    return _overlay(results, out, "delay_over_time_by_controller", texts, header, draw)


def _signal_timing(results: PlotData, controller: str, timings: Timings, out: _Output) -> list[Path]:
    """The greens of every signal (smallest seed) over a window of each period: one row per signal,
    each green in its group's colour, then the yellow and the all-red until the next green."""
    g = results.greens
    cols = {name: g.text(name) for name in ("controller", "period", "seed", "agent", "group")}
    start_s, end_s = g.numbers("start_s"), g.numbers("end_s")
    n_panels = len(results.periods)
    agents = sorted({a for c, a in zip(cols["controller"], cols["agent"], strict=True) if c == controller})
    fig = _figure(4.0 + 3.2 * n_panels, 1.6 + 0.45 * max(len(agents), 1))
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False)[0]
    rows: list[list[object]] = []
    for ax, period in zip(axes, results.periods, strict=True):
        mine = [
            i
            for i in range(g.lines)
            if cols["controller"][i] == controller and cols["period"][i] == period.name
        ]
        seed = smallest_seed(cols["seed"][i] for i in mine)
        low, high = _window(period)
        for row, agent in enumerate(agents):
            greens = sorted(
                (start_s[i], end_s[i], cols["group"][i])
                for i in mine
                if cols["seed"][i] == seed and cols["agent"][i] == agent
            )
            bars: dict[tuple[str, str], list[tuple[float, float]]] = {}  # (label, colour) -> (start, width)
            for k, (start, end, group) in enumerate(greens):
                following = (
                    greens[k + 1][0] if k + 1 < len(greens) else end + timings.yellow_s + timings.all_red_s
                )
                if following < low or start > high:
                    continue
                yellow_end = min(end + timings.yellow_s, following)
                colour = _GROUP_COLOURS[results.groups.index(group) % len(_GROUP_COLOURS)]
                bars.setdefault((f"{group} green", colour), []).append((start, end - start))
                bars.setdefault(("yellow", "gold"), []).append((end, yellow_end - end))
                bars.setdefault(("all-red", "tab:red"), []).append((yellow_end, following - yellow_end))
                rows.append([period.name, seed, agent, group, float(start), float(end), float(following)])
            for (label, colour), spans in bars.items():
                ax.broken_barh(spans, (row - 0.35, 0.7), facecolors=colour, label=label)
        if seed is None:
            _no_data(ax, "no greens recorded")
        ax.set_title(period.label + (f", seed {seed}" if seed is not None else ""), fontsize=10)
        _time_axis(ax, period, WINDOW_S)
        ax.set_xlim(low, high)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(range(len(agents)), agents)
    axes[0].set_ylim(len(agents) - 0.5, -0.5)
    axes[0].set_ylabel("signal")
    entries: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    if entries:
        _fitted_legend(fig, list(entries.values()), list(entries), fontsize=9)
    fig.suptitle(f"{controller}: signal timing, {WINDOW_S / 60:g} minutes of each period", fontsize=11)
    header = ("period", "seed", "agent", "group", "green_start_s", "green_end_s", "next_green_s")
    return out.write(fig, f"signal_timing_{_safe(controller)}", header, rows)


# ----------------------------------------------------------------------------------------------------
# From a simulation of the scenario
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Corridor:
    """A route through several signals: its edges, where each starts along it (m), and each signal's
    stop line with the link index that serves the route there."""

    name: str
    edges: tuple[str, ...]
    offset_m: dict[str, float]
    signals: tuple[tuple[str, int, float], ...]  # (traffic light, link index, distance of its stop line)


def _corridors(scenario: Scenario, geometry: NetworkGeometry) -> list[_Corridor]:
    """The scenario's routes through the most signals (two or more): the first such route, and the one
    that runs it back if there is one."""
    movements = {
        tls: {
            tuple(lane.rsplit("_", 1)[0] for lane in link): index for index, link in enumerate(links) if link
        }
        for tls, links in geometry.signal_links.items()
    }  # per signal, the link index of each (incoming edge, outgoing edge) it serves (the first, if several)
    passed = [
        [(tls, index) for tls, served in movements.items() for pair, index in served.items() if pair in pairs]
        for pairs in (set(itertools.pairwise(route.edges)) for route in scenario.routes)
    ]
    most = max((len({tls for tls, _ in p}) for p in passed), default=0)
    if most < 2:
        return []
    signals_of = [{tls for tls, _ in p} for p in passed]
    first = next(i for i, p in enumerate(signals_of) if len(p) == most)
    back = [i for i, p in enumerate(signals_of) if i != first and p == signals_of[first]]
    corridors = []
    for i in [first, *back[:1]]:
        route = scenario.routes[i]
        lengths = [
            float(np.hypot(*np.diff(geometry.lanes[f"{e}_0"][0], axis=0).T).sum()) for e in route.edges
        ]
        starts = np.concatenate(([0.0], np.cumsum(lengths)[:-1])).tolist()
        offsets = dict(zip(route.edges, starts, strict=True))
        stop_lines = []
        for tls, index in dict((tls, index) for tls, index in passed[i]).items():  # one link per signal
            into = geometry.signal_links[tls][index][0].rsplit("_", 1)[0]
            stop_lines.append((tls, index, offsets[into] + lengths[route.edges.index(into)]))
        corridors.append(
            _Corridor(route.name, route.edges, offsets, tuple(sorted(stop_lines, key=lambda s: s[2])))
        )
    return corridors


def _network(scenario: Scenario) -> tuple[NetworkGeometry, list[_Corridor]]:
    """The scenario's geometry, read from SUMO at the start of a run, and its corridors."""
    from signal_marl.environment import parallel_env

    env = parallel_env(scenario, duration_s=1)
    try:
        env.reset(seed=0)
        geometry = env.view.geometry
    finally:
        env.close()
    return geometry, _corridors(scenario, geometry)


_LOOP_MARKERS = {"advance loop": ("D", "tab:purple"), "stop-bar loop": ("s", "tab:brown"),
                 "discharge loop": ("v", "tab:cyan")}  # fmt: skip
"""How the network picture marks each kind of induction loop (too small to see as drawn in a frame)."""


def _network_figure(scenario: Scenario, geometry: NetworkGeometry, out: _Output) -> list[Path]:
    """The network (signals and detectors) and, with several signals, a close-up of the first one's
    approaches."""
    several = len(geometry.signal_links) > 1
    fig = _figure(12.0 if several else 7.0, 6.4)
    whole, zoom = fig.subplots(1, 2, width_ratios=(1.4, 1.0)) if several else (fig.subplots(),) * 2
    x0, y0, x1, y1 = geometry.region()
    first = min(geometry.signal_links) if geometry.signal_links else None
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    if first is not None:
        centre = np.mean(
            [geometry.stop_line(link[0])[0] for link in geometry.signal_links[first] if link], axis=0
        )
    rows = _detector_rows(geometry)
    views = [(whole, (x0, x1), (y0, y1))]
    if several:
        views.append((zoom, *((c - NETWORK_ZOOM_M, c + NETWORK_ZOOM_M) for c in centre)))
    legend: dict[str, Any] = {}
    for ax, xlim, ylim in views:
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
        px_per_m = fig.dpi * ax.get_position().width * fig.get_figwidth() / (xlim[1] - xlim[0])
        width = lambda lane, k=px_per_m: max(geometry.lanes[lane][1] * k, 2.5) * POINT_PX  # noqa: E731
        legend.update(draw_network(ax, geometry, width, POINT_PX, loops=False))
        for kind, (marker, colour) in _LOOP_MARKERS.items():
            mine = [r for r in rows if r[1] == kind]
            if mine:
                at = np.array([geometry.point_along(r[2], r[3])[0] for r in mine])
                legend[f"{kind} ({mine[0][5]})"] = ax.plot(
                    at[:, 0], at[:, 1], marker, color=colour, markersize=4, linestyle="none"
                )[0]
        for tls, links in geometry.signal_links.items():
            heads = np.array([geometry.stop_line(link[0])[0] for link in links if link])
            legend["signal head (stop line)"] = ax.plot(
                heads[:, 0], heads[:, 1], "o", color=unit_rgb(SIGNAL_COLOURS["r"]), markersize=3
            )[0]
            if ax is whole:
                ax.annotate(tls, heads.mean(axis=0), xytext=(6, 6), textcoords="offset points", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.2)
    zone = next((r for r in rows if r[1] not in _LOOP_MARKERS), None)
    if zone is not None and zone[1] in legend:
        legend[f"{zone[1]} ({zone[5]})"] = legend.pop(zone[1])
    whole.set_ylabel("y (m)")
    signals = f"{len(geometry.signal_links)} signals" if several else f"signal {first}, its detectors"
    whole.set_title(f"{scenario.id}: {signals}", fontsize=10)
    if several:
        zoom.set_title(f"signal {first}: its approaches and detectors", fontsize=10)
    _fitted_legend(fig, list(legend.values()), list(legend), fontsize=9)
    header = ("detector", "kind", "lane", "start_m", "end_m", "where")
    return out.write(fig, "network", header, rows)


def _detector_rows(geometry: NetworkGeometry) -> list[list[Any]]:
    """Each detector drawn: id, kind, lane, start and end along the lane (m) and where that is, as
    metres upstream of the stop line on a signal's incoming lane, else (a discharge loop) metres
    past the junction."""
    incoming = {link[0] for links in geometry.signal_links.values() for link in links if link}
    rows: list[list[Any]] = []
    for d in geometry.detectors:
        length = float(np.hypot(*np.diff(geometry.lanes[d.lane][0], axis=0).T).sum())
        if d.kind == "discharge loop" or d.lane not in incoming:
            where = f"{d.start_m:.1f} m past the junction"
        elif d.end_m > d.start_m:
            where = f"the last {d.end_m - d.start_m:.1f} m before the stop line"
        else:
            where = f"{length - d.start_m:.1f} m upstream of the stop line"
        rows.append([d.id, d.kind, d.lane, round(d.start_m, 2), round(d.end_m, 2), where])
    return rows


@dataclass
class _Trace:
    """What a re-simulated window recorded per corridor: vehicles' ``(time, distance)`` and the signal
    letters each second; and the greens of the run."""

    corridors: dict[str, _Corridor]
    trajectories: dict[str, dict[str, list[tuple[float, float]]]]
    signals: dict[str, dict[str, list[tuple[float, str]]]]
    greens: list[dict[str, Any]]


def _simulate_corridors(
    controller: Any, scenario: Scenario, corridors: Sequence[_Corridor], period: str, seed: int,
    window: tuple[float, float],
) -> _Trace:  # fmt: skip
    """Re-run ``controller`` to the window's end and record the corridors within it."""
    from signal_marl.runner import run_one

    trace = _Trace(
        {c.name: c for c in corridors}, {c.name: {} for c in corridors}, {c.name: {} for c in corridors}, []
    )

    def record(view: Any) -> None:
        if not window[0] <= view.time_s <= window[1]:
            return
        states = view.signal_states()
        for corridor in corridors:
            paths = trace.trajectories[corridor.name]
            for vehicle, edge, position in view.vehicles_on_edges(corridor.edges):
                paths.setdefault(vehicle, []).append((float(view.time_s), corridor.offset_m[edge] + position))
            for tls, index, _ in corridor.signals:
                trace.signals[corridor.name].setdefault(tls, []).append(
                    (float(view.time_s), states[tls][index])
                )

    trace.greens = run_one(controller, scenario, period, seed, int(window[1]), record).greens
    return trace


def _greens_match(
    results: PlotData, controller: str, seed: str, period: str, trace: _Trace, end_s: float
) -> bool:
    """Whether the re-simulation's greens that ended before ``end_s`` are those of ``greens.csv``."""
    g = results.greens
    cols = zip(
        g.text("controller"),
        g.text("period"),
        g.text("seed"),
        g.text("agent"),
        g.numbers("start_s"),
        g.numbers("end_s"),
        strict=True,
    )
    recorded = sorted(
        (a, float(s), float(e))
        for c, p, sd, a, s, e in cols
        if (c, p, sd) == (controller, period, seed) and e < end_s
    )
    again = sorted(
        (g["agent"], float(g["start_s"]), float(g["end_s"])) for g in trace.greens if g["end_s"] < end_s
    )
    return recorded == again


def _time_space_figure(
    results: PlotData,
    controller: str,
    seed: str,
    trace: _Trace,
    window: tuple[float, float],
    matched: bool,
    out: _Output,
) -> list[Path]:
    """One panel per corridor: each vehicle's distance along it over time, and at each signal's stop
    line a bar in the colour the signal shows the corridor."""
    from matplotlib.collections import LineCollection

    period = results.periods[0]
    names = list(trace.trajectories)
    fig = _figure(7.5, 3.2 * len(names) + 1.2)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    rows: list[list[object]] = []
    for ax, name in zip(axes, names, strict=True):
        paths = [np.array(p) for p in trace.trajectories[name].values() if len(p) > 1]
        ax.add_collection(
            LineCollection(paths, colors="tab:blue", linewidths=0.6, alpha=0.8, label="vehicle")
        )
        for vehicle, path in trace.trajectories[name].items():
            rows += [[name, "vehicle", vehicle, t, round(d, 2), ""] for t, d in path]
        top = max((float(p[:, 1].max()) for p in paths), default=1.0)
        for tls, _, at in trace.corridors[name].signals:
            states = trace.signals[name].get(tls, [])
            for letter, run in itertools.groupby(states, key=lambda s: s[1].lower()):
                run = list(run)
                colour = unit_rgb(
                    SIGNAL_COLOURS.get(letter.upper() if letter == "g" else letter, (120, 120, 120))
                )
                ax.broken_barh([(run[0][0] - 0.5, len(run))], (at - 6.0, 12.0), facecolors=colour)
            ax.annotate(
                tls,
                (window[1], at),
                xytext=(-4, 4),
                textcoords="offset points",
                ha="right",
                fontsize=8,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.8},
            )
            rows += [[name, "signal", tls, t, at, letter] for t, letter in states]
        ax.set_ylim(0.0, top * 1.02)
        ax.set_ylabel(f"distance along route {name} (m)", fontsize=9)
        ax.grid(alpha=0.3)
    _time_axis(axes[-1], period, WINDOW_S)
    axes[-1].set_xlim(*window)
    note = "" if matched else f"\nWARNING: {_MISMATCH}"
    fig.suptitle(
        f"{controller}: time-space diagram, {period.label}, seed {seed} (re-simulated){note}", fontsize=11
    )
    header = ("corridor", "kind", "id", "time_s", "distance_m", "signal")
    return out.write(fig, f"time_space_{_safe(controller)}", header, rows)
