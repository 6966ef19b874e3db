"""What detector faults cost: one simulated hour of the reference scenario at the 1700 volumes under
the same random actions, with no fault, with a few (one lane each), with one of every mode on every
lane and with the diagnostics, the runs interleaved so the machine's load hits them alike; the
process's CPU time, the least of the repeats (the run the least disturbed by other processes), and
the detector sampling's alone (where faults and diagnostics act).

Run: ``python benchmarks/fault_cost.py [--repeats 5]``. Target: a few faults cost under 5% of a step.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import signal_marl
from signal_marl import DetectorDiagnostics, DetectorFault

FEW = (
    DetectorFault(detector="advance", lane="W2C_0", mode="stuck-off"),
    DetectorFault(detector="stopbar", lane="E2C_0", mode="stuck-on"),
    DetectorFault(detector="queue", lane="N2C_0", mode="count-noise", noise_veh=1),
)
EVERY_MODE_EVERY_LANE = (
    DetectorFault(detector="advance", mode="chatter", rate_veh_h=300),
    DetectorFault(detector="stopbar", mode="count-noise", noise_veh=1),
    DetectorFault(detector="queue", mode="drop", drop_probability=0.1),
    DetectorFault(detector="presence", mode="delay", delay_s=2),
    DetectorFault(detector="exit", mode="count-noise", noise_veh=1),
    DetectorFault(detector="queue", mode="stuck-on", start_s=1800, end_s=2400),
)
CASES = {
    "no faults": {},
    "3 faults": {"faults": FEW},
    "6 faults on every lane": {"faults": EVERY_MODE_EVERY_LANE},
    "diagnostics": {"diagnostics": DetectorDiagnostics()},
    "3 faults, diagnostics": {"faults": FEW, "diagnostics": DetectorDiagnostics()},
}
"""The overrides of each case."""


def episode_s(overrides: dict, seed: int) -> tuple[float, float, int]:
    """CPU time of one episode (reset included), of its detector sampling alone, and its steps."""
    env = signal_marl.parallel_env("douglas-70th-v0", demand="1700", **overrides)
    sensors = env._sensors  # its sampling timed apart: where faults act
    sample, sampling = sensors.sample, [0.0]

    def timed_sample() -> None:
        start = time.process_time()
        sample()
        sampling[0] += time.process_time() - start

    sensors.sample = timed_sample
    rng = np.random.default_rng(seed)
    start = time.process_time()
    env.reset(seed=seed)
    steps = 0
    while env.agents:
        env.step({agent: int(rng.integers(2)) for agent in env.agents})
        steps += 1
    elapsed = time.process_time() - start
    env.close()
    return elapsed, sampling[0], steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in CASES}
    steps = {}
    for repeat in range(args.repeats):
        for name, overrides in CASES.items():
            elapsed, sampling, steps[name] = episode_s(overrides, seed=repeat)
            times[name].append((elapsed, sampling))
    clean, clean_sampling = (min(runs) for runs in zip(*times["no faults"], strict=True))
    for name, runs in times.items():
        least, sampling = (min(values) for values in zip(*runs, strict=True))
        print(
            f"{name:>24}: {least:.3f} s CPU per simulated hour, x{least / clean:.3f} "
            f"({1e6 * least / steps[name]:.0f} us per step); detector sampling "
            f"{1e6 * sampling / 3600:.1f} us per simulated second, "
            f"+{1e6 * (sampling - clean_sampling) / 3600:.1f} us (least of {args.repeats})"
        )


if __name__ == "__main__":
    main()
