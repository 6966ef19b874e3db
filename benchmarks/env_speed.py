"""The ParallelEnv under random actions against a raw libsumo loop over the same network, demand,
detectors (every one read every second) and the very same signal timings (the env's decisions
replayed), so both simulate identical traffic; one simulated hour, or the scenario's window.

Run: ``python benchmarks/env_speed.py [--scenario ID_OR_SUMOCFG] [--repeats 5]`` (default: the
reference scenario at the 1700 volumes). Target: env / raw <= 1.3.
"""

from __future__ import annotations

import argparse
import statistics
import time

import libsumo
import numpy as np

import signal_marl
from signal_marl.simulation import sumo_binary


def overrides(scenario: signal_marl.Scenario, duration_s: int | None) -> dict:
    """The env's overrides: a built-in scenario's 1700 hour, a scenario of SUMO files' own routes."""
    demand = {} if scenario.files is not None else {"demand": "1700"}
    return {**demand, **({"duration_s": duration_s} if duration_s else {})}


def run_env(scenario, seed: int, duration_s: int | None):
    """Time one episode through the ParallelEnv; return its decisions and what the replay needs."""
    env = signal_marl.parallel_env(scenario, **overrides(scenario, duration_s))
    rng = np.random.default_rng(seed)
    decisions: dict[str, list[int]] = {agent: [] for agent in env.possible_agents}
    start = time.perf_counter()
    _, infos = env.reset(seed=seed)
    while env.agents:
        actions = {agent: int(rng.integers(2)) for agent in env.agents}
        for agent, action in actions.items():
            if infos[agent]["due"]:
                decisions[agent].append(action)
        _, _, _, _, infos = env.step(actions)
    elapsed = time.perf_counter() - start
    arrived = env._sim.api.simulation.getArrivedNumber(), env._sim.api.vehicle.getIDCount()
    env.close()
    return elapsed, decisions, env.sumo_seed, arrived


def run_raw(env: signal_marl.SignalParallelEnv, sumo_seed: int, decisions: dict[str, list[int]]):
    """The same episode as a bare loop: libsumo, every detector read, the same signal decisions."""
    files = env.scenario.files
    routes = [str(path) for path in files.route_files] if files else [str(env.route_file)]
    additional = (
        [*(str(path) for path in files.additional_files), str(env.detector_file)]
        if files
        else [str(env.detector_file)]
    )
    begin = files.begin_s if files else 0
    extra = files.sumo_args() if files else []
    defaults = {
        "--time-to-teleport": "-1",
        "--no-step-log": "true",
        "--no-warnings": "true",
        "--duration-log.disable": "true",
        "--collision.action": "none",
    }  # as the env starts SUMO
    start = time.perf_counter()
    libsumo.start([sumo_binary(), "-n", str(env.net_file), "-r", ",".join(routes), "-a", ",".join(additional),
                   "--seed", str(sumo_seed), "--begin", str(begin), "--step-length", "1",
                   *(arg for name, value in defaults.items() if name not in extra[::2]
                     for arg in (name, value)),
                   *extra])  # fmt: skip
    e2, e1 = libsumo.lanearea, libsumo.inductionloop
    loops, areas = e1.getIDList(), e2.getIDList()
    on_loop = dict.fromkeys(loops, ())
    controllers = env._controllers
    pending = {agent: iter(actions) for agent, actions in decisions.items()}
    for controller in controllers.values():
        controller.reset(0)
    writer = _Writer()
    total = 0.0
    for t in range(env.duration_s):
        for agent, controller in controllers.items():
            if controller.is_due(t):
                controller.decide(t, next(pending[agent], 0))
            controller.apply(t, writer)
        libsumo.simulationStep()
        for loop in loops:  # vehicles that reached the loop in this second
            now_on = e1.getLastStepVehicleIDs(loop)
            total += sum(v not in on_loop[loop] for v in now_on)
            on_loop[loop] = now_on
        for area in areas:
            total += e2.getLastStepHaltingNumber(area)
    arrived = libsumo.simulation.getArrivedNumber(), libsumo.vehicle.getIDCount()
    libsumo.close()
    return time.perf_counter() - start, arrived


class _Writer:
    def set_signal_state(self, tls_id: str, state: str) -> None:
        libsumo.trafficlight.setRedYellowGreenState(tls_id, state)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default="douglas-70th-v0", help="a registered id or a .sumocfg")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration-s", type=int, default=None, help="shorten the episode (default: whole)")
    args = parser.parse_args()
    scenario = signal_marl.spec(args.scenario)
    env_times, raw_times = [], []
    for seed in range(args.repeats):  # interleaved, so both see the same machine load
        env_s, decisions, sumo_seed, env_end = run_env(scenario, seed, args.duration_s)
        # A second env object, reset to the same seed, provides the identical files to replay.
        probe = signal_marl.parallel_env(scenario, **overrides(scenario, args.duration_s))
        probe.reset(seed=seed)
        probe._sim.close()
        raw_s, raw_end = run_raw(probe, sumo_seed, decisions)
        duration_s = probe.duration_s
        probe.close()
        if raw_end != env_end:  # the replay must simulate the very same traffic
            raise SystemExit(f"replay diverged: (arrived, in network) {raw_end} vs {env_end}")
        env_times.append(env_s)
        raw_times.append(raw_s)
    env_s, raw_s = statistics.median(env_times), statistics.median(raw_times)
    agents = len(scenario.plans)
    print(
        f"{duration_s} simulated s of {scenario.id} ({agents} signals), random actions, "
        f"median of {args.repeats}"
    )
    print(
        f"  raw libsumo loop + detectors : {raw_s:.3f} s wall  ({duration_s / raw_s:,.0f} sim-s per wall-s)"
    )
    print(
        f"  ParallelEnv                  : {env_s:.3f} s wall  ({duration_s / env_s:,.0f} sim-s per wall-s)"
    )
    print(f"  ratio env / raw              : {env_s / raw_s:.2f}  (target <= 1.3)")


if __name__ == "__main__":
    main()
