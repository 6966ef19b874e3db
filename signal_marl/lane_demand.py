"""Each signal's demand per incoming lane (veh/h), for the baselines that time greens from volumes:
the movement volumes of a scenario's routes (or of its route files) shared among the lanes serving
each movement."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from signal_marl.demand import DemandSchedule, Route
from signal_marl.network import SignalTopology

EdgeCounts = dict[str | tuple[str, str], float]
"""Vehicles per hour over each edge (keyed by its id) and from each edge to the next on their routes
(keyed ``(edge, next_edge)``)."""


def route_counts(schedule: DemandSchedule, routes: Sequence[Route]) -> list[EdgeCounts]:
    """Per hour block of ``schedule``, the counts its routes' volumes put on each edge and edge pair."""
    blocks = []
    for block in schedule.blocks:
        counts: EdgeCounts = {}
        for route in routes:
            for key in (*route.edges, *itertools.pairwise(route.edges)):
                counts[key] = counts.get(key, 0.0) + block[route.name]
        blocks.append(counts)
    return blocks


def lane_volumes(
    blocks: Sequence[EdgeCounts],
    topology: SignalTopology,
    lanes: Sequence[str],
    lanes_per_edge: Mapping[str, int],
) -> np.ndarray:
    """One signal's demand, shape ``(blocks, lanes)``: each movement's volume (from the lane's edge to
    an edge it turns into) shared by the edge's lanes that serve it; what the counts do not route (a
    trip's unrouted stretch) shared by all the edge's lanes."""
    edge_of = {link.in_lane: link.in_edge for link in topology.links}
    serving: dict[tuple[str, str], set[str]] = {}
    for link in topology.links:
        serving.setdefault((link.in_edge, link.out_edge), set()).add(link.in_lane)
    moves_of = {edge: [m for m in serving if m[0] == edge] for edge in edge_of.values()}
    volumes = np.zeros((len(blocks), len(lanes)))
    for h, block in enumerate(blocks):
        for i, lane in enumerate(lanes):
            edge = edge_of[lane]
            moves = moves_of[edge]
            routed = sum(block.get(m, 0.0) for m in moves)
            rest = max(0.0, block.get(edge, 0.0) - routed) / lanes_per_edge.get(edge, 1)
            shares = (block.get(m, 0.0) / len(serving[m]) for m in moves if lane in serving[m])
            volumes[h, i] = rest + sum(shares)
    return volumes


class TripRouter:
    """Routes a trip given by its stops (from, via, to edges) as SUMO routes a trip without a route:
    the fastest path at free flow on ``net`` (a parsed sumolib network); each trip's once."""

    def __init__(self, net: Any) -> None:
        self._net = net
        self._routes: dict[tuple[str, ...], list[str]] = {}  # by stops: trips share their ends

    def __call__(self, stops: Sequence[str]) -> list[str]:
        key = tuple(stops)
        if key not in self._routes:
            edges = [stops[0]]
            for start, end in itertools.pairwise(stops):
                try:
                    path, _ = self._net.getFastestPath(self._net.getEdge(start), self._net.getEdge(end))
                except KeyError:
                    path = None
                edges += [edge.getID() for edge in path[1:]] if path else [end]
            self._routes[key] = edges
        return self._routes[key]
