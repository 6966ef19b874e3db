"""A scenario's own SUMO files: a ready ``.net.xml``, its demand (route, trip or flow files), its time
window and extra SUMO options, read from a ``.sumocfg`` or given one by one, and checked before any
simulation starts."""

from __future__ import annotations

import itertools
import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from signal_marl.errors import ConfigurationError

ROUTE_FILES_DEMAND = "routes"
"""The one demand of a scenario built from SUMO files: its own route files over its time window."""

OWNED_OPTIONS = {
    "net-file": "give the network as net_file",
    "route-files": "give the demand as route_files",
    "additional-files": "give them as additional_files",
    "configuration-file": "give the .sumocfg as sumocfg",
    "begin": "give the window as begin_s",
    "end": "give the window as end_s (the duration_s override shortens an episode)",
    "step-length": "the environment steps 1 s",
    "seed": "the environment's seed draws SUMO's (reset(seed=...))",
    "remote-port": "the environment starts SUMO itself",
    "max-depart-delay": "use the max_insertion_delay_s override",
    "tripinfo-output": "use the output_dir override",
    "statistic-output": "use the output_dir override",
    "error-log": "the environment reads SUMO's errors itself",
}
"""SUMO options the environment sets itself, with what to do instead; refused as extra options."""
_SHORT_OPTIONS = {"n": "net-file", "r": "route-files", "a": "additional-files", "c": "configuration-file",
                  "b": "begin", "e": "end"}  # fmt: skip
_OUTPUTS = ("output", "report")
"""Sections of a ``.sumocfg`` whose options (SUMO's outputs and logs) are left out, with a warning."""


@dataclass(frozen=True)
class SumoFiles:
    """What a scenario built from SUMO files simulates: paths are absolute, times whole seconds."""

    net_file: Path
    route_files: tuple[Path, ...]
    begin_s: int
    end_s: int
    additional_files: tuple[Path, ...] = ()
    options: tuple[tuple[str, str], ...] = ()
    """Extra SUMO options as ``(name, value)`` pairs (``("time-to-teleport", "300")``)."""

    @property
    def duration_s(self) -> int:
        """The window's length in simulated seconds (end - begin)."""
        return self.end_s - self.begin_s

    def sumo_args(self) -> list[str]:
        """The extra options as SUMO command-line arguments."""
        return [arg for name, value in self.options for arg in (f"--{name}", value)]


def sumo_option_name(name: str) -> str:
    """An option's long name without dashes (``"-b"`` -> ``"begin"``)."""
    bare = str(name).lstrip("-")
    return _SHORT_OPTIONS.get(bare, bare)


def checked_options(
    options: Mapping[str, object] | Iterable[tuple[str, object]],
) -> tuple[tuple[str, str], ...]:
    """Extra SUMO options as ``(name, value)`` pairs; an option the environment owns is refused with
    what to do instead."""
    pairs = options.items() if isinstance(options, Mapping) else options
    result = []
    for name, value in pairs:
        bare = sumo_option_name(name)
        if not bare:
            raise ConfigurationError(f"SUMO option {name!r} has no name")
        if bare in OWNED_OPTIONS:
            raise ConfigurationError(f"SUMO option {name!r} is set by the environment: {OWNED_OPTIONS[bare]}")
        text = ("true" if value else "false") if isinstance(value, bool) else str(value)
        result.append((bare, text))
    return tuple(result)


def _whole_seconds(name: str, value: object, where: str) -> int:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigurationError(f"{where}: {name} must be a number of seconds, got {value!r}") from None
    if not math.isfinite(number) or number != int(number) or number < 0:
        raise ConfigurationError(f"{where}: {name} must be a whole number of seconds >= 0, got {value!r}")
    return int(number)


def read_sumocfg(path: Path) -> tuple[dict[str, str], Path]:
    """The options of a ``.sumocfg`` (long names -> values) and the folder its paths are relative to."""
    path = Path(path).expanduser().resolve()
    if not path.is_file():
        raise ConfigurationError(f"SUMO configuration {path} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigurationError(f"SUMO configuration {path} is not valid XML: {exc}") from None
    options, left_out = {}, []
    for section in root:
        for option in section:
            if "value" not in option.attrib:
                continue
            if section.tag in _OUTPUTS:
                left_out.append(option.tag)
                continue
            options[option.tag] = option.attrib["value"]
    if left_out:
        warnings.warn(
            f"{path}: leaving out its output and report options {left_out} (evaluation writes its own)",
            stacklevel=3,
        )
    return options, path.parent


def _paths(text: str, folder: Path, kind: str, where: str) -> tuple[Path, ...]:
    paths = []
    for name in (part.strip() for part in text.replace(";", ",").split(",")):
        if not name:
            continue
        path = (folder / name).expanduser().resolve()
        if not path.is_file():
            raise ConfigurationError(f"{where}: {kind} {path} does not exist")
        paths.append(path)
    return tuple(paths)


def sumo_files(
    sumocfg: Path | str | None = None,
    *,
    net_file: Path | str | None = None,
    route_files: Sequence[Path | str] = (),
    additional_files: Sequence[Path | str] = (),
    begin_s: int | None = None,
    end_s: int | None = None,
    options: Mapping[str, object] | None = None,
) -> SumoFiles:
    """`SumoFiles` from a ``.sumocfg`` and/or files given one by one (which replace the
    configuration's). The ``.sumocfg``'s other options are kept as extra options; one that sets a
    step length other than 1 s is refused, and one that sets a seed is left out with a warning (the
    environment's seed draws SUMO's)."""
    configured: dict[str, str] = {}
    folder = Path.cwd()
    where = "scenario"
    if sumocfg is not None:
        configured, folder = read_sumocfg(Path(sumocfg))
        where = str(Path(sumocfg).expanduser().resolve())
    step = configured.pop("step-length", None)
    if step is not None and float(step) != 1.0:
        raise ConfigurationError(
            f"{where} sets a step length of {step} s; the environment steps 1 s (its signals and detectors "
            "count whole seconds): remove step-length from the configuration"
        )
    if configured.pop("seed", None) is not None:
        warnings.warn(
            f"{where} sets a seed; the environment's seed wins (reset(seed=...) draws SUMO's)", stacklevel=2
        )
    net_text = configured.pop("net-file", None)
    routes_text = configured.pop("route-files", None)
    additional_text = configured.pop("additional-files", None)
    begin_text, end_text = configured.pop("begin", None), configured.pop("end", None)
    for owned in [name for name in configured if name in OWNED_OPTIONS]:
        warnings.warn(f"{where}: leaving out {owned!r}: {OWNED_OPTIONS[owned]}", stacklevel=2)
        del configured[owned]
    if net_file is not None:
        nets = _paths(str(net_file), Path.cwd(), "network", where)
    elif net_text is not None:
        nets = _paths(net_text, folder, "network", where)
    else:
        raise ConfigurationError(f"{where}: no network; give net_file or a .sumocfg with a net-file")
    if len(nets) != 1:
        raise ConfigurationError(f"{where}: expected one network file, got {[str(n) for n in nets]}")
    if route_files:
        routes = tuple(p for r in route_files for p in _paths(str(r), Path.cwd(), "route file", where))
    elif routes_text is not None:
        routes = _paths(routes_text, folder, "route file", where)
    else:
        raise ConfigurationError(f"{where}: no demand; give route_files or a .sumocfg with route-files")
    if additional_files:
        extra = tuple(
            p for a in additional_files for p in _paths(str(a), Path.cwd(), "additional file", where)
        )
    else:
        extra = _paths(additional_text, folder, "additional file", where) if additional_text else ()
    begin = _whole_seconds("begin", begin_s if begin_s is not None else begin_text or 0, where)
    if end_s is None and end_text is None:
        raise ConfigurationError(f"{where}: no end time; give end_s or a .sumocfg with an end")
    end = _whole_seconds("end", end_s if end_s is not None else end_text, where)
    if end <= begin:
        raise ConfigurationError(f"{where}: the window ends at {end} s, not after its begin at {begin} s")
    pairs = checked_options({**configured, **(options or {})})
    return SumoFiles(nets[0], routes, begin, end, extra, pairs)


_ROUTE_ELEMENTS = {"route": ("edges",), "trip": ("from", "to", "via"), "flow": ("from", "to", "via"),
                   "vehicle": ("from", "to", "via")}  # fmt: skip


def route_edges(route_files: Sequence[Path]) -> dict[str, tuple[Path, str]]:
    """Every edge the route files name, with the first file and element naming it."""
    named: dict[str, tuple[Path, str]] = {}
    for path in route_files:
        try:
            for _, element in ET.iterparse(path):
                for attribute in _ROUTE_ELEMENTS.get(element.tag, ()):
                    for edge in element.attrib.get(attribute, "").split():
                        named.setdefault(edge, (path, element.tag))
                element.clear()
        except ET.ParseError as exc:
            raise ConfigurationError(f"route file {path} is not valid XML: {exc}") from None
    return named


def check_route_edges(route_files: Sequence[Path], edges: set[str]) -> None:
    """Refuse route files naming an edge the network lacks (SUMO would stop on the first vehicle)."""
    unknown = {edge: where for edge, where in route_edges(route_files).items() if edge not in edges}
    if unknown:
        shown = sorted(unknown)[:5]
        path, element = unknown[shown[0]]
        raise ConfigurationError(
            f"route file {path} names edges the network does not have: {shown}"
            f"{' and more' if len(unknown) > 5 else ''} (first in a <{element}>)"
        )


def _flow_times(flow: ET.Element, window: tuple[int, int]) -> list[float]:
    """The departure times of a ``<flow>``'s vehicles (evenly spread: the count is what matters)."""
    begin = float(flow.get("begin", window[0]))
    end = float(flow.get("end", window[1]))
    span = max(end - begin, 0.0)
    if "number" in flow.attrib:
        count = int(float(flow.get("number")))
    elif "vehsPerHour" in flow.attrib:
        count = round(float(flow.get("vehsPerHour")) * span / 3600)
    elif "period" in flow.attrib:
        period = flow.get("period")
        rate = float(period[4:-1]) if period.startswith("exp(") else 1 / max(float(period), 1e-9)
        count = round(rate * span)
    elif "probability" in flow.attrib:
        count = round(float(flow.get("probability")) * span)
    else:
        count = 0
    return [begin + span * (k + 0.5) / max(count, 1) for k in range(count)]


def edge_volumes_veh_h(
    route_files: Sequence[Path],
    begin_s: int,
    end_s: int,
    route_trip: Callable[[Sequence[str]], Sequence[str]] | None = None,
) -> list[dict[str | tuple[str, str], float]]:
    """Per hour of the window (the last, if shorter, scaled to an hour), the vehicles per hour the
    route files send over each edge (keyed by its id) and from each edge to the next on their routes
    (keyed ``(edge, next_edge)``): what a traffic engineer's counts would give Webster's method. A trip
    without a route takes the route ``route_trip(stops)`` gives for its from, via and to edges (as
    SUMO routes it: the fastest path), or, without ``route_trip``, counts on those edges only."""
    hours = max(1, math.ceil((end_s - begin_s) / 3600))
    counts: list[dict[str | tuple[str, str], float]] = [{} for _ in range(hours)]
    named_routes: dict[str, list[str]] = {}
    for path in route_files:
        root = ET.parse(path).getroot()
        for route in root.iter("route"):
            if "id" in route.attrib:
                named_routes[route.get("id")] = route.get("edges", "").split()
        for element in root:
            if element.tag not in ("vehicle", "trip", "flow"):
                continue
            nested = element.find("route")
            if nested is not None:
                edges = nested.get("edges", "").split()
            elif "route" in element.attrib:
                edges = named_routes.get(element.get("route"), [])
            else:
                edges = [element.get("from", ""), *element.get("via", "").split(), element.get("to", "")]
                if route_trip is not None and all(edges):
                    edges = list(route_trip(edges))
            routed = nested is not None or "route" in element.attrib or route_trip is not None
            if element.tag == "flow":
                times = _flow_times(element, (begin_s, end_s))
            else:
                depart = element.get("depart", str(begin_s))
                times = [float(depart)] if depart.replace(".", "", 1).isdigit() else [float(begin_s)]
            for time_s in times:
                if begin_s <= time_s < end_s:
                    block = counts[int((time_s - begin_s) // 3600)]
                    for edge in dict.fromkeys(e for e in edges if e):
                        block[edge] = block.get(edge, 0.0) + 1.0
                    if routed:
                        for movement in dict.fromkeys(itertools.pairwise(edges)):
                            block[movement] = block.get(movement, 0.0) + 1.0
    last_s = (end_s - begin_s) - 3600 * (hours - 1)
    if last_s < 3600:
        counts[-1] = {edge: n * 3600 / last_s for edge, n in counts[-1].items()}
    return counts
