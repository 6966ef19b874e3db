"""The built-in scenarios (data only): the paper's intersection, the same with turning movements, a
three-signal arterial and a 3 x 3 grid, and the families of grids and corridors of any size."""

from __future__ import annotations

from signal_marl.demand import Route
from signal_marl.grids import (
    corridor_plans_and_routes,
    corridor_scenario,
    grid_plans_and_routes,
    grid_scenario,
    two_phase_plan,
)
from signal_marl.registry import Scenario, register, register_family
from signal_marl.signals import Phase, SignalPlan

DOUGLAS_70TH = Scenario(
    id="douglas-70th-v0",
    description="Douglas Ave & 70th St, Des Moines: the paper's 4-way, through-only intersection",
    network="douglas_70th",
    sources=("douglas_70th.nod.xml", "douglas_70th.edg.xml", "douglas_70th.con.xml"),
    training_sources=("douglas_70th_training.nod.xml", "douglas_70th.edg.xml", "douglas_70th.con.xml"),
    plans=(two_phase_plan("C", (("W2C", "C2E"), ("E2C", "C2W")), (("N2C", "C2S"), ("S2C", "C2N"))),),
    routes=(
        Route("N", ("N2C", "C2S")),
        Route("S", ("S2C", "C2N")),
        Route("W", ("W2C", "C2E")),
        Route("E", ("E2C", "C2W")),
    ),
)

_ARTERIAL_PLANS, _ARTERIAL_ROUTES = corridor_plans_and_routes(3)

ARTERIAL_3 = Scenario(
    id="arterial-3-v0",
    description="Three signals 300 m apart on a west-east arterial, through-only, NEMA two-phase",
    network="arterial_3",
    sources=("arterial_3.nod.xml", "arterial_3.edg.xml", "arterial_3.con.xml"),
    plans=_ARTERIAL_PLANS,
    routes=_ARTERIAL_ROUTES,
)

_GRID_PLANS, _GRID_ROUTES = grid_plans_and_routes(3, 3)

GRID_3X3 = Scenario(
    id="grid-3x3-v0",
    description="A 3 x 3 grid of signals 300 m apart, through-only, NEMA two-phase",
    network="grid_3x3",
    sources=("grid_3x3.nod.xml", "grid_3x3.edg.xml", "grid_3x3.con.xml"),
    training_sources=("grid_3x3_training.nod.xml", "grid_3x3.edg.xml", "grid_3x3.con.xml"),
    plans=_GRID_PLANS,
    routes=_GRID_ROUTES,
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
register_family(
    r"grid-(?P<rows>[1-9]\d*)x(?P<columns>[1-9]\d*)-v0",
    lambda match: grid_scenario(int(match["rows"]), int(match["columns"])),
    "grid-<rows>x<columns>-v0",
    "a grid of 1 to 20 x 1 to 20 signals 300 m apart, as grid-3x3-v0 (grid-10x10-v0)",
)
register_family(
    r"arterial-(?P<signals>[1-9]\d*)-v0",
    lambda match: corridor_scenario(int(match["signals"])),
    "arterial-<signals>-v0",
    "a corridor of 1 to 20 signals 300 m apart, as arterial-3-v0 (arterial-8-v0)",
)
