"""SIGTERM at random points of a training: does every stop save a checkpoint that resumes?

Run: ``python benchmarks/stop_safety.py --runs 50 --compile both``. Each run starts ``recipes/dqn.py``
(two collector workers, learning from 300 frames, no periodic checkpoint in the way), waits until
both workers have begun an episode, sleeps a random 0 to ``--window`` seconds (so the stop lands in
collection, in learning, in the weight sync or in the episodes' bookkeeping; compiled, also while
the loss compiles), sends SIGTERM and checks that the run

- ends with exit status 143 within ``--grace`` seconds (a stop during the loss's first compilation
  waits for it: about 10 s on an idle machine), having said where it saved its checkpoint;
- leaves a ``checkpoint.pt`` that loads, with its replay buffer of the same frame;
- resumes: ``open_run`` takes it, and every ``--resume-every``-th run is resumed for real for one more
  episode (exit status 0, one episode more).

Prints one line per run and the counts per path (compiled or not).
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from signal_marl import training

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "dqn.py"


def stop_once(
    compiled: bool, delay_s: float, resume: bool, scratch: Path, grace_s: float
) -> tuple[bool, str]:
    """One run stopped ``delay_s`` after its workers began; whether all held, and what was seen."""
    out = scratch / "run"
    temporary = scratch / "tmp"
    temporary.mkdir()
    flags = ["--out", str(out), "--episodes", "20", "--compile", str(compiled), "--replay_start", "300",
             "--checkpoint_every", "100"]  # fmt: skip
    environment = {**os.environ, "TMPDIR": str(temporary)}  # a short path: the workers' sockets go in it
    with open(scratch / "stderr.txt", "w") as stderr:
        process = subprocess.Popen([sys.executable, str(RECIPE), *flags], stdout=subprocess.DEVNULL,
                                   stderr=stderr, env=environment)  # fmt: skip
        try:
            deadline = time.monotonic() + 180
            while len(list(temporary.glob("**/signal_marl-routes-*"))) < 2:
                if time.monotonic() > deadline or process.poll() is not None:
                    return False, "the workers never began an episode"
                time.sleep(0.1)
            time.sleep(delay_s)
            process.send_signal(signal.SIGTERM)
            stopped = time.monotonic()
            code = process.wait(timeout=grace_s)
            latency_s = time.monotonic() - stopped
        except subprocess.TimeoutExpired:
            return False, f"did not end within {grace_s:g} s of the SIGTERM"
        finally:
            process.kill()
    said = (scratch / "stderr.txt").read_text()
    if code != 128 + signal.SIGTERM or "checkpoint saved to" not in said:
        return False, f"exit status {code}: {said[-300:]!r}"
    try:
        _, state = training.open_run(training.make_config("default"), out, resume=True)
        frames = state["counters"]["frames"]
        if training.load_checkpoint(out / "replay.pt", holds="buffer")["frames"] != frames:
            return False, "its replay buffer is of another frame"
    except Exception as error:  # noqa: BLE001 - any failure to read it back is the finding
        return False, f"not resumable: {error}"
    counters = state["counters"]
    seen = f"ended {latency_s:.1f} s after it, saved at frame {frames}, {counters['updates']} updates"
    if resume:
        more = counters["episodes"] + 1
        command = [sys.executable, str(RECIPE), "--out", str(out), "--resume", "--episodes", str(more)]
        done = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=600)
        resumed = training.load_checkpoint(out / "checkpoint.pt")["counters"]["episodes"]
        if done.returncode != 0 or resumed != more:
            return (
                False,
                f"{seen}; the resume ended {done.returncode} at episode {resumed}: {done.stderr[-300:]!r}",
            )
        seen += f"; resumed to episode {more}"
    return True, seen


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=50, help="stops per path")
    parser.add_argument("--compile", choices=("True", "False", "both"), default="both")
    parser.add_argument("--window", type=float, default=8.0, help="the stop lands 0 to this many s in")
    parser.add_argument("--resume-every", type=int, default=5, help="resume every so many runs for real")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--grace", type=float, default=300.0, help="how long a stop may take (s)")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    paths = [True, False] if args.compile == "both" else [args.compile == "True"]
    held = {path: 0 for path in paths}
    for run in range(args.runs):
        for compiled in paths:
            scratch = Path(tempfile.mkdtemp(prefix="sm-stop-"))
            try:
                delay = rng.uniform(0, args.window + (10 if compiled else 0))  # compiling takes about 10 s
                ok, seen = stop_once(compiled, delay, run % args.resume_every == 0, scratch, args.grace)
            finally:
                shutil.rmtree(scratch, ignore_errors=True)
            held[compiled] += ok
            name = "compiled" if compiled else "uncompiled"
            verdict = "ok" if ok else "FAILED"
            print(f"{name:10s} run {run + 1:3d}: SIGTERM {delay:5.2f} s in: {verdict}, {seen}", flush=True)
    for compiled in paths:
        name = "compiled" if compiled else "uncompiled"
        print(f"{name}: {held[compiled]}/{args.runs} stops saved a checkpoint that resumes")


if __name__ == "__main__":
    main()
