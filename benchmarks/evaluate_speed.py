"""Wall time of the full baseline evaluation: every baseline x three periods x ten seeds.

Run: ``python benchmarks/evaluate_speed.py [--seeds 0-9] [--workers 2]``. Target: under 4 minutes on
2 cores. For scale it also times bare SUMO (libsumo, its default fixed-time program, no detector
reads) over the same demand, once per (period, seed), times the number of baselines, in the same workers.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from signal_marl.controllers import BASELINES
from signal_marl.evaluation import evaluate, parse_seeds

SCENARIO = "douglas-70th-v0"
PERIODS = ("morning", "midday", "evening")


def raw_sumo(period: str, seed: int) -> float:
    """Seconds libsumo alone needs for the period's demand and seed (the env's own files)."""
    import libsumo

    import signal_marl
    from signal_marl.simulation import sumo_binary

    env = signal_marl.parallel_env(SCENARIO, demand=period)
    env.reset(seed=seed)
    route_text = env.route_file.read_text()
    net_file, sumo_seed, duration = env.net_file, env.sumo_seed, env.schedule.duration_s
    env.close()
    with tempfile.TemporaryDirectory() as folder:
        routes = Path(folder) / "routes.rou.xml"
        routes.write_text(route_text)
        start = time.perf_counter()
        libsumo.start([sumo_binary(), "-n", str(net_file), "-r", str(routes), "--seed", str(sumo_seed),
                       "--no-step-log", "true", "--no-warnings", "true",
                       "--time-to-teleport", "-1"])  # fmt: skip
        for _ in range(duration):
            libsumo.simulationStep()
        libsumo.close()
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    seeds = parse_seeds(args.seeds)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        result = evaluate("all", SCENARIO, "all", seeds, out_dir=Path(folder) / "eval", workers=args.workers)
        wall = time.perf_counter() - start
    assert not result.failures, result.failures
    pairs = [(p, s) for p in PERIODS for s in seeds]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
        raw = list(pool.map(raw_sumo, *zip(*pairs, strict=True)))
    raw_wall = (time.perf_counter() - start) * len(BASELINES)
    runs = len(result.runs)
    per_run = statistics.median(r.summary["wall_s"] for r in result.runs)
    simulated_h = sum(_hours(r.summary["period"]) for r in result.runs)
    print(f"{len(BASELINES)} controllers x {len(PERIODS)} periods x {len(seeds)} seeds = {runs} runs, "
          f"{simulated_h:.0f} simulated hours, {args.workers} workers")  # fmt: skip
    print(f"  evaluation wall time          : {wall:7.1f} s  (target < 240 s)")
    print(f"  median run (in its worker)    : {per_run:7.2f} s")
    per_controller = f"one run per period and seed x {len(BASELINES)}"
    print(f"  bare SUMO for the same work   : {raw_wall:7.1f} s  (sum of {per_controller})")
    print(f"  ratio evaluation / bare SUMO  : {wall / raw_wall:7.2f}")
    print(f"  bare SUMO per (period, seed)  : median {statistics.median(raw):.2f} s")


def _hours(period: str) -> int:
    return {"morning": 2, "midday": 2, "evening": 3}[period]


if __name__ == "__main__":
    main()
