"""How far the detector readings are from ground truth on a network with multi-lane approaches, lane
changes and overtaking: the same episode (pre-timed control, whose actions do not depend on the
readings, so the traffic is identical) read through the loops (``sensors="detector"``) and through
every vehicle on the lanes (``sensors="oracle"``), compared reading by reading at every decision.

Run: ``python benchmarks/sensor_accuracy.py [--scenario ID_OR_SUMOCFG] [--seeds 0-2]``.
"""

from __future__ import annotations

import argparse

import numpy as np

import signal_marl
from signal_marl.controllers import make_controller
from signal_marl.evaluation import parse_seeds
from signal_marl.runner import controller_context


def readings(scenario, sensors: str, seed: int, duration_s: int | None) -> dict[str, np.ndarray]:
    """Per reading, the values of every lane at every step of one pre-timed episode."""
    controller = make_controller("pretimed")
    env = signal_marl.parallel_env(
        scenario, sensors=sensors, observation="extended", timings=scenario.timings.for_agent(1, False),
        **({"duration_s": duration_s} if duration_s else {}),
    )  # fmt: skip
    observations, infos = env.reset(seed=seed)
    controller.reset(controller_context(env, seed))
    rows: dict[str, list[np.ndarray]] = {"travel_time_s": [], "queue": [], "in_zone": []}
    layouts = {agent: {e.name: e for e in env.observation_layout(agent)} for agent in env.possible_agents}
    while env.agents:
        observations, _, _, _, infos = env.step(controller.act(observations, infos))
        for agent, observation in observations.items():
            if infos[agent]["due"]:
                for name in rows:
                    entry = layouts[agent][name]
                    rows[name].append(observation[entry.start : entry.stop])
    env.close()
    return {name: np.concatenate(values) for name, values in rows.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default="douglas-70th-v0", help="a registered id or a .sumocfg")
    parser.add_argument("--seeds", default="0-2")
    parser.add_argument("--duration-s", type=int, default=None)
    args = parser.parse_args()
    scenario = signal_marl.spec(args.scenario)
    detector = {"travel_time_s": [], "queue": [], "in_zone": []}
    oracle = {name: [] for name in detector}
    for seed in parse_seeds(args.seeds):
        for target, sensors in ((detector, "detector"), (oracle, "oracle")):
            for name, values in readings(scenario, sensors, seed, args.duration_s).items():
                target[name].append(values)
    print(f"{scenario.id}: detector against oracle readings per lane and decision, seeds {args.seeds}")
    print("  reading          oracle mean   detector mean   mean abs error   correlation")
    for name in detector:
        d, o = np.concatenate(detector[name]), np.concatenate(oracle[name])
        correlation = np.corrcoef(d, o)[0, 1] if d.std() and o.std() else float("nan")
        error = np.abs(d - o).mean()
        print(f"  {name:<15}  {o.mean():>11.2f}   {d.mean():>13.2f}   {error:>14.2f}   {correlation:>11.3f}")


if __name__ == "__main__":
    main()
