"""Traffic demand: hourly volume tables, named evaluation periods, the training sampler, route files.

A volume table is a CSV with an ``hour`` column (``0700``, ...) and one column per route of the
scenario giving its volume in veh/h. Arrivals are stochastic: each route is a SUMO flow with
exponential headways (a Poisson process) whose randomness comes from the SUMO seed.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from signal_marl.errors import ConfigurationError, DemandError

HOUR_S = 3600
TRAIN = "train"
TRAIN_HOURS = "train-hours"
HOUR_SCALE_RANGE = (0.75, 1.25)
"""``train-hours`` scales each route's volume of the drawn hour by a factor from this range."""


@dataclass(frozen=True)
class Route:
    """A named path through the network; demand tables have one column per route name."""

    name: str
    edges: tuple[str, ...]


@dataclass(frozen=True)
class VolumeTable:
    """Hourly volumes (veh/h): ``rates[hour][route]``."""

    rates: Mapping[str, Mapping[str, float]]

    @property
    def hours(self) -> tuple[str, ...]:
        """The table's hours, in order (``"0700"``, ...)."""
        return tuple(self.rates)


@dataclass(frozen=True)
class DemandSchedule:
    """Consecutive one-hour blocks of route volumes (veh/h): what one episode simulates."""

    name: str
    blocks: tuple[Mapping[str, float], ...]

    @property
    def duration_s(self) -> int:
        """The schedule's length in simulated seconds."""
        return HOUR_S * len(self.blocks)


def load_volumes(path: Path, routes: Sequence[str]) -> VolumeTable:
    """Read and validate a volume table; lines starting with ``#`` are comments."""
    path = Path(path)
    if not path.is_file():
        raise DemandError(f"volume table {path} does not exist")
    with open(path, newline="", encoding="utf-8-sig") as handle:  # a spreadsheet's byte-order mark too
        numbered = [
            (number, line)
            for number, line in enumerate(handle, start=1)
            if line.strip() and not line.lstrip().startswith("#")
        ]
    reader = csv.DictReader(line for _, line in numbered)
    header = reader.fieldnames or []
    expected = ["hour", *routes]
    missing = [c for c in expected if c not in header]
    if missing:
        raise DemandError(f"volume table {path} lacks column(s) {missing}; it needs {expected}")
    rates: dict[str, dict[str, float]] = {}
    for row in reader:
        line_no = numbered[reader.line_num - 1][0]  # the file's line where the row ends
        hour = (row["hour"] or "").strip()
        if not (len(hour) == 4 and hour.isdigit() and int(hour[:2]) < 24 and hour[2:] == "00"):
            raise DemandError(f"{path} line {line_no}: hour must look like 0700, got {hour!r}")
        if hour in rates:
            raise DemandError(f"{path} line {line_no}: hour {hour} appears twice")
        values = {}
        for route in routes:
            text = (row[route] or "").strip()
            try:
                value = float(text)
            except ValueError:
                raise DemandError(f"{path} line {line_no}: {route}={text!r} is not a number") from None
            if not math.isfinite(value) or value < 0:
                raise DemandError(
                    f"{path} line {line_no}: {route}={text!r}; volumes must be finite and >= 0 veh/h"
                )
            values[route] = value
        rates[hour] = values
    if not rates:
        raise DemandError(f"volume table {path} has no rows")
    return VolumeTable(rates)


def demand_names(table: VolumeTable, periods: Mapping[str, Sequence[str]]) -> list[str]:
    """Every value the ``demand=`` override accepts."""
    return [TRAIN, TRAIN_HOURS, *periods, *table.hours]


def check_demand(name: str, table: VolumeTable, periods: Mapping[str, Sequence[str]], where: str) -> None:
    """Refuse a period naming hours the volume table lacks (``where`` names the table), and a demand
    name the table and periods do not offer (`demand_names`)."""
    for period, hours in periods.items():
        missing_hours = [h for h in hours if h not in table.rates]
        if missing_hours:
            raise ConfigurationError(f"period {period!r} names hours {missing_hours} missing from {where}")
    valid_demand = demand_names(table, periods)
    if name not in valid_demand:
        raise ConfigurationError(f"unknown demand {name!r}; valid: {valid_demand}")


def resolve_demand(
    name: str,
    table: VolumeTable,
    periods: Mapping[str, Sequence[str]],
    routes: Sequence[str],
    rng: np.random.Generator,
    train_range_veh_h: tuple[float, float],
) -> DemandSchedule:
    """The schedule for ``demand=name``: a training sampler, a named period, or one hour.

    ``train``: every route's volume drawn from ``U(*train_range_veh_h)``; ``train-hours``: one hour
    of the table drawn at random, every route's volume scaled by a factor from
    `HOUR_SCALE_RANGE` (the real demand's patterns, on seeds of the training run's own)."""
    if name == TRAIN:
        low, high = train_range_veh_h
        rates = rng.uniform(low, high, size=len(routes))
        return DemandSchedule(TRAIN, ({r: float(v) for r, v in zip(routes, rates, strict=True)},))
    if name == TRAIN_HOURS:
        hour = table.hours[int(rng.integers(len(table.hours)))]
        scales = rng.uniform(*HOUR_SCALE_RANGE, size=len(routes))
        block = {r: float(table.rates[hour][r] * k) for r, k in zip(routes, scales, strict=True)}
        return DemandSchedule(TRAIN_HOURS, (block,))
    if name in periods:
        hours = periods[name]
    elif name in table.rates:
        hours = (name,)
    else:
        raise DemandError(f"unknown demand {name!r}; valid: {demand_names(table, periods)}")
    unknown = [h for h in hours if h not in table.rates]
    if unknown:
        raise DemandError(f"period {name!r} names hours {unknown} missing from the volume table")
    return DemandSchedule(name, tuple(dict(table.rates[h]) for h in hours))


def routes_xml(
    schedule: DemandSchedule, routes: Sequence[Route], lane_counts: Mapping[str, int] | None = None
) -> str:
    """SUMO route file text: one Poisson flow per route and hour (``period="exp(rate)"``).

    Vehicles enter on the best lane for their route (``departLane="best"``), or, when ``lane_counts``
    (lanes per edge) says the route starts on a one-lane edge, on that lane (``"first"``): the same
    lane, without SUMO recomputing the best one at every insertion attempt, which is costly once a
    queue blocks the entry."""
    lines = [
        "<routes>",
        '    <vType id="car" vClass="passenger"/>',
    ]
    for route in routes:
        lines.append(f"    <route id={quoteattr(route.name)} edges={quoteattr(' '.join(route.edges))}/>")
    depart_lane = {
        route.name: "first" if lane_counts is not None and lane_counts.get(route.edges[0]) == 1 else "best"
        for route in routes
    }
    flows = []
    for index, block in enumerate(schedule.blocks):
        begin = index * HOUR_S
        for route in routes:
            rate_per_s = block[route.name] / HOUR_S
            if rate_per_s <= 0:
                continue
            flows.append(
                f'    <flow id={quoteattr(f"{route.name}.{index}")} type="car" route={quoteattr(route.name)} '
                f'begin="{begin}" end="{begin + HOUR_S}" period="exp({rate_per_s:.9f})" '
                f'departLane="{depart_lane[route.name]}" departSpeed="max"/>'
            )
    lines += flows
    lines.append("</routes>")
    return "\n".join(lines) + "\n"
