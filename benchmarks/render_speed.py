"""What seeing a run costs: milliseconds per ``rgb_array`` frame, per frame recorded to ``.mp4``, and
the time-space diagram's re-simulation.

One episode of a scenario under the actuated controller, ``--duration`` simulated seconds (default a
whole hour): plain, then drawing a frame every second, then recording every second to an mp4, then the
re-simulation ``signal-marl plot`` runs for a time-space diagram (the 25 minutes to its window's end).

Run: ``python benchmarks/render_speed.py [--scenario arterial-3-v0] [--duration 3600]``.
Target: an hour recorded in a few minutes (one frame per simulated second).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from signal_marl.controllers import make_controller
from signal_marl.diagrams import WINDOW_S, WINDOW_START_S, _network, _simulate_corridors
from signal_marl.registry import spec
from signal_marl.runner import run_one
from signal_marl.video import VideoRecorder


def _cpu_s() -> float:
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="douglas-70th-v0")
    parser.add_argument("--duration", type=int, default=3600)
    args = parser.parse_args()
    controller = make_controller("actuated")
    period = "1700" if args.scenario.startswith("douglas") else "evening"

    def episode(each_second=None) -> tuple[float, float]:
        """Wall and CPU seconds (this process and the encoder it waited for): on a loaded machine the
        CPU time is the cost, the wall time what a user waits."""
        start, cpu = time.perf_counter(), _cpu_s()
        run_one(controller, args.scenario, period, 0, args.duration, each_second)
        return time.perf_counter() - start, _cpu_s() - cpu

    plain = episode()
    drawn = episode(lambda view: view.frame())
    with tempfile.TemporaryDirectory() as folder:
        with VideoRecorder(Path(folder) / "run.mp4") as video:
            recorded = episode(video.record)
        size_mb = (Path(folder) / "run.mp4").stat().st_size / 1e6
    n = args.duration
    print(f"{args.scenario}, {n} simulated s, actuated, one frame per simulated second (wall / CPU)")
    print(f"  plain episode            {plain[0]:6.1f} s / {plain[1]:6.1f} s")
    for what, (wall, cpu) in (("drawing every frame", drawn), ("recording to .mp4", recorded)):
        per_frame = f"{1000 * (wall - plain[0]) / n:6.2f} / {1000 * (cpu - plain[1]) / n:6.2f} ms per frame"
        print(f"  {what:<22}   {wall:6.1f} s / {cpu:6.1f} s   {per_frame}")
    print(f"  video size               {size_mb:.1f} MB")
    scenario = spec(args.scenario)
    _, corridors = _network(scenario)
    if corridors:
        start, cpu = time.perf_counter(), _cpu_s()
        window = (WINDOW_START_S, WINDOW_START_S + WINDOW_S)
        _simulate_corridors(controller, scenario, corridors, period, 0, window)
        wall, cpu = time.perf_counter() - start, _cpu_s() - cpu
        print(f"  time-space re-simulation {wall:6.1f} s / {cpu:6.1f} s (to {window[1]:g} s, per controller)")
    else:
        print(f"  {args.scenario} has no corridor: no time-space diagram")


if __name__ == "__main__":
    main()
