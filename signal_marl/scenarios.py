"""The built-in scenarios (data only): the paper's intersection and a three-signal arterial."""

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

register(DOUGLAS_70TH)
register(ARTERIAL_3)
