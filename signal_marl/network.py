"""Build a scenario's ``.net.xml`` from its plain XML sources with netconvert, into a shared cache.

The cache key covers the sources' bytes, the netconvert options and the SUMO version, so an edit to a
source or a SUMO upgrade rebuilds. Builds run under a file lock and land with an atomic rename, so
several processes asking at once get one build and never see a half-written file. Each build records
its SHA-256 beside it: a cached network that no longer matches (truncated, edited) is rebuilt, with a
warning.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import xml.sax
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

from signal_marl.cache import cache_dir, cached_problem, file_lock, install_verified, warn_rebuilt
from signal_marl.errors import ConfigurationError, NetworkBuildError
from signal_marl.simulation import sumo_binary

NETCONVERT_OPTIONS = ("--no-turnarounds", "true", "--tls.discard-simple", "false")
_SOURCE_FLAGS = {
    ".nod.xml": "--node-files",
    ".edg.xml": "--edge-files",
    ".con.xml": "--connection-files",
    ".typ.xml": "--type-files",
    ".tll.xml": "--tllogic-files",
}


def networks_root() -> Path:
    """Folder holding every scenario's network sources (``networks/`` of the project)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "networks", here.parent / "networks"):
        if candidate.is_dir():
            return candidate
    raise NetworkBuildError(f"cannot find the networks/ folder next to {here}")


def _flag(path: Path) -> str:
    for suffix, flag in _SOURCE_FLAGS.items():
        if path.name.endswith(suffix):
            return flag
    raise NetworkBuildError(
        f"network source {path} has an unknown kind; expected one of {sorted(_SOURCE_FLAGS)}"
    )


def build_network(source_dir: Path, sources: Sequence[str]) -> Path:
    """Return the cached ``.net.xml`` built from ``sources`` (file names in ``source_dir``)."""
    paths = [Path(source_dir) / name for name in sources]
    digest = hashlib.sha256()
    digest.update(metadata.version("eclipse-sumo").encode())
    digest.update(repr(NETCONVERT_OPTIONS).encode())
    for path in paths:
        _flag(path)
        if not path.is_file():
            raise NetworkBuildError(f"network source {path} does not exist")
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    folder = cache_dir() / "networks" / f"{Path(source_dir).name}-{digest.hexdigest()[:16]}"
    net_file = folder / "net.net.xml"
    if cached_problem(net_file) is None:
        return net_file
    with file_lock(folder / ".lock"):
        problem = cached_problem(net_file)  # another process may have built it while we waited
        if problem is None:
            return net_file
        if problem not in ("is missing", "has no recorded digest"):  # the latter: an older version's
            warn_rebuilt(net_file, problem)
        tmp = folder / f".net.{os.getpid()}.tmp.net.xml"
        command = [sumo_binary("netconvert")]
        for path in paths:
            command += [_flag(path), str(path)]
        command += [*NETCONVERT_OPTIONS, "--output-file", str(tmp)]
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0 or not tmp.is_file():
            tmp.unlink(missing_ok=True)
            message = (result.stderr or result.stdout).strip()
            raise NetworkBuildError(
                f"netconvert could not build the network from {', '.join(map(str, paths))}:\n{message}"
            )
        install_verified(tmp, net_file)
    return net_file


APPROACH_REACH_M = 1000.0
"""How far upstream of a stop bar `signal_topologies` follows an approach's lanes."""


def imported_folder(net_file: Path) -> Path:
    """The cache folder for what is derived from a ready ``.net.xml`` (its detector files), keyed by
    the network's bytes."""
    digest = hashlib.sha256(Path(net_file).read_bytes()).hexdigest()[:16]
    folder = cache_dir() / "imported" / f"{Path(net_file).name.removesuffix('.net.xml')}-{digest}"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@dataclass(frozen=True)
class Link:
    """One signal-controlled connection: its SUMO link index and the lanes it joins."""

    index: int
    in_lane: str
    out_lane: str
    in_edge: str
    out_edge: str


@dataclass(frozen=True)
class SignalTopology:
    """The static layout of one signal (one or several joined nodes), read from the built network."""

    tls_id: str
    links: tuple[Link, ...]
    conflicts: frozenset[tuple[int, int]]
    """Pairs of link indices (low, high) whose movements cross or merge (SUMO's foes)."""
    lane_length_m: Mapping[str, float]
    lane_speed_m_s: Mapping[str, float]
    yields: frozenset[tuple[int, int]] = frozenset()
    """Pairs ``(a, b)`` of conflicting link indices where ``a`` yields to ``b`` when both are green
    (SUMO's response matrix: ``a``'s request is answered by ``b``)."""
    approaches: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Per incoming lane, the lanes from its stop bar upstream that every vehicle on them drives on
    to one of this signal's stop bars (the lane itself first; up to `APPROACH_REACH_M`, or to
    where the road begins, merges or leaves the approach). ``lane_length_m`` has each of them."""

    @property
    def in_lanes(self) -> tuple[str, ...]:
        """The signal's incoming lanes, in link-index order, each once."""
        return tuple(dict.fromkeys(link.in_lane for link in self.links))

    @property
    def out_lanes(self) -> tuple[str, ...]:
        """The signal's exit lanes, in link-index order, each once."""
        return tuple(dict.fromkeys(link.out_lane for link in self.links))

    @property
    def num_link_indices(self) -> int:
        """Length of the signal's SUMO link-state string."""
        return max(link.index for link in self.links) + 1

    def approach_length_m(self, lane: str) -> float:
        """The length of ``lane``'s approach: how far upstream of its stop bar detectors can go."""
        return sum(self.lane_length_m[member] for member in self.approaches.get(lane, (lane,)))


def read_net(net_file: Path) -> Any:
    """``net_file`` parsed by sumolib (without internal lanes): read once, query with the functions below.
    A file that is not well-formed XML is refused with `ConfigurationError`."""
    import sumolib

    try:
        return sumolib.net.readNet(str(net_file), withInternal=False, withPrograms=True)
    except xml.sax.SAXParseException as exc:
        raise ConfigurationError(
            f"network {net_file} is not valid XML ({exc.getMessage()} at line {exc.getLineNumber()}, "
            f"column {exc.getColumnNumber()}): give a whole SUMO .net.xml"
        ) from None


def read_topology(net_file: Path) -> dict[str, SignalTopology]:
    """Every traffic light of ``net_file`` with its links, conflict pairs and lane geometry."""
    return signal_topologies(read_net(net_file))


def signal_topologies(net: Any) -> dict[str, SignalTopology]:
    """Every traffic light of a parsed network (`read_net`); see `read_topology`."""
    result = {}
    for tls in sorted(net.getTrafficLights(), key=lambda t: t.getID()):
        links, junction_index = [], {}
        for in_lane, out_lane, index in sorted(tls.getConnections(), key=lambda c: c[2]):
            links.append(
                Link(index, in_lane.getID(), out_lane.getID(), in_lane.getEdge().getID(),
                     out_lane.getEdge().getID())
            )  # fmt: skip
            node = in_lane.getEdge().getToNode()
            connection = next(c for c in in_lane.getOutgoing() if c.getToLane() is out_lane)
            junction_index[index] = (node, node.getLinkIndex(connection))
        if not links:
            continue
        conflicts, yields = set(), set()
        for a, (node_a, ja) in junction_index.items():
            for b, (node_b, jb) in junction_index.items():
                if a == b or node_a is not node_b or ja < 0 or jb < 0:
                    continue
                if a < b and (node_a.areFoes(ja, jb) or node_a.areFoes(jb, ja)):
                    conflicts.add((a, b))
                if _responds(node_a, ja, jb):
                    yields.add((a, b))
        approaches = _approaches(net, [link.in_lane for link in links])
        lanes = {link.out_lane for link in links} | {lane for chain in approaches.values() for lane in chain}
        result[tls.getID()] = SignalTopology(
            tls.getID(),
            tuple(links),
            frozenset(conflicts),
            {lane: net.getLane(lane).getLength() for lane in sorted(lanes)},
            {lane: net.getLane(lane).getSpeed() for lane in sorted(lanes)},
            frozenset(yields),
            approaches,
        )
    return result


def _responds(node: Any, request: int, other: int) -> bool:
    """Whether link ``request`` of ``node`` yields to link ``other`` (SUMO's ``<request response>``)."""
    response = node._prohibits.get(request, "")  # sumolib keeps the response strings by request index
    return 0 <= other < len(response) and response[len(response) - other - 1] == "1"


def _approaches(net: Any, in_lanes: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """Each incoming lane's approach (see `SignalTopology.approaches`): a lane's one upstream
    lane is added while its connection is no signal's and every lane it feeds is on the approach."""
    chains = {lane: [net.getLane(lane)] for lane in dict.fromkeys(in_lanes)}
    members = {lane for lane in chains}
    growing = True
    while growing:
        growing = False
        for chain in chains.values():
            if sum(lane.getLength() for lane in chain) >= APPROACH_REACH_M:
                continue
            upstream = chain[-1].getIncomingConnections()
            if len(upstream) != 1 or upstream[0].getTLSID():
                continue
            before = upstream[0].getFromLane()
            fed = {c.getToLane().getID() for c in before.getOutgoing()}
            if before in chain or not fed <= members:
                continue
            chain.append(before)
            members.add(before.getID())
            growing = True
    return {lane: tuple(member.getID() for member in chain) for lane, chain in chains.items()}


def lane_counts(net: Any) -> dict[str, int]:
    """Lanes of every (non-internal) edge of a parsed network (`read_net`)."""
    return {edge.getID(): edge.getLaneNumber() for edge in net.getEdges()}


class ProgramPhase(NamedTuple):
    """A green phase of a network's own signal program: its index there, state and duration."""

    index: int
    state: str
    duration_s: float


def program_green_states(net: Any) -> dict[str, tuple[ProgramPhase, ...]]:
    """Per traffic light, the green phases of its first program in the network. A green phase shows
    some green (``G`` or ``g``) and no yellow; a state that repeats is kept once (its first)."""
    result = {}
    for tls in net.getTrafficLights():
        programs = list(tls.getPrograms().values())
        if not programs:
            continue
        greens: dict[str, ProgramPhase] = {}
        for index, phase in enumerate(programs[0].getPhases()):
            state = phase.state
            if any(c in state for c in "Gg") and not any(c in state for c in "yYu"):
                greens.setdefault(state, ProgramPhase(index, state, float(phase.duration)))
        result[tls.getID()] = tuple(greens.values())
    return result
