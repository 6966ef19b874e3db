"""The ``signal-marl`` command: run, evaluate and plot signal controllers on registered scenarios."""

from __future__ import annotations

import argparse
import csv
import os
import shlex
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from signal_marl.controllers import BASELINES, LOADED_CONTROLLERS, controller_names
from signal_marl.errors import ConfigurationError, SignalMarlError
from signal_marl.evaluation import evaluate, resolve_controllers
from signal_marl.figures import FIGURE_FORMATS
from signal_marl.registry import load_scenario_plugins, registered_ids, spec
from signal_marl.rendering import RENDER_FPS
from signal_marl.report import EVALUATION_SEEDS
from signal_marl.runner import run_one
from signal_marl.sumo_files import ROUTE_FILES_DEMAND
from signal_marl.versions import software_versions
from signal_marl.video import VideoRecorder


def _own_demand(scenario_id: str, built_in_default: str) -> str:
    """A scenario's demand when the command names none: a built-in scenario's ``built_in_default``,
    the route files of one built from SUMO files."""
    return ROUTE_FILES_DEMAND if spec(scenario_id).files is not None else built_in_default


def _run(args: argparse.Namespace) -> int:
    args.demand = args.demand or _own_demand(args.scenario, "1700")
    controllers = resolve_controllers(args.controller, args.checkpoint, args.scenario)
    if len(controllers) != 1:
        raise ConfigurationError(
            f"run simulates one controller; {args.controller!r} stands for "
            f"{[c.name for c in controllers]}: use evaluate for several"
        )
    [controller] = controllers
    if args.video is None and (args.video_every != 1 or args.video_fps != RENDER_FPS):
        raise ConfigurationError("--video-every and --video-fps shape a video: give --video FILE too")
    if args.video is None:
        record = run_one(controller, args.scenario, args.demand, args.seed, args.duration)
    else:  # the path is checked before anything is simulated
        with VideoRecorder(args.video, args.video_fps, args.video_every) as video:
            record = run_one(controller, args.scenario, args.demand, args.seed, args.duration, video.record)
    s = record.summary
    print(f"{args.scenario}  demand={args.demand}  controller={args.controller}  seed={args.seed}")
    print(f"  vehicles demanded      {s['vehicles']:>10d}")
    print(f"  arrived                {s['arrived']:>10d}   (still in the network {s['in_network']}, "
          f"never inserted {s['not_inserted']})")  # fmt: skip
    print(f"  mean delay             {s['mean_delay_s']:>10.1f} s per vehicle (time loss + insertion delay)")
    print(f"  mean travel time       {s['mean_travel_time_s']:>10.1f} s per arrived vehicle")
    print(f"  mean queue             {s['mean_queue_veh']:>10.2f} veh per intersection")
    print(f"  mean stops             {s['mean_stops']:>10.2f} per vehicle")
    print(f"  greens                 {len(record.greens):>10d}")
    print(f"  wall time              {s['wall_s']:>10.2f} s")
    if args.video is not None:
        print(f"  video                  {video.path} ({video.frames} frames at {args.video_fps:g} fps)")
    return 0


def _split(values: Sequence[str]) -> list[str]:
    return [item.strip() for value in values for item in value.split(",") if item.strip()]


def _evaluate(args: argparse.Namespace) -> int:
    result = evaluate(
        _split(args.controller),
        scenario=args.scenario,
        periods=_split(args.period or [_own_demand(args.scenario, "evening")]),
        seeds=args.seeds,
        out_dir=args.out,
        workers=args.workers,
        progress=not args.quiet,
        checkpoint=args.checkpoint,
    )
    print((Path(args.out) / "summary.md").read_text())
    if result.failures:
        _print_failures(result.failures, f"the others are in {args.out}")
        return 1
    print(f"results written to {args.out}")
    return 0


def _print_failures(failures: Sequence[Sequence[object]], then: str) -> None:
    """Name each failed run ``(controller, period, seed, error)`` on stderr, then how many, and ``then``."""
    for controller, period, seed, error in failures:
        print(f"FAILED {controller} {period} seed {seed}: {error}", file=sys.stderr)
    print(f"{len(failures)} run(s) failed; {then}", file=sys.stderr)


def _plot(args: argparse.Namespace) -> int:
    from signal_marl.diagrams import plot_diagrams
    from signal_marl.figures import plot_results

    formats = _split(args.format or ["png"])
    out = Path(args.out) if args.out else None
    for path in plot_results(Path(args.results), out, formats):
        print(path)
    for path in plot_diagrams(Path(args.results), out, formats, args.checkpoint):
        print(path)
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from signal_marl.report import reproduce

    try:
        report = reproduce(
            Path(args.out), scenario=args.scenario, episodes=args.episodes,
            checkpoint=Path(args.checkpoint) if args.checkpoint else None, preset=args.preset,
            seeds=args.seeds, workers=args.workers, progress=not args.quiet, resume=args.resume,
            baselines_from=Path(args.baselines_from) if args.baselines_from else None,
        )  # fmt: skip
    except (KeyboardInterrupt, SystemExit):
        if args.checkpoint or (Path(args.out) / "training" / "checkpoint.pt").exists():
            print(f"stopped; continue with: {_resume_command(args)}", file=sys.stderr)
        else:  # stopped before the training saved anything
            print("stopped before anything was saved: run the same command again", file=sys.stderr)
        raise
    print(report.read_text())
    print(f"report written to {report}")
    with open(report.parent / "evaluation" / "failures.csv", newline="") as handle:
        failures = list(csv.reader(handle))[1:]  # controller, period, seed, error
    if failures:
        _print_failures(failures, "the report's means are over the runs that finished")
        return 1
    return 0


def _resume_command(args: argparse.Namespace) -> str:
    """The ``reproduce`` command that continues the stopped one: the same options but the episodes
    (a resumed training keeps its length)."""
    words = ["signal-marl", "reproduce", "--out", str(args.out), "--resume"]
    defaults = build_parser().parse_args(["reproduce"])
    for option in ("scenario", "checkpoint", "preset", "seeds", "workers", "baselines_from"):
        if getattr(args, option) != getattr(defaults, option):
            words += [f"--{option.replace('_', '-')}", str(getattr(args, option))]
    return shlex.join(words + (["--quiet"] if args.quiet else []))


_CHECKPOINT_HELP = "trained DQN checkpoint, for --controller dqn (or clairvoyant-...-over-dqn)"


def build_parser() -> argparse.ArgumentParser:
    """The ``signal-marl`` command line: its commands and their options."""
    parser = argparse.ArgumentParser(
        prog="signal-marl",
        description="Train, run, evaluate and plot signal controllers on registered scenarios.",
    )
    versions = software_versions()
    parser.add_argument(
        "--version", action="version",
        version=f"signal-marl {versions['signal_marl']} (SUMO {versions['eclipse-sumo']}, "
        f"torch {versions['torch']}, Python {versions['python']})",
    )  # fmt: skip
    parser.add_argument(
        "--import", dest="imports", action="append", default=[], metavar="MODULE",
        help="import MODULE first, which registers its scenarios (repeat for several)",
    )  # fmt: skip
    commands = parser.add_subparsers(dest="command", required=True)
    scenario_help = f"a registered id, one of {registered_ids()}, or the path of a .sumocfg"

    run = commands.add_parser("run", help="simulate one episode under a controller and print its statistics")
    run.add_argument("--scenario", default="douglas-70th-v0", help=scenario_help)
    run.add_argument(
        "--controller", default="max-pressure",
        help=f"{', '.join([*controller_names(), *LOADED_CONTROLLERS])} or coordinated-<seconds>s "
        "(default max-pressure)",
    )  # fmt: skip
    run.add_argument("--checkpoint", default=None, help=_CHECKPOINT_HELP)
    run.add_argument(
        "--demand", default=None,
        help="a period (morning/midday/evening), an hour, train or train-hours (default 1700; a "
        "scenario of SUMO files: routes, its own route files)",
    )  # fmt: skip
    run.add_argument("--seed", type=int, default=0)
    run.add_argument(
        "--duration", type=int, default=None, metavar="SECONDS",
        help="end the episode after this many simulated seconds (default: the demand's whole length)",
    )  # fmt: skip
    run.add_argument(
        "--video", default=None, metavar="FILE",
        help="record the episode to FILE: .mp4 (needs signal_marl[video]) or .gif (frames held in memory: "
        "for short runs), one frame per simulated second",
    )  # fmt: skip
    run.add_argument("--video-every", type=int, default=1, metavar="SECONDS",
                     help="with --video: one frame every SECONDS simulated seconds (default 1)")  # fmt: skip
    run.add_argument("--video-fps", type=float, default=RENDER_FPS,
                     help=f"with --video: frames per second of the video (default {RENDER_FPS})")  # fmt: skip
    run.set_defaults(handler=_run)

    ev = commands.add_parser("evaluate", help="evaluate controllers over periods and seeds")
    ev.add_argument("--scenario", default="douglas-70th-v0", help=scenario_help)
    ev.add_argument(
        "--controller", action="append", required=True,
        help=f"{', '.join(controller_names())}, coordinated-<seconds>s (coordinated on that cycle), "
        "dqn (needs --checkpoint), clairvoyant (a bound that knows "
        "the future; slow; variants clairvoyant[-time-loss][-sight-<metres>m][-end-<seconds>s]"
        "[-at-<seconds>-<seconds>...s|-base-only][-window-<seconds>s][-over-dqn], "
        "the last over the policy in --checkpoint) or all "
        f"(= {', '.join(BASELINES)}); repeat or comma-separate",
    )  # fmt: skip
    ev.add_argument(
        "--period", action="append", default=None,
        help="morning, midday, evening or all (default evening; a scenario of SUMO files: routes)",
    )  # fmt: skip
    ev.add_argument("--seeds", default="0-9", help="e.g. 0-9, 4 or 0,2,5-7")
    ev.add_argument("--out", required=True, help="folder for the results (must not hold results already)")
    ev.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: one per core; 0: run in this process)",
    )
    ev.add_argument("--checkpoint", default=None, help=_CHECKPOINT_HELP)
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(handler=_evaluate)

    rep = commands.add_parser(
        "reproduce", help="train the paper's DQN agent, evaluate it with the baselines, report"
    )
    rep.add_argument(
        "--scenario", default=None,
        help=f"{scenario_help} (default: the checkpoint's or resumed run's own, else douglas-70th-v0)",
    )  # fmt: skip
    rep.add_argument(
        "--out", default="runs/reproduce", help="folder for training, evaluation, figures, report"
    )
    rep.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="training episodes (default 500, the paper's; --resume: the run's own)",
    )
    rep.add_argument("--checkpoint", default=None, help="skip training: evaluate this checkpoint")
    rep.add_argument(
        "--preset",
        default=None,
        choices=("default", "paper"),
        help="default, or the resumed run's own",
    )
    rep.add_argument("--seeds", default=EVALUATION_SEEDS, help="evaluation seeds (held out from training)")
    rep.add_argument(
        "--workers", type=int, default=None, help="evaluation worker processes (default: one per core)"
    )
    rep.add_argument(
        "--baselines-from", default=None, metavar="DIR",
        help="take the baselines' runs and the floor from this earlier reproduce folder (same scenario, "
        "seeds and software) instead of running them again",
    )  # fmt: skip
    rep.add_argument("--quiet", action="store_true")
    rep.add_argument(
        "--resume", action="store_true",
        help="continue an interrupted run in --out: its training, then the later stages again",
    )  # fmt: skip
    rep.set_defaults(handler=_reproduce)

    plot = commands.add_parser(
        "plot",
        help="draw the paper's figures, the network, signal timing and time-space diagrams of an evaluation",
    )
    plot.add_argument("results", help="folder written by 'signal-marl evaluate'")
    plot.add_argument("--out", default=None, help="folder for the figures (default: RESULTS/figures)")
    plot.add_argument(
        "--format", action="append", default=None,
        help=f"{', '.join(FIGURE_FORMATS)}: PDF or SVG for a paper (default png); repeat or comma-separate",
    )  # fmt: skip
    plot.add_argument(
        "--checkpoint",
        default=None,
        help="the trained DQN's checkpoint, to re-simulate it for the time-space diagram",
    )
    plot.set_defaults(handler=_plot)
    return parser


def _terminate(signum: int, _frame: object) -> None:
    """SIGTERM (a job scheduler's stop, ``kill``) ends the command as Ctrl-C does: each stage ends its
    worker processes on the way out (a training saves its checkpoint first); the exit status is a
    terminated process's."""
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``signal-marl`` with ``argv`` (the process's arguments by default); return the exit status."""
    imports = argparse.ArgumentParser(add_help=False)
    imports.add_argument("--import", dest="imports", action="append", default=[])
    modules = imports.parse_known_args(argv)[0].imports
    if modules and os.getcwd() not in sys.path:  # as python -m does: a module in this folder is found
        sys.path.insert(0, os.getcwd())
    try:  # before the parser is built: its help lists the scenarios the imports register
        load_scenario_plugins(modules)
    except SignalMarlError as exc:
        print(f"signal-marl: error: {exc}", file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.handler(args)
    # OSError: a file where a folder should be, a folder that cannot be written, a full disk
    except (SignalMarlError, OSError) as exc:
        print(f"signal-marl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what was saved has been said
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
