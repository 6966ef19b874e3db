"""Scenarios from a network a user brings: a ``.sumocfg`` (or a ``.net.xml`` and its route files), its
signals' plans read from the network's own programs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from signal_marl.detectors import DetectorLayout
from signal_marl.errors import ConfigurationError
from signal_marl.network import program_green_states, read_net
from signal_marl.registry import Scenario
from signal_marl.signals import SignalPlan, Timings
from signal_marl.sumo_files import check_route_edges, sumo_files


def scenario_from_sumo(
    sumocfg: str | Path | None = None,
    *,
    id: str | None = None,
    description: str | None = None,
    net_file: str | Path | None = None,
    route_files: Sequence[str | Path] = (),
    additional_files: Sequence[str | Path] = (),
    begin_s: int | None = None,
    end_s: int | None = None,
    sumo_options: Mapping[str, object] | None = None,
    signals: Sequence[str] | None = None,
    timings: Timings | None = None,
    layout: DetectorLayout | None = None,
) -> Scenario:
    """A `Scenario` of a ready SUMO network and its demand.

    ``sumocfg`` names the network, route files, time window and other options; the keyword
    arguments give them instead or replace the configuration's (``net_file``, ``route_files``,
    ``additional_files``, ``begin_s``, ``end_s``; ``sumo_options`` adds SUMO options, such as
    ``{"time-to-teleport": 300}``, but not those the environment sets itself). Every traffic light
    of the network is an agent (``signals``: only these; the others run their own programs), its
    phases the green phases of its program in the network, with yellow and all-red from ``timings``.
    ``id`` defaults to the configuration's (or network's) path; `register`
    needs an id like ``"my-junction-v0"``.
    """
    files = sumo_files(
        sumocfg, net_file=net_file, route_files=route_files, additional_files=additional_files,
        begin_s=begin_s, end_s=end_s, options=sumo_options,
    )  # fmt: skip
    net = read_net(files.net_file)
    programs = {tls: greens for tls, greens in program_green_states(net).items() if greens}
    if not programs:
        raise ConfigurationError(
            f"network {files.net_file} has no traffic light: there is no signal to control"
        )
    chosen = sorted(programs) if signals is None else list(dict.fromkeys(signals))
    unknown = [tls for tls in chosen if tls not in programs]
    if unknown or not chosen:
        raise ConfigurationError(
            f"signals {unknown or chosen} are not traffic lights of {files.net_file}; "
            f"it has {sorted(programs)}"
        )
    plans = tuple(SignalPlan.from_program(tls, programs[tls]) for tls in chosen)
    check_route_edges(files.route_files, {edge.getID() for edge in net.getEdges()})
    source = Path(sumocfg) if sumocfg is not None else files.net_file
    return Scenario(
        id=id or str(source),
        description=description or f"{source.name}: {len(plans)} signal(s), {files.duration_s} s of demand",
        plans=plans,
        timings=timings or Timings(),
        layout=layout or DetectorLayout(),
        files=files,
    )
