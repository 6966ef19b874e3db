"""Command line: ``signal-marl run`` simulates a scenario under a built-in policy and prints statistics."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np

from signal_marl.environment import parallel_env
from signal_marl.errors import SignalMarlError
from signal_marl.policies import GreedyQueuePolicy
from signal_marl.registry import registered_ids

POLICIES = ("greedy", "random", "keep")


def _run(args: argparse.Namespace) -> int:
    env = parallel_env(args.scenario, demand=args.demand, backend=args.backend, sensors=args.sensors)
    try:
        start = time.perf_counter()
        observations, infos = env.reset(seed=args.seed)
        greedy = GreedyQueuePolicy(env.phase_lanes)
        rng = np.random.default_rng(args.seed)
        totals = {a: {"reward": 0.0, "queue": [], "discharged": 0.0, "changes": 0} for a in env.agents}
        while env.agents:
            if args.policy == "greedy":
                actions = greedy(observations, infos)
            elif args.policy == "random":
                actions = {a: int(rng.integers(2)) for a in env.agents}
            else:
                actions = dict.fromkeys(env.agents, 0)
            for agent, action in actions.items():
                totals[agent]["changes"] += int(action == 1 and infos[agent]["due"] > 0)
            observations, rewards, _, _, infos = env.step(actions)
            for agent, info in infos.items():
                totals[agent]["reward"] += rewards[agent]
                totals[agent]["discharged"] += info["discharged_veh"]
                if info["due"] or not env.agents:
                    totals[agent]["queue"].append(info["queue_veh"])
        wall = time.perf_counter() - start
        simulated = env.time_s
    finally:
        env.close()
    print(
        f"{args.scenario}  demand={args.demand}  policy={args.policy}  seed={args.seed}  "
        f"sensors={args.sensors}"
    )
    print(f"simulated {simulated} s in {wall:.2f} s wall ({simulated / wall:,.0f} x real time)")
    print(f"{'signal':<8}{'return':>12}{'mean queue (veh)':>18}{'discharged (veh)':>18}{'phase changes':>15}")
    for agent, t in totals.items():
        print(
            f"{agent:<8}{t['reward']:>12.1f}{np.mean(t['queue']):>18.2f}{t['discharged']:>18.0f}{t['changes']:>15d}"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="signal-marl", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="simulate a scenario under a built-in policy and print statistics")
    run.add_argument("--scenario", default="douglas-70th-v0", help=f"one of {registered_ids()}")
    run.add_argument(
        "--demand", default="evening", help="train, a period (morning/midday/evening) or an hour"
    )
    run.add_argument("--policy", default="greedy", choices=POLICIES)
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--sensors", default="detector", choices=("detector", "oracle"))
    run.add_argument("--backend", default="libsumo", choices=("libsumo", "traci"))
    run.set_defaults(handler=_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except SignalMarlError as exc:
        print(f"signal-marl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
