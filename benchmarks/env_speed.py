"""One simulated hour of the reference scenario at the 1700 volumes: the ParallelEnv under random
actions against a raw libsumo loop over the same network, demand, detectors (all read every second)
and the very same signal timings (the env's decisions replayed), so both simulate identical traffic.

Run: ``python benchmarks/env_speed.py [--repeats 5]``. Target: env / raw <= 1.3.
"""

from __future__ import annotations

import argparse
import statistics
import time

import libsumo
import numpy as np

import signal_marl
from signal_marl.signals import SignalController
from signal_marl.simulation import sumo_binary

SCENARIO = "douglas-70th-v0"


def run_env(seed: int) -> tuple[float, list[int], int, float]:
    """Time one hour through the ParallelEnv; return the decisions taken and what the replay needs."""
    env = signal_marl.parallel_env(SCENARIO, demand="1700")
    rng = np.random.default_rng(seed)
    decisions = []
    start = time.perf_counter()
    discharged = 0.0
    _, infos = env.reset(seed=seed)
    while env.agents:
        action = int(rng.integers(2))
        if infos["C"]["due"]:
            decisions.append(action)
        _, _, _, _, infos = env.step({"C": action})
        discharged += infos["C"]["discharged_veh"]
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed, decisions, env.sumo_seed, discharged


def run_raw(env: signal_marl.SignalParallelEnv, sumo_seed: int, decisions: list[int]) -> tuple[float, float]:
    """The same hour as a bare loop: libsumo, the same detector reads, the same signal decisions."""
    route_file = env.route_file
    lanes = env.sensor_lanes["C"]
    controller: SignalController = env._controllers["C"]
    writer = _Writer()
    start = time.perf_counter()
    libsumo.start([sumo_binary(), "-n", str(env.net_file), "-r", str(route_file),
                   "-a", str(env.detector_file),
                   "--seed", str(sumo_seed), "--begin", "0", "--step-length", "1", "--time-to-teleport", "-1",
                   "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
                   "--collision.action", "warn"])  # fmt: skip
    e2, e1 = libsumo.lanearea, libsumo.inductionloop
    controller.reset(0)
    pending = iter(decisions)
    total = discharged = 0.0
    loops = {lane: (f"adv_{lane}", f"sb_{lane}", f"dis_{lane}") for lane in lanes}
    on_loop = {loop: () for ids in loops.values() for loop in ids}
    for t in range(3600):
        if controller.is_due(t):
            controller.decide(t, next(pending, 0))
        controller.apply(t, writer)
        libsumo.simulationStep()
        for lane in lanes:
            for loop in loops[lane]:  # vehicles that reached the loop in this second
                now_on = e1.getLastStepVehicleIDs(loop)
                entered = sum(v not in on_loop[loop] for v in now_on)
                on_loop[loop] = now_on
                if loop.startswith("dis_"):
                    discharged += entered
                else:
                    total += entered
            total += e2.getLastStepHaltingNumber(f"q_{lane}")
    libsumo.close()
    return time.perf_counter() - start, discharged


class _Writer:
    def set_signal_state(self, tls_id: str, state: str) -> None:
        libsumo.trafficlight.setRedYellowGreenState(tls_id, state)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    env_times, raw_times = [], []
    for seed in range(args.repeats):  # interleaved, so both see the same machine load
        env_s, decisions, sumo_seed, env_discharged = run_env(seed)
        # A second env object, reset to the same seed, provides the identical route file to replay.
        probe = signal_marl.parallel_env(SCENARIO, demand="1700")
        probe.reset(seed=seed)
        probe._sim.close()
        raw_s, raw_discharged = run_raw(probe, sumo_seed, decisions)
        probe.close()
        if raw_discharged != env_discharged:  # the replay must simulate the very same traffic
            raise SystemExit(f"replay diverged: {raw_discharged} vs {env_discharged} vehicles discharged")
        env_times.append(env_s)
        raw_times.append(raw_s)
    env_s, raw_s = statistics.median(env_times), statistics.median(raw_times)
    print(f"one simulated hour, {SCENARIO} @ 1700 volumes, random actions, median of {args.repeats}")
    print(f"  raw libsumo loop + detectors : {raw_s:.3f} s wall  ({3600 / raw_s:,.0f} sim-s per wall-s)")
    print(f"  ParallelEnv                  : {env_s:.3f} s wall  ({3600 / env_s:,.0f} sim-s per wall-s)")
    print(f"  ratio env / raw              : {env_s / raw_s:.2f}  (target <= 1.3)")


if __name__ == "__main__":
    main()
