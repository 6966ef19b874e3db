"""Grids and corridors of any size (``grid-4x4-v0``, ``arterial-5-v0``), built as the built-in
``grid-3x3-v0`` and ``arterial-3-v0`` are.

Every signal is the reference intersection: one through lane per direction at 15.65 m/s, through
movements only, NEMA two-phase (2+6 west-east, 4+8 north-south), 300 m from its neighbours. A grid's
rows carry the Douglas Ave volumes and its columns the 70th St volumes, so each signal is offered the
reference intersection's demand; a corridor's main line carries the Douglas Ave volumes and its cross
streets share the 70th St volumes evenly. The plain XML sources and the volume table are written
into the cache (by content) when a scenario is first asked for.
"""

from __future__ import annotations

import csv
import hashlib
import io
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

from signal_marl.cache import cache_dir, write_checked
from signal_marl.demand import Route
from signal_marl.errors import ConfigurationError
from signal_marl.registry import Scenario
from signal_marl.signals import Phase, SignalPlan

MAX_SIDE = 20
"""The most signals a grid has per row or column, and a corridor in all."""
SPACING_M = 300.0
"""Distance between neighbouring signals."""
GRID_COLUMNS = "ABCDFGHIJKLMOPQRTUVX"
"""A grid's column letters, west to east (E, N, S and W name the dead ends, so they are left out)."""
_SIDE_OFFSET_M = 3.2  # a dead end's entering and leaving edges start apart, one on each side of the road
_SPEED_M_S = 15.65


def two_phase_plan(
    tls_id: str, west_east: tuple[tuple[str, str], ...], north_south: tuple[tuple[str, str], ...]
) -> SignalPlan:
    """NEMA two-phase: phases 2+6 (the west-east movements) then 4+8 (the north-south ones)."""
    return SignalPlan(tls_id, (Phase("2+6", west_east, "WE"), Phase("4+8", north_south, "NS")))


@dataclass(frozen=True)
class _Street:
    """A two-way street: its dead ends ``start`` and ``end`` and the signals between them, in order."""

    start: str
    signals: tuple[str, ...]
    end: str

    def lines(self) -> dict[str, tuple[str, ...]]:
        """Each direction's chain of nodes, by the dead end it enters from."""
        chain = (self.start, *self.signals, self.end)
        return {self.start: chain, self.end: chain[::-1]}


def _edge_id(a: str, b: str) -> str:
    return f"{a}to{b}"


def _edges_of(chain: Sequence[str]) -> list[tuple[str, str, str]]:
    """(id, from, to) of a direction's edges; the last one ends at its exit's ``_out`` node."""
    return [
        (_edge_id(a, b), a, f"{b}_out" if k == len(chain) - 2 else b)
        for k, (a, b) in enumerate(pairwise(chain))
    ]


def _through(lines: dict[str, tuple[str, ...]], entry: str, node: str) -> tuple[str, str]:
    """The through movement at ``node`` of the line entering from ``entry``, as (in edge, out edge)."""
    chain = lines[entry]
    k = chain.index(node)
    return _edge_id(chain[k - 1], node), _edge_id(node, chain[k + 1])


def _routes(lines: dict[str, tuple[str, ...]]) -> tuple[Route, ...]:
    return tuple(
        Route(entry, tuple(_edge_id(a, b) for a, b in pairwise(chain))) for entry, chain in lines.items()
    )


def _xml(root: str, comment: str, rows: list[str]) -> str:
    body = "".join(f"    {row}\n" for row in rows)
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<!-- {comment} -->\n<{root}>\n{body}</{root}>\n'


def _node(node_id: str, x: float, y: float, signal: bool = False) -> str:
    kind = f'type="traffic_light" tl="{node_id}"' if signal else 'type="dead_end"'
    return f'<node id="{node_id}" x="{x + 0.0:g}" y="{y + 0.0:g}" {kind}/>'  # + 0.0: no "-0"


def _edges_xml(streets: Sequence[_Street]) -> str:
    rows = [
        f'<edge id="{edge}" from="{a}" to="{b}" numLanes="1" speed="{_SPEED_M_S}"/>'
        for street in streets
        for chain in street.lines().values()
        for edge, a, b in _edges_of(chain)
    ]
    return _xml(
        "edges",
        'One through lane per direction, 15.65 m/s; edge "AtoB" runs from A to B (B_out for exits).',
        rows,
    )


def _connections_xml(streets: Sequence[_Street]) -> str:
    rows = [
        f'<connection from="{_edge_id(a, b)}" to="{_edge_id(b, c)}"/>'
        for street in streets
        for chain in street.lines().values()
        for a, b, c in zip(chain, chain[1:], chain[2:], strict=False)
    ]
    return _xml("connections", "Through movements only.", rows)


def _end_nodes(
    street: _Street,
    first: tuple[float, float],
    last: tuple[float, float],
    approach_m: float,
    exit_m: float,
    north_south: bool = False,
) -> list[str]:
    """The dead ends of a street running west to east (or north to south) from ``first`` to ``last``:
    each end's entering edge starts ``approach_m`` beyond its outermost signal, its leaving edge ends
    ``exit_m`` beyond it, traffic keeping right."""
    (x0, y0), (x1, y1) = first, last
    o = _SIDE_OFFSET_M
    if not north_south:
        return [
            _node(street.start, x0 - approach_m, y0 - o),
            _node(f"{street.start}_out", x0 - exit_m, y0 + o),
            _node(street.end, x1 + approach_m, y1 + o),
            _node(f"{street.end}_out", x1 + exit_m, y1 - o),
        ]
    return [  # north to south
        _node(street.start, x0 - o, y0 + approach_m),
        _node(f"{street.start}_out", x0 + o, y0 + exit_m),
        _node(street.end, x1 + o, y1 - approach_m),
        _node(f"{street.end}_out", x1 - o, y1 - exit_m),
    ]


def _volumes_csv(comment: str, columns: Sequence[str], volumes: dict[str, dict[str, float]]) -> str:
    out = io.StringIO()
    out.write("".join(f"# {line}\n" for line in comment.splitlines()))
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["hour", *columns])
    for hour, row in volumes.items():
        writer.writerow([hour, *(f"{row[c]:g}" for c in columns)])
    return out.getvalue()


def _reference_volumes() -> dict[str, dict[str, float]]:
    """The reference intersection's table: per hour, veh/h entering from N, S, W and E."""
    from signal_marl.demand import load_volumes
    from signal_marl.network import networks_root

    table = load_volumes(networks_root() / "douglas_70th" / "volumes.csv", ["N", "S", "W", "E"])
    return {hour: dict(rates) for hour, rates in table.rates.items()}


def _split(total: float, parts: int) -> list[float]:
    """``total`` shared over ``parts`` in whole vehicles: each the rounded share, the last the rest."""
    share = [float(round(total / parts))] * (parts - 1)
    return [*share, total - sum(share)]


def _write_sources(name: str, texts: dict[str, str]) -> Path:
    """Write ``texts`` (file name -> content) into a cache folder named by their content, rewriting any
    file there whose content differs (a corrupted or half-written one, with a warning); return the
    folder."""
    digest = hashlib.sha256("".join(f"{k}\0{v}\0" for k, v in sorted(texts.items())).encode())
    folder = cache_dir() / "generated" / f"{name}-{digest.hexdigest()[:16]}"
    for file_name, text in texts.items():
        write_checked(folder / file_name, text.encode(), "does not hold the source generated for it")
    return folder


def check_size(kind: str, size: int) -> None:
    """Refuse a grid side or corridor length outside 1 .. `MAX_SIDE`."""
    if not 1 <= size <= MAX_SIDE:
        raise ConfigurationError(f"a {kind} must have 1 to {MAX_SIDE} signals, got {size}")


def grid_streets(rows: int, columns: int) -> tuple[list[_Street], list[_Street]]:
    """A grid's avenues (rows, west to east, row 1 northmost) and streets (columns, north to south)."""
    letters = GRID_COLUMNS[:columns]
    numbers = [str(r) for r in range(1, rows + 1)]
    avenues = [_Street(f"W{r}", tuple(f"{c}{r}" for c in letters), f"E{r}") for r in numbers]
    streets = [_Street(f"N{c}", tuple(f"{c}{r}" for r in numbers), f"S{c}") for c in letters]
    return avenues, streets


def grid_plans_and_routes(rows: int, columns: int) -> tuple[tuple[SignalPlan, ...], tuple[Route, ...]]:
    """The signal plans (column by column) and through routes of a ``rows`` x ``columns`` grid."""
    avenues, streets = grid_streets(rows, columns)
    lines = {k: v for street in (*avenues, *streets) for k, v in street.lines().items()}
    plans = []
    for street in streets:
        column = street.start[1:]
        for node in street.signals:
            row = node[len(column) :]
            plans.append(
                two_phase_plan(
                    node,
                    (_through(lines, f"W{row}", node), _through(lines, f"E{row}", node)),
                    (_through(lines, f"N{column}", node), _through(lines, f"S{column}", node)),
                )
            )
    return tuple(plans), _routes(lines)


def grid_sources(rows: int, columns: int, approach_m: float, exit_m: float) -> dict[str, str]:
    """The plain XML of a grid (nodes, edges, connections) whose entries start ``approach_m`` and exits
    end ``exit_m`` beyond its outer signals."""
    avenues, streets = grid_streets(rows, columns)
    position = {
        node: (SPACING_M * c, -SPACING_M * r)
        for c, street in enumerate(streets)
        for r, node in enumerate(street.signals)
    }
    nodes = [
        _node(n, x, y, signal=True) for street in avenues for n in street.signals for x, y in [position[n]]
    ]
    for street in (*avenues, *streets):
        first, last = position[street.signals[0]], position[street.signals[-1]]
        nodes += _end_nodes(street, first, last, approach_m, exit_m, north_south=street in streets)
    comment = (
        f"A {rows} x {columns} grid of signals {SPACING_M:g} m apart: columns {GRID_COLUMNS[0]}-"
        f"{GRID_COLUMNS[columns - 1]} west to east, rows 1-{rows} north to south.\n     Approaches into the "
        f"grid start {approach_m:g} m out; exits end {exit_m:g} m out."
    )
    name = f"grid_{rows}x{columns}"
    return {
        f"{name}.nod.xml": _xml("nodes", comment, nodes),
        f"{name}.edg.xml": _edges_xml([*avenues, *streets]),
        f"{name}.con.xml": _connections_xml([*avenues, *streets]),
    }


def grid_volumes_csv(rows: int, columns: int) -> str:
    """The grid's volume table: the Douglas Ave volumes on every row, the 70th St ones on every column."""
    avenues, streets = grid_streets(rows, columns)
    reference = _reference_volumes()
    entries = {a.start: "W" for a in avenues} | {a.end: "E" for a in avenues}
    entries |= {s.start: "N" for s in streets} | {s.end: "S" for s in streets}
    order = [*(a.start for a in avenues), *(a.end for a in avenues)]
    order += [*(s.start for s in streets), *(s.end for s in streets)]
    volumes = {hour: {e: row[entries[e]] for e in order} for hour, row in reference.items()}
    comment = (
        f"Hourly volumes (veh/h) for the {rows} x {columns} grid: every row carries the Douglas Ave "
        "volumes and every column\nthe 70th St volumes, so each signal is offered the reference "
        "intersection's demand."
    )
    return _volumes_csv(comment, order, volumes)


def grid_scenario(rows: int, columns: int) -> Scenario:
    """``grid-<rows>x<columns>-v0``: signals 300 m apart, 500 m approaches into the grid and 200 m exits
    (a training network of 180 m and 100 m)."""
    check_size("grid side", rows)
    check_size("grid side", columns)
    name = f"grid_{rows}x{columns}"
    texts = grid_sources(rows, columns, 500.0, 200.0)
    training = {f"{name}_training.nod.xml": grid_sources(rows, columns, 180.0, 100.0)[f"{name}.nod.xml"]}
    folder = _write_sources(name, {**texts, **training, "volumes.csv": grid_volumes_csv(rows, columns)})
    plans, routes = grid_plans_and_routes(rows, columns)
    return Scenario(
        id=f"grid-{rows}x{columns}-v0",
        description=f"A {rows} x {columns} grid of signals 300 m apart, through-only, NEMA two-phase",
        network=str(folder),
        sources=(f"{name}.nod.xml", f"{name}.edg.xml", f"{name}.con.xml"),
        training_sources=(f"{name}_training.nod.xml", f"{name}.edg.xml", f"{name}.con.xml"),
        plans=plans,
        routes=routes,
    )


def corridor_streets(signals: int) -> tuple[_Street, list[_Street]]:
    """A corridor's main line (west to east through ``J1`` ... ``Jn``) and its cross streets."""
    nodes = tuple(f"J{i}" for i in range(1, signals + 1))
    return _Street("W", nodes, "E"), [_Street(f"N{i}", (node,), f"S{i}") for i, node in enumerate(nodes, 1)]


def corridor_plans_and_routes(signals: int) -> tuple[tuple[SignalPlan, ...], tuple[Route, ...]]:
    """The signal plans (west to east) and through routes of a corridor of ``signals`` signals."""
    main, cross = corridor_streets(signals)
    lines = {k: v for street in (main, *cross) for k, v in street.lines().items()}
    plans = tuple(
        two_phase_plan(
            street.signals[0],
            (_through(lines, "W", street.signals[0]), _through(lines, "E", street.signals[0])),
            (
                _through(lines, street.start, street.signals[0]),
                _through(lines, street.end, street.signals[0]),
            ),
        )
        for street in cross
    )
    return plans, _routes(lines)


def corridor_sources(signals: int) -> dict[str, str]:
    """The plain XML of a corridor: main-line approaches 500 m, cross-street approaches 400 m, exits
    200 m beyond the signals."""
    main, cross = corridor_streets(signals)
    position = {node: (SPACING_M * k, 0.0) for k, node in enumerate(main.signals)}
    nodes = _end_nodes(main, position[main.signals[0]], position[main.signals[-1]], 500.0, 200.0)
    for street in cross:
        (node,) = street.signals
        nodes.append(_node(node, *position[node], signal=True))
        nodes += _end_nodes(street, position[node], position[node], 400.0, 200.0, north_south=True)
    comment = (
        f"An arterial of {signals} signals {SPACING_M:g} m apart (west-east), each crossed by a north-south "
        "street.\n     Approaches into the corridor start 500 m (main line) or 400 m (cross streets) out; "
        "exits end 200 m out."
    )
    name = f"arterial_{signals}"
    return {
        f"{name}.nod.xml": _xml("nodes", comment, nodes),
        f"{name}.edg.xml": _edges_xml([main, *cross]),
        f"{name}.con.xml": _connections_xml([main, *cross]),
    }


def corridor_volumes_csv(signals: int) -> str:
    """The corridor's volume table: the Douglas Ave volumes on the main line, the 70th St ones shared
    evenly over the cross streets (whole vehicles; the last street takes the rest)."""
    _, cross = corridor_streets(signals)
    columns = ["W", "E", *(name for street in cross for name in (street.start, street.end))]
    volumes = {}
    for hour, row in _reference_volumes().items():
        north, south = _split(row["N"], signals), _split(row["S"], signals)
        volumes[hour] = {"W": row["W"], "E": row["E"]}
        for street, n, s in zip(cross, north, south, strict=True):
            volumes[hour] |= {street.start: n, street.end: s}
    comment = (
        f"Hourly volumes (veh/h) for the {signals}-signal arterial: its main line carries the Douglas "
        "Ave volumes\n(W = entering from the west, E = from the east) and its cross streets share the "
        "70th St volumes evenly."
    )
    return _volumes_csv(comment, columns, volumes)


def corridor_scenario(signals: int) -> Scenario:
    """``arterial-<signals>-v0``: signals 300 m apart on a west-east arterial."""
    check_size("corridor", signals)
    name = f"arterial_{signals}"
    folder = _write_sources(name, {**corridor_sources(signals), "volumes.csv": corridor_volumes_csv(signals)})
    plans, routes = corridor_plans_and_routes(signals)
    return Scenario(
        id=f"arterial-{signals}-v0",
        description=f"{signals} signals 300 m apart on a west-east arterial, through-only, NEMA two-phase",
        network=str(folder),
        sources=(f"{name}.nod.xml", f"{name}.edg.xml", f"{name}.con.xml"),
        plans=plans,
        routes=routes,
    )
