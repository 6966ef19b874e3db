"""Cost per agent-decision as the number of signals grows: grids of 1, 4, 9, 25 and 100 signals
under random actions, each timed through the ParallelEnv and as a raw libsumo loop over the same
network, demand, detectors and signal decisions (``env_speed.py``'s replay).

Run: ``python benchmarks/scale.py [--sizes 1,2,3,5,10] [--duration-s 600] [--repeats 3]``.
Prints, per grid, the wall time per agent-decision and the env / raw libsumo ratio (medians).
"""

from __future__ import annotations

import argparse
import statistics

from env_speed import overrides, run_env, run_raw

import signal_marl


def measure(scenario_id: str, duration_s: int, repeats: int) -> tuple[float, float, int]:
    """Median env and raw wall times over ``repeats`` seeds, and the agent-decisions of one episode."""
    scenario = signal_marl.spec(scenario_id)
    env_times, raw_times, decisions_made = [], [], []
    for seed in range(repeats):  # interleaved, so both see the same machine load
        env_s, decisions, sumo_seed, env_end = run_env(scenario, seed, duration_s)
        probe = signal_marl.parallel_env(scenario, **overrides(scenario, duration_s))
        probe.reset(seed=seed)
        probe._sim.close()
        raw_s, raw_end = run_raw(probe, sumo_seed, decisions)
        probe.close()
        if raw_end != env_end:
            raise SystemExit(f"{scenario_id}: replay diverged: (arrived, in network) {raw_end} vs {env_end}")
        env_times.append(env_s)
        raw_times.append(raw_s)
        decisions_made.append(sum(len(d) for d in decisions.values()))
    return statistics.median(env_times), statistics.median(raw_times), int(statistics.median(decisions_made))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="1,2,3,5,10", help="grid sides (a side of n gives n x n signals)")
    parser.add_argument("--duration-s", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{args.duration_s} simulated s at the 1700 volumes, random actions, medians of {args.repeats}")
    header = ("scenario", "signals", "decisions", "env s", "raw s", "ms/decision", "env/raw")
    print(f"{header[0]:<15} " + " ".join(f"{h:>{max(len(h), 7)}}" for h in header[1:]))
    for side in (int(s) for s in args.sizes.split(",")):
        scenario_id = f"grid-{side}x{side}-v0"
        env_s, raw_s, decisions = measure(scenario_id, args.duration_s, args.repeats)
        print(
            f"{scenario_id:<15} {side * side:>7} {decisions:>9} {env_s:>7.2f} {raw_s:>7.2f} "
            f"{1000 * env_s / decisions:>11.3f} {env_s / raw_s:>7.2f}"
        )


if __name__ == "__main__":
    main()
