"""The built-in scenarios (data only): the paper's intersection, the same with turning movements, a
three-signal arterial and a 3 x 3 grid."""

from __future__ import annotations

from itertools import pairwise

from signal_marl.demand import Route
from signal_marl.registry import Scenario, register
from signal_marl.signals import Phase, SignalPlan


def _two_phase(
    tls_id: str, west_east: tuple[tuple[str, str], ...], north_south: tuple[tuple[str, str], ...]
) -> SignalPlan:
    """NEMA two-phase: phases 2+6 (the west-east arterial) then 4+8 (the north-south street)."""
    return SignalPlan(tls_id, (Phase("2+6", west_east, "WE"), Phase("4+8", north_south, "NS")))


DOUGLAS_70TH = Scenario(
    id="douglas-70th-v0",
    description="Douglas Ave & 70th St, Des Moines: the paper's 4-way, through-only intersection",
    network="douglas_70th",
    sources=("douglas_70th.nod.xml", "douglas_70th.edg.xml", "douglas_70th.con.xml"),
    training_sources=("douglas_70th_training.nod.xml", "douglas_70th.edg.xml", "douglas_70th.con.xml"),
    plans=(_two_phase("C", (("W2C", "C2E"), ("E2C", "C2W")), (("N2C", "C2S"), ("S2C", "C2N"))),),
    routes=(
        Route("N", ("N2C", "C2S")),
        Route("S", ("S2C", "C2N")),
        Route("W", ("W2C", "C2E")),
        Route("E", ("E2C", "C2W")),
    ),
)

_CHAIN = ("W", "J1", "J2", "J3", "E")


def _arterial_plan(i: int) -> SignalPlan:
    west, node, east = _CHAIN[i - 1], _CHAIN[i], _CHAIN[i + 1]
    north, south = f"N{i}", f"S{i}"
    return _two_phase(
        node,
        ((f"{west}to{node}", f"{node}to{east}"), (f"{east}to{node}", f"{node}to{west}")),
        ((f"{north}to{node}", f"{node}to{south}"), (f"{south}to{node}", f"{node}to{north}")),
    )


def _arterial_routes() -> tuple[Route, ...]:
    main = [f"{a}to{b}" for a, b in pairwise(_CHAIN)]
    back = [f"{b}to{a}" for a, b in pairwise(_CHAIN)][::-1]
    routes = [Route("W", tuple(main)), Route("E", tuple(back))]
    for i in (1, 2, 3):
        node = f"J{i}"
        routes += [
            Route(f"N{i}", (f"N{i}to{node}", f"{node}toS{i}")),
            Route(f"S{i}", (f"S{i}to{node}", f"{node}toN{i}")),
        ]
    return tuple(routes)


ARTERIAL_3 = Scenario(
    id="arterial-3-v0",
    description="Three signals 300 m apart on a west-east arterial, through-only, NEMA two-phase",
    network="arterial_3",
    sources=("arterial_3.nod.xml", "arterial_3.edg.xml", "arterial_3.con.xml"),
    plans=tuple(_arterial_plan(i) for i in (1, 2, 3)),
    routes=_arterial_routes(),
)

_GRID_COLUMNS = ("A", "B", "C")  # west to east
_GRID_ROWS = ("1", "2", "3")  # north to south


def _grid_lines() -> dict[str, tuple[str, ...]]:
    """Each through route of the grid by its entry (``W1``: entering row 1 from the west, ``NA``:
    column A from the north), as the chain of nodes it passes."""
    lines = {}
    for row in _GRID_ROWS:
        chain = (f"W{row}", *(f"{column}{row}" for column in _GRID_COLUMNS), f"E{row}")
        lines[f"W{row}"], lines[f"E{row}"] = chain, chain[::-1]
    for column in _GRID_COLUMNS:
        chain = (f"N{column}", *(f"{column}{row}" for row in _GRID_ROWS), f"S{column}")
        lines[f"N{column}"], lines[f"S{column}"] = chain, chain[::-1]
    return lines


def _grid_plan(column: str, row: str) -> SignalPlan:
    node, lines = f"{column}{row}", _grid_lines()

    def through(entry: str) -> tuple[str, str]:
        chain = lines[entry]
        k = chain.index(node)
        return f"{chain[k - 1]}to{node}", f"{node}to{chain[k + 1]}"

    return _two_phase(
        node, (through(f"W{row}"), through(f"E{row}")), (through(f"N{column}"), through(f"S{column}"))
    )


GRID_3X3 = Scenario(
    id="grid-3x3-v0",
    description="A 3 x 3 grid of signals 300 m apart, through-only, NEMA two-phase",
    network="grid_3x3",
    sources=("grid_3x3.nod.xml", "grid_3x3.edg.xml", "grid_3x3.con.xml"),
    training_sources=("grid_3x3_training.nod.xml", "grid_3x3.edg.xml", "grid_3x3.con.xml"),
    plans=tuple(_grid_plan(column, row) for column in _GRID_COLUMNS for row in _GRID_ROWS),
    routes=tuple(
        Route(entry, tuple(f"{a}to{b}" for a, b in pairwise(chain))) for entry, chain in _grid_lines().items()
    ),
)

_TURNS = {"N": ("W", "S", "E"), "S": ("E", "N", "W"), "W": ("S", "E", "N"), "E": ("N", "W", "S")}
"""Per approach (where vehicles come from), the exits of its right turn, through movement and left turn."""


def _movements(approach: str) -> tuple[tuple[str, str], tuple[str, str], tuple[str, str]]:
    """An approach's right turn, through movement and left turn at ``C``, as (in edge, out edge)."""
    return tuple((f"{approach}2C", f"C2{exit_}") for exit_ in _TURNS[approach])  # type: ignore[return-value]


def _nema_dual_ring() -> SignalPlan:
    """NEMA's eight-phase dual ring at ``C``, Douglas Ave (west-east) the main street: phases 2 and 6
    the eastbound and westbound through movements (with their right turns), 1 and 5 the westbound and
    eastbound lefts, 4 and 8 the southbound and northbound throughs, 3 and 7 the northbound and
    southbound lefts. A stage runs one phase of each ring: the lead-lead cycle 2+6, 3+7, 4+8, 1+5,
    then the stages where one ring's left runs with the other's through (1+6, 2+5, 3+8, 4+7), which a
    phase choice may pick. Lefts are protected-permitted: protected in their own phase, permitted
    (yielding to the opposing through) while their own direction's through is green."""
    right, through, left = {}, {}, {}
    for approach, name in (("W", "EB"), ("E", "WB"), ("N", "SB"), ("S", "NB")):
        right[name], through[name], left[name] = _movements(approach)

    def stage(
        name: str, group: str, protected: tuple[str, ...], lefts: tuple[str, ...], permitted=()
    ) -> Phase:
        green = tuple(m for d in protected for m in (through[d], right[d])) + tuple(left[d] for d in lefts)
        return Phase(name, green, group, permissive=tuple(left[d] for d in permitted))

    return SignalPlan(
        "C",
        (
            stage("2+6", "WE", ("EB", "WB"), (), permitted=("EB", "WB")),
            stage("3+7", "NS-lefts", (), ("NB", "SB")),
            stage("4+8", "NS", ("SB", "NB"), (), permitted=("SB", "NB")),
            stage("1+5", "WE-lefts", (), ("WB", "EB")),
            stage("1+6", "WB", ("WB",), ("WB",)),
            stage("2+5", "EB", ("EB",), ("EB",)),
            stage("3+8", "NB", ("NB",), ("NB",)),
            stage("4+7", "SB", ("SB",), ("SB",)),
        ),
        cycle=(0, 1, 2, 3),
    )


DOUGLAS_70TH_TURNS = Scenario(
    id="douglas-70th-turns-v0",
    description="Douglas Ave & 70th St with turns: two through lanes and a left-turn bay per approach, "
    "right turns from the curb lane, NEMA eight-phase dual ring with protected-permitted lefts",
    network="douglas_70th_turns",
    sources=("douglas_70th_turns.nod.xml", "douglas_70th_turns.edg.xml", "douglas_70th_turns.con.xml"),
    plans=(_nema_dual_ring(),),
    routes=tuple(
        Route(f"{approach}-{exit_}", (f"{approach}2{approach}b", f"{approach}2C", f"C2{exit_}"))
        for approach, exits in _TURNS.items()
        for exit_ in exits
    ),
    train_range_veh_h=(20, 600),
)

register(DOUGLAS_70TH)
register(ARTERIAL_3)
register(GRID_3X3)
register(DOUGLAS_70TH_TURNS)
