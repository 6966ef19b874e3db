"""What checking cached artefacts costs: building an environment (its network and detector file from the
cache) and its first reset, as shipped and with the checks bypassed (a cached file trusted if present,
SUMO's start not watched for its error text). Caches are warm: nothing is rebuilt in either case.

Run: ``python benchmarks/cache_checks.py [--scenario ID_OR_SUMOCFG ...] [--repeats 20]`` (default: the
reference scenario and the 3x3 grid). Target: the checks add under 5% to building plus reset.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import statistics
import time
from pathlib import Path
from unittest import mock

import signal_marl


def trusting_write_by_content(folder: Path, stem: str, suffix: str, text: str) -> Path:
    """The unchecked cache of before: the content-named file is trusted once it exists."""
    return Path(folder) / f"{stem}-{hashlib.sha256(text.encode()).hexdigest()[:16]}{suffix}"


def unchecked() -> contextlib.ExitStack:
    """Every check bypassed."""
    present = lambda path: None if path.is_file() else "is missing"  # noqa: E731
    stack = contextlib.ExitStack()
    stack.enter_context(mock.patch("signal_marl.network.cached_problem", present))
    stack.enter_context(mock.patch("signal_marl.detector_layout.write_by_content", trusting_write_by_content))
    stack.enter_context(mock.patch("signal_marl.simulation._stderr_to", lambda _: contextlib.nullcontext()))
    return stack


def time_once(scenario: str) -> tuple[float, float]:
    """Milliseconds to build the environment, and to reset it."""
    start = time.perf_counter()
    env = signal_marl.parallel_env(scenario, **({} if scenario.endswith(".sumocfg") else {"demand": "1700"}))
    built = time.perf_counter()
    env.reset(seed=0)
    done = time.perf_counter()
    env.close()
    return 1000 * (built - start), 1000 * (done - built)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", nargs="+", default=["douglas-70th-v0", "grid-3x3-v0"])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    for scenario in args.scenario:
        time_once(scenario)  # warm the cache
        runs: dict[str, list[tuple[float, float]]] = {"checked": [], "unchecked": []}
        for _ in range(args.repeats):  # interleaved, so that the machine's load falls on both alike
            runs["checked"].append(time_once(scenario))
            with unchecked():
                runs["unchecked"].append(time_once(scenario))
        for label, times in runs.items():
            build, reset = (statistics.median(column) for column in zip(*times, strict=True))
            print(f"{scenario:>50}  {label:>9}  build {build:8.2f} ms  reset {reset:8.2f} ms  (medians)")


if __name__ == "__main__":
    main()
