"""Build a scenario's ``.net.xml`` from its plain XML sources with netconvert, into a shared cache.

The cache key covers the sources' bytes, the netconvert options and the SUMO version, so an edit to a
source or a SUMO upgrade rebuilds. Builds run under a file lock and land with an atomic rename, so
several processes asking at once get one build and never see a half-written file.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from signal_marl.cache import cache_dir, file_lock
from signal_marl.errors import NetworkBuildError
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
    if net_file.is_file():
        return net_file
    with file_lock(folder / ".lock"):
        if net_file.is_file():  # another process built it while we waited
            return net_file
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
        os.replace(tmp, net_file)
    return net_file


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
    """The static layout of one signalised node, read from the built network."""

    tls_id: str
    links: tuple[Link, ...]
    conflicts: frozenset[tuple[int, int]]
    """Pairs of link indices (low, high) that must never be green together."""
    lane_length_m: Mapping[str, float]
    lane_speed_m_s: Mapping[str, float]

    @property
    def in_lanes(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(link.in_lane for link in self.links))

    @property
    def out_lanes(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(link.out_lane for link in self.links))


def read_net(net_file: Path) -> Any:
    """``net_file`` parsed by sumolib (without internal lanes): read once, query with the functions below."""
    import sumolib

    return sumolib.net.readNet(str(net_file), withInternal=False)


def read_topology(net_file: Path) -> dict[str, SignalTopology]:
    """Every traffic light of ``net_file`` with its links, conflict pairs and lane geometry."""
    return signal_topologies(read_net(net_file))


def signal_topologies(net: Any) -> dict[str, SignalTopology]:
    """Every traffic light of a parsed network (:func:`read_net`); see :func:`read_topology`."""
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
        conflicts = set()
        for a, (node_a, ja) in junction_index.items():
            for b, (node_b, jb) in junction_index.items():
                if a < b and node_a is node_b and (node_a.areFoes(ja, jb) or node_a.areFoes(jb, ja)):
                    conflicts.add((a, b))
        lanes = {lane for link in links for lane in (link.in_lane, link.out_lane)}
        result[tls.getID()] = SignalTopology(
            tls.getID(),
            tuple(links),
            frozenset(conflicts),
            {lane: net.getLane(lane).getLength() for lane in sorted(lanes)},
            {lane: net.getLane(lane).getSpeed() for lane in sorted(lanes)},
        )
    return result


def lane_counts(net: Any) -> dict[str, int]:
    """Lanes of every (non-internal) edge of a parsed network (:func:`read_net`)."""
    return {edge.getID(): edge.getLaneNumber() for edge in net.getEdges()}
