"""Counts between the loops after vehicles vanish between them (the probe of issue #38): 22 vehicles
taken out of the zones between the advance and stop-bar loops mid-episode, then the loops' count of
each lane (``infos["in_zone_veh"]``) against the vehicles truly there, right after and 1,900 s later.
The signal changes every 8th decision, whatever the readings, so the traffic does not depend on them.

Run: ``python benchmarks/vanishing_vehicles.py [--demand 1700] [--at 1500] [--seed 0]``.
"""

from __future__ import annotations

import argparse

import signal_marl
from signal_marl.simulation import lane_length

REMOVED = 22
LATER_S = 1900


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demand", default="1700")
    parser.add_argument("--at", type=int, default=1500, help="when the vehicles vanish (s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = signal_marl.parallel_env("douglas-70th-v0", demand=args.demand)
    sim = env._sim  # the probe edits the running simulation
    info = env.reset(seed=args.seed)[1]["C"]
    lanes = env.sensor_lanes["C"]
    starts = [lane_length(lane) - d for lane, d in zip(lanes, env.advance_m["C"], strict=True)]

    def between_loops() -> list[list[str]]:
        return [[v for v, at in sim.lane_vehicles(lane).items() if at >= start]
                for lane, start in zip(lanes, starts, strict=True)]  # fmt: skip

    def step() -> dict:
        step.count += 1
        return env.step({"C": int(step.count % 8 == 0)})[4]["C"]

    step.count = 0
    while info["time_s"] < args.at:
        info = step()
    vanishing = [v for vehicles in between_loops() for v in vehicles][:REMOVED]
    sim.remove_vehicles(vanishing)
    removed_at = info["time_s"]
    print(f"t = {removed_at:.0f} s: {len(vanishing)} vehicles removed between the loops of {lanes}")
    for wait_s in (0, 60, LATER_S):
        while info["time_s"] < removed_at + wait_s:
            info = step()
        truth = [len(vehicles) for vehicles in between_loops()]
        print(
            f"t = {info['time_s']:.0f} s (+{info['time_s'] - removed_at:.0f} s): loops count "
            f"{info['in_zone_veh'].astype(int).tolist()}, truly there {truth}"
        )
    env.close()


if __name__ == "__main__":
    main()
