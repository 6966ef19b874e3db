"""The evaluation harness: run controllers on the same demand, seeds and sensors, and record everything.

``evaluate(controllers, scenario, periods, seeds, out_dir)`` runs every (controller, period, seed) in
worker processes (libsumo runs one simulation per process) and returns, and with ``out_dir`` writes:

- ``summary.csv``: one row per run (see :data:`SUMMARY_FIELDS`); ``summary.md``: means with 95%
  confidence intervals across seeds, controller by period;
- ``steps.csv``: per environment step and agent, the phase and the true queue (time-mean over the
  step) per direction group and per lane;
- ``greens.csv``: every completed green with the paper's max-out countdown (max green - green);
- ``queue_seconds.csv``: per agent and direction group, the simulated seconds spent at each queue
  length (the true halting vehicles on the group's incoming lanes, read every second);
- ``vehicles.csv``: every vehicle demanded: arrived, still in the network or never inserted, with
  travel time, delay (time loss + insertion delay), waiting time and stops;
- ``failures.csv``: runs that failed, with their seed and error (the others are kept);
- ``evaluation.json``: what was asked (scenario, controllers, periods, seeds) and the versions of
  the software that ran it (:func:`~signal_marl.versions.software_versions`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import numbers
import os
import pickle
import re
import signal
import statistics
import tempfile
import time
import traceback
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from signal_marl.cache import atomic_write_text
from signal_marl.controllers import (
    BASELINES,
    Controller,
    ControllerContext,
    HoldGroupController,
    make_controller,
)
from signal_marl.environment import parallel_env
from signal_marl.errors import ConfigurationError, SimulationError
from signal_marl.registry import Scenario, spec
from signal_marl.versions import software_versions

if TYPE_CHECKING:
    from multiprocessing.queues import SimpleQueue

SUMMARY_FIELDS = (
    "controller", "period", "seed", "mean_delay_s", "mean_queue_veh", "throughput_veh", "vehicles",
    "arrived", "in_network", "not_inserted", "teleports", "mean_travel_time_s", "mean_waiting_s",
    "mean_stops", "wall_s",
)  # fmt: skip
"""Columns of ``summary.csv``. ``mean_delay_s`` averages every demanded vehicle (time loss plus
insertion delay so far); ``mean_queue_veh`` is the time-mean true queue per intersection."""
GREEN_FIELDS = (
    "controller", "period", "seed", "agent", "phase", "group", "start_s", "end_s", "green_s",
    "maxout_countdown_s",
)  # fmt: skip
VEHICLE_FIELDS = (
    "controller", "period", "seed", "vehicle", "status", "depart_s", "arrival_s", "travel_time_s",
    "delay_s", "waiting_s", "stops",
)  # fmt: skip
QUEUE_SECONDS_FIELDS = ("controller", "period", "seed", "agent", "group", "queue_veh", "seconds")
FAILURE_FIELDS = ("controller", "period", "seed", "error")
RESULT_FILES = (
    "summary.csv", "summary.md", "steps.csv", "greens.csv", "queue_seconds.csv", "vehicles.csv",
    "failures.csv", "evaluation.json",
)  # fmt: skip
"""The files :func:`evaluate` writes."""
FLOOR_FILE = "floor.csv"
"""The no-signal floor of an evaluation folder (:func:`delay_floor`'s rows), drawn by its figures."""

Policy = Callable[[Mapping[str, np.ndarray], Mapping[str, dict]], dict[str, int]]


MAX_SEEDS = 100_000
"""The most seeds one text of seeds may name (each is a simulated run per controller and period)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"``, ``"0,2,5-7"`` -> a sorted list of distinct non-negative seeds (at most
    :data:`MAX_SEEDS`)."""
    seeds: set[int] = set()
    for part in str(text).split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not match:
            raise ConfigurationError(f"malformed seed range {text!r}: use forms like '0-9', '4' or '0,2,5-7'")
        low, high = int(match[1]), int(match[2] if match[2] is not None else match[1])
        if high < low:
            raise ConfigurationError(f"malformed seed range {part.strip()!r}: the end is below the start")
        if high - low + 1 <= MAX_SEEDS:  # (a longer range is refused before its seeds are listed)
            seeds.update(range(low, high + 1))
        if high - low + 1 > MAX_SEEDS or len(seeds) > MAX_SEEDS:
            raise ConfigurationError(
                f"seeds {text!r} name more than {MAX_SEEDS:,} seeds, the most one evaluation takes "
                "(each is a simulated run per controller and period): choose a shorter range"
            )
    return sorted(seeds)


def checked_seeds(seeds: str | Iterable[int]) -> list[int]:
    """Seeds as text (:func:`parse_seeds`) or whole numbers >= 0 -> a sorted list of distinct seeds;
    anything else, or none at all, is refused."""
    if isinstance(seeds, str):
        chosen = parse_seeds(seeds)
    else:
        chosen = list(seeds)
        for seed in chosen:
            if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
                raise ConfigurationError(f"seeds must be whole numbers >= 0, got {seed!r} in {chosen}")
        chosen = sorted({int(seed) for seed in chosen})
    if not chosen:
        raise ConfigurationError("no seeds to evaluate")
    if len(chosen) > MAX_SEEDS:
        raise ConfigurationError(
            f"{len(chosen):,} seeds: one evaluation takes at most {MAX_SEEDS:,} (each is a simulated run "
            "per controller and period)"
        )
    return chosen


def checked_periods(periods: str | Sequence[str], scenario: str) -> list[str]:
    """Periods of ``scenario`` by name (``"all"``, alone: every one of them) -> a list of distinct
    periods; an unknown or repeated name, or none at all, is refused."""
    valid = spec(scenario).periods
    chosen = [periods] if isinstance(periods, str) else list(periods)
    if not chosen:
        raise ConfigurationError(f"no period to evaluate: name one or more of {[*valid, 'all']}")
    if chosen == ["all"]:
        return list(valid)
    for period in chosen:
        if period == "all":
            raise ConfigurationError(
                f"'all' stands for every period of {scenario}: give it alone, not among {chosen}"
            )
        if period not in valid:
            raise ConfigurationError(f"unknown period {period!r} for {scenario}; valid: {[*valid, 'all']}")
    if len(set(chosen)) < len(chosen):
        raise ConfigurationError(f"a period is given more than once: {chosen}; give each once")
    return chosen


def check_workers(workers: int | None) -> None:
    """``workers`` is ``None`` (one per core) or a whole number >= 0 (0: every run in this process)."""
    if workers is None:
        return
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 0:
        raise ConfigurationError(f"workers must be >= 0 (0: every run in this process), got {workers!r}")


class PolicyController:
    """Wraps a plain ``policy(observations, infos) -> actions`` callable as a :class:`Controller`."""

    decision_s = None
    max_out = False
    program = "agent"
    observation = "paper"

    def __init__(self, policy: Policy, name: str = "policy") -> None:
        self.policy, self.name = policy, name

    def reset(self, context: ControllerContext) -> None:
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset(context)

    def act(self, observations, infos):
        return self.policy(observations, infos)


@dataclass
class RunRecord:
    """Everything recorded for one (controller, period, seed)."""

    summary: dict[str, Any]
    steps: list[dict[str, Any]] = field(default_factory=list)
    greens: list[dict[str, Any]] = field(default_factory=list)
    vehicles: list[dict[str, Any]] = field(default_factory=list)
    queue_seconds: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class Evaluation:
    """The records of an evaluation, and the runs that failed as ``(controller, period, seed, error)``."""

    runs: list[RunRecord]
    failures: list[tuple[str, str, int, str]]
    settings: dict[str, Any] = field(default_factory=dict)
    """What was asked: ``scenario``, ``controllers``, ``periods``, ``seeds`` (and ``checkpoint``)."""

    @property
    def summary(self) -> list[dict[str, Any]]:
        return [run.summary for run in self.runs]


def controller_context(env, seed: int | None = None) -> ControllerContext:
    """What a controller may know before the episode: plan, timings, demand per lane, topology."""
    return ControllerContext(
        agents=tuple(env.possible_agents),
        timings=env.timings,
        phase_lanes=env.phase_lanes,
        lane_volumes_veh_h=env.lane_volumes_veh_h(),
        downstream=env.downstream_lanes,
        lane_travel_s=env.lane_travel_s,
        phase_green_s=env.phase_green_s,
        phase_cycle=env.phase_cycle,
        seed=seed,
        phase_groups=env.phase_groups,
        duration_s=float(env.duration_s),
        backend=env.config.backend,
    )


_CAN_HOLD_SIGNALS = hasattr(signal, "pthread_sigmask")
_WORKER: dict[str, Any] = {}
"""In a pool worker: ``began``, the queue on which it reports each job it begins."""


def _start_worker(began: Any, scratch: str) -> None:
    """A pool worker's initializer; ``began`` is the queue on which it reports each job it begins, and
    ``scratch`` the folder of the evaluation's process where its temporary files go (see
    :func:`_run_in_pool`). Ctrl-C reaches the whole process group; the evaluation's own process ends
    the workers (:func:`_stop_workers`). The worker was started with Ctrl-C held (:func:`ctrl_c_held`):
    ignored from here on. A SIGTERM ends it at once: what its run leaves goes with ``scratch``."""
    _WORKER["began"] = began
    tempfile.tempdir = scratch
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if _CAN_HOLD_SIGNALS:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_in_worker(key: int, *job: Any) -> RunRecord:
    """:func:`run_one` in a pool worker, which first reports that job ``key`` has begun."""
    _WORKER["began"].put(key)
    return run_one(*job)


@contextlib.contextmanager
def ctrl_c_held() -> Iterator[None]:
    """Hold Ctrl-C while worker processes are spawned (they inherit it held, see :func:`_start_worker`;
    the training's collector workers keep it held for good); one that came meanwhile is raised on
    leaving. Where signals cannot be held (Windows), it does nothing."""
    if not _CAN_HOLD_SIGNALS:
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _run_in_pool(jobs: list[tuple], count: int) -> Iterator[tuple[tuple, RunRecord | None, str | None]]:
    """Each job's ``(job, record, None)``, or ``(job, None, error)`` for a failed run, from ``count``
    spawned worker processes. A worker that dies (SUMO aborting, a killed process) breaks its pool:
    the jobs it had not finished go on in a new one (see :func:`_after_a_broken_pool`), so that only
    the run that killed its worker is reported failed. The workers' temporary files (SUMO's outputs
    and log, the routes) go in a folder of this process's, removed once the workers have ended: a
    worker that died or was stopped in the middle of a run leaves nothing behind."""
    with tempfile.TemporaryDirectory(prefix="signal_marl-workers-", ignore_cleanup_errors=True) as scratch:
        spawn = get_context("spawn")
        queued, alone = list(range(len(jobs))), []
        anything_began = False
        while queued or alone:
            batch, queued = ([alone.pop(0)], queued) if alone else (queued, [])
            width = min(count, len(batch))
            began = spawn.SimpleQueue()
            broken: list[int] = []
            started: set[int] = set()
            finished = 0
            pool = ProcessPoolExecutor(
                max_workers=width, mp_context=spawn, initializer=_start_worker, initargs=(began, scratch)
            )
            with pool:
                try:
                    with ctrl_c_held():  # submitting spawns the workers
                        futures = {pool.submit(_run_in_worker, key, *jobs[key]): key for key in batch}
                    for future in as_completed(futures):
                        key = futures[future]
                        started |= _drained(began)  # as runs end: a full pipe would stall the workers
                        try:
                            record = future.result()
                        except BrokenProcessPool:
                            broken.append(key)
                            continue
                        except Exception as exc:  # noqa: BLE001 - a failed seed is reported, the rest kept
                            record, error = None, _describe(exc)
                        else:
                            error = None
                        finished += 1
                        yield jobs[key], record, error
                except BaseException:  # Ctrl-C or SIGTERM: stop now, not once the queued runs are done
                    _stop_workers(pool)
                    raise
            started |= _drained(began)
            anything_began = anything_began or bool(started)
            if not broken:
                continue
            if not anything_began:
                raise SimulationError(_NO_WORKER_STARTED)
            failed, retried_alone, requeued = _after_a_broken_pool(width, broken, started, finished)
            for key, error in failed:
                yield jobs[key], None, error
            alone += retried_alone
            queued = requeued + queued


def _drained(queue: SimpleQueue) -> set[int]:
    """Everything ``queue`` holds now, taken out of it."""
    taken = set()
    while not queue.empty():
        taken.add(queue.get())
    return taken


def _after_a_broken_pool(
    width: int, broken: Sequence[int], started: set[int], finished: int
) -> tuple[list[tuple[int, str]], list[int], list[int]]:
    """What becomes of the jobs a broken pool of ``width`` workers did not finish (``broken``), given
    the jobs whose run had begun (``started``) and how many runs it finished: ``(failed jobs with
    their error, jobs to run each alone, jobs to queue again)``. In a pool of one worker the run
    under way killed it. In a larger one any worker may have died, a busy or an idle one: the runs
    under way each run again alone, to tell which. Runs that had not begun go on, unless the pool
    neither began nor finished any run (its workers died at start: trying again could loop)."""
    begun = sorted(set(broken) & started)
    waiting = sorted(set(broken) - started)
    failed = [(key, _WORKER_DIED) for key in begun] if width == 1 else []
    if begun or finished:
        return failed, [] if width == 1 else begun, waiting
    return failed + [(key, "the worker processes died before the run began") for key in waiting], [], []


def _stop_workers(pool: ProcessPoolExecutor, grace_s: float = 5.0) -> None:
    """Drop the runs not started and end the workers (SIGTERM); one still running after ``grace_s``
    is killed."""
    processes = list((pool._processes or {}).values())  # the workers: no public handle before 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    deadline = time.monotonic() + grace_s
    for process in processes:
        process.join(max(deadline - time.monotonic(), 0.0))
        if process.is_alive():
            process.kill()


def run_one(controller: Controller, scenario_id: str | Scenario, period: str, seed: int) -> RunRecord:
    """Run one episode of ``period`` (any ``demand`` value) with ``controller`` and collect its records;
    the scenario is an id, a ``.sumocfg`` path or a :class:`~signal_marl.registry.Scenario`."""
    scenario = spec(scenario_id)
    timings = scenario.timings.for_agent(controller.decision_s, controller.max_out)
    start, owner = time.perf_counter(), os.getpid()
    with tempfile.TemporaryDirectory(prefix="signal_marl-eval-") as folder:
        env = parallel_env(
            scenario_id, demand=period, timings=timings, program=controller.program,
            action=getattr(controller, "action", "keep-change"),
            observation=controller.observation, output_dir=Path(folder), measure=True,
        )  # fmt: skip
        try:
            observations, infos = env.reset(seed=seed)
            controller.reset(controller_context(env, seed))
            groups = env.phase_groups
            lanes = env.sensor_lanes
            lanes_of_group = {
                a: {g: [i for p, gg in enumerate(groups[a]) if gg == g for i in env.phase_lanes[a][p]]
                    for g in dict.fromkeys(groups[a])}
                for a in env.possible_agents
            }  # fmt: skip
            label = {"controller": controller.name, "period": period, "seed": seed}
            steps, previous = [], env.time_s
            while env.agents:
                observations, _, _, _, infos = env.step(controller.act(observations, infos))
                step_s = env.time_s - previous
                previous = env.time_s
                for agent, info in infos.items():
                    truth = info["true_queue_veh"]
                    row = {**label, "agent": agent, "time_s": env.time_s, "step_s": step_s,
                           "phase": int(info["phase"]), "queue_veh": float(truth.sum())}  # fmt: skip
                    for group, members in lanes_of_group[agent].items():
                        row[f"queue_{group}"] = float(truth[members].sum())
                    for lane, value in zip(lanes[agent], truth, strict=True):
                        row[f"q_{lane}"] = float(value)
                    steps.append(row)
            duration_s = env.time_s
            pending = env.pending_vehicles()
            greens = [
                {**label, **g, "green_s": g["end_s"] - g["start_s"],
                 "maxout_countdown_s": env.timings.max_green_s - (g["end_s"] - g["start_s"])}
                for g in env.green_log
            ]  # fmt: skip
            num_agents = len(env.possible_agents)
            queue_log = env.queue_log  # built from the per-second records at each read: read once
            queued_s = sum(int(log.sum()) for log in queue_log.values())  # every second from t = 0
            queue_seconds = [
                {**label, "agent": agent, "group": group, "queue_veh": queue, "seconds": seconds}
                for agent, log in queue_log.items()
                for group, members in lanes_of_group[agent].items()
                for queue, seconds in enumerate(np.bincount(log[:, members].sum(axis=1)).tolist())
                if seconds
            ]  # fmt: skip
        finally:
            if os.getpid() != owner:  # a controller's forked child (signal_marl.planning) failed:
                os._exit(1)  # closing here would end the parent's run and delete its files
            env.close()  # SUMO writes its trip and statistics files here
        vehicles = _vehicle_rows(Path(folder) / "tripinfo.xml", pending, label)
        counts = _statistics(Path(folder) / "statistics.xml")
    arrived = [v for v in vehicles if v["status"] == "arrived"]
    summary = {
        **label,
        "mean_delay_s": mean_or_nan(v["delay_s"] for v in vehicles),
        "mean_queue_veh": queued_s / max(duration_s, 1) / num_agents,
        "throughput_veh": len(arrived),
        "vehicles": counts["loaded"],
        "arrived": len(arrived),
        "in_network": sum(v["status"] == "in_network" for v in vehicles),
        "not_inserted": len(pending),
        "teleports": counts["teleports"],
        "mean_travel_time_s": mean_or_nan(v["travel_time_s"] for v in arrived),
        "mean_waiting_s": mean_or_nan(v["waiting_s"] for v in vehicles if v["status"] != "not_inserted"),
        "mean_stops": mean_or_nan(v["stops"] for v in vehicles if v["status"] != "not_inserted"),
        "wall_s": time.perf_counter() - start,
    }
    return RunRecord(summary, steps, greens, vehicles, queue_seconds)


def mean_or_nan(values: Iterable[float]) -> float:
    """The mean of ``values``; NaN for none (a run with no vehicle of a kind, a controller with no run)."""
    values = list(values)
    return float(np.mean(values)) if values else math.nan


def _vehicle_rows(tripinfo: Path, pending: Mapping[str, float], label: dict) -> list[dict[str, Any]]:
    rows = []
    for trip in ET.parse(tripinfo).getroot().iter("tripinfo"):
        a = trip.attrib
        arrived = float(a["arrival"]) >= 0
        rows.append({
            **label, "vehicle": a["id"], "status": "arrived" if arrived else "in_network",
            "depart_s": float(a["depart"]), "arrival_s": float(a["arrival"]) if arrived else math.nan,
            "travel_time_s": float(a["duration"]),
            "delay_s": float(a["timeLoss"]) + float(a["departDelay"]),
            "waiting_s": float(a["waitingTime"]), "stops": int(a["waitingCount"]),
        })  # fmt: skip
    for vehicle, waited in sorted(pending.items()):
        rows.append({
            **label, "vehicle": vehicle, "status": "not_inserted", "depart_s": math.nan,
            "arrival_s": math.nan, "travel_time_s": math.nan, "delay_s": float(waited),
            "waiting_s": math.nan, "stops": 0,
        })  # fmt: skip
    return rows


def _statistics(path: Path) -> dict[str, int]:
    root = ET.parse(path).getroot()
    vehicles, teleports = root.find("vehicles"), root.find("teleports")
    return {"loaded": int(vehicles.get("loaded")), "teleports": int(teleports.get("total"))}


def resolve_controllers(
    controllers: str | Controller | Policy | Sequence[Any],
    checkpoint: Path | str | None = None,
    scenario: str | None = None,
) -> list[Controller]:
    """Controllers from names (``"all"``: the baselines; ``"dqn"``: the policy in ``checkpoint``,
    checked against ``scenario``; ``"clairvoyant"``: the rollout planner's bound, and its variants
    such as ``"clairvoyant-time-loss-sight-137.9m"`` or ``"clairvoyant-over-dqn"`` (planning over the
    policy in ``checkpoint``), see :mod:`signal_marl.planning`), controller
    objects or plain policies."""
    items = (
        [controllers]
        if isinstance(controllers, str) or not isinstance(controllers, Sequence)
        else controllers
    )
    resolved: list[Controller] = []
    uses_checkpoint = False
    for item in items:
        if item == "all":
            resolved += _applicable_baselines(scenario)
        elif item == "dqn":
            resolved.append(_trained(item, checkpoint, scenario))
            uses_checkpoint = True
        elif isinstance(item, str) and item.startswith("clairvoyant"):
            from signal_marl.planning import ClairvoyantController

            stem, over, base = item.partition("-over-")
            if over and base == "dqn":  # over the trained policy instead of actuated control
                resolved.append(ClairvoyantController.from_name(stem, _trained(item, checkpoint, scenario)))
                uses_checkpoint = True
            else:
                resolved.append(ClairvoyantController.from_name(item))
        elif isinstance(item, str):
            resolved.append(make_controller(item))
        elif isinstance(item, Controller):
            resolved.append(item)
        elif callable(item):
            resolved.append(PolicyController(item, getattr(item, "name", "policy")))
        else:
            raise ConfigurationError(f"not a controller, controller name or policy: {item!r}")
    if scenario is not None:  # what a controller cannot run on is refused now, not in every run
        for controller in resolved:
            if check := getattr(controller, "check_scenario", None):
                check(spec(scenario))
    names = [c.name for c in resolved]
    if twice := sorted({name for name in names if names.count(name) > 1}):
        raise ConfigurationError(
            f"controller(s) {twice} given more than once (all = {', '.join(BASELINES)}): each controller's "
            "rows would be counted twice; give each once"
        )
    if checkpoint is not None and not uses_checkpoint:
        raise ConfigurationError(
            f"checkpoint {checkpoint} is given but no controller uses it: add dqn (or a "
            "clairvoyant-...-over-dqn planner) to the controllers, or leave the checkpoint out"
        )
    return resolved


def _applicable_baselines(scenario: str | Scenario | None) -> list[Controller]:
    """The baselines ``"all"`` stands for: every one that runs on ``scenario``; those that cannot are
    left out with a warning saying why."""
    baselines = [make_controller(name) for name in BASELINES]
    if scenario is None:
        return baselines
    applicable = []
    for controller in baselines:
        try:
            if check := getattr(controller, "check_scenario", None):
                check(spec(scenario))
        except ConfigurationError as exc:
            warnings.warn(f"'all' leaves out {controller.name}: {exc}", stacklevel=3)
            continue
        applicable.append(controller)
    return applicable


def _trained(name: str, checkpoint: Path | str | None, scenario: str | None) -> Controller:
    """The policy trained into ``checkpoint``, which controller ``name`` needs."""
    if checkpoint is None:
        raise ConfigurationError(f"controller {name!r} needs a checkpoint (--checkpoint PATH)")
    try:
        from signal_marl.training.controller import DQNController
    except ImportError as exc:
        raise ConfigurationError(
            f"controller {name!r} needs the package's train extra ({exc}): pip install -e '.[train]'"
        ) from None
    return DQNController(checkpoint, scenario)


def refuse_existing_results(out: Path) -> None:
    """Raise :class:`ConfigurationError` if ``out`` holds an evaluation's result files or a floor
    already: results are never overwritten, and a stale floor would be drawn with new results."""
    existing = [name for name in (*RESULT_FILES, FLOOR_FILE) if (out / name).exists()]
    if existing:
        raise ConfigurationError(
            f"{out} already holds results ({', '.join(existing)}); choose another folder or remove them"
        )


def check_output_folder(out: Path) -> None:
    """Make ``out`` if it is missing; raise :class:`ConfigurationError` unless it is a folder this
    process can write, before any run (so that a long evaluation is not lost at its end)."""
    if out.exists() and not out.is_dir():
        raise ConfigurationError(f"{out} is a file, not a folder: choose a folder for the results")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ConfigurationError(f"cannot write in {out}: {exc.strerror or exc}") from None


def _picklable(obj: Any) -> bool:
    try:
        pickle.dumps(obj)
    except Exception:  # noqa: BLE001 - any failure means "run it in this process"
        return False
    return True


def evaluate(
    controllers: str | Controller | Policy | Sequence[Any],
    scenario: str = "douglas-70th-v0",
    periods: str | Sequence[str] = "evening",
    seeds: str | Iterable[int] = "0-9",
    out_dir: Path | str | None = None,
    workers: int | None = None,
    progress: bool = True,
    checkpoint: Path | str | None = None,
) -> Evaluation:
    """Run every (controller, period, seed); write the result files to ``out_dir`` if given.

    ``controllers`` is a name (``"actuated"``, ``"all"`` for every baseline), a
    :class:`~signal_marl.controllers.Controller`, a ``policy(observations, infos)`` callable, or a list
    of those; ``"dqn"`` is the policy trained into ``checkpoint``. Runs go to ``workers`` processes
    (default: one per core; ``0``: none, every run in this process); controllers that cannot be
    pickled run in this process. Workers start by importing the main module: a script calls this
    under ``if __name__ == "__main__":``.
    """
    period_list = checked_periods(periods, scenario)  # an unknown scenario is refused here first
    scenario_spec = spec(scenario)  # workers get the scenario itself: one a notebook registered too
    resolved = resolve_controllers(controllers, checkpoint, scenario)
    if not resolved:
        raise ConfigurationError("no controller to evaluate: name one or more, or 'all' for the baselines")
    seed_list = checked_seeds(seeds)
    check_workers(workers)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        refuse_existing_results(out)
        check_output_folder(out)
    jobs = [(c, scenario_spec, p, s) for c in resolved for p in period_list for s in seed_list]
    runs: dict[tuple[int, str, int], RunRecord] = {}
    failures: list[tuple[str, str, int, str]] = []
    bar = _progress(len(jobs), progress)
    in_pool = {id(c): workers != 0 and _picklable(c) for c in resolved}
    parallel = [j for j in jobs if in_pool[id(j[0])]]
    local = [j for j in jobs if not in_pool[id(j[0])]]
    index = {id(c): k for k, c in enumerate(resolved)}
    if parallel:
        count = workers or min(os.cpu_count() or 1, len(parallel))
        for (c, _, p, s), record, error in _run_in_pool(parallel, count):
            if record is not None:
                runs[(index[id(c)], p, s)] = record
            else:
                failures.append((c.name, p, s, error))
            bar.update(1)
    for c, _, p, s in local:
        try:
            runs[(index[id(c)], p, s)] = run_one(c, scenario_spec, p, s)
        except Exception as exc:  # noqa: BLE001
            failures.append((c.name, p, s, _describe(exc)))
        bar.update(1)
    bar.close()
    order = {p: k for k, p in enumerate(period_list)}
    ordered = [runs[key] for key in sorted(runs, key=lambda k: (k[0], order[k[1]], k[2]))]
    settings = {"scenario": scenario_spec.id, "controllers": [c.name for c in resolved],
                "periods": period_list, "seeds": seed_list}  # fmt: skip
    if checkpoint is not None:
        settings["checkpoint"] = str(checkpoint)
    evaluation = Evaluation(ordered, sorted(failures), settings)
    if out is not None:
        write_results(evaluation, out)
    return evaluation


FLOOR_FIELDS = ("period", "seed", "floor_delay_s", "vehicles")
"""Columns of ``floor.csv`` (see :func:`delay_floor`)."""


def delay_floor(
    scenario: str = "douglas-70th-v0",
    periods: str | Sequence[str] = "evening",
    seeds: str | Iterable[int] = "0-9",
    workers: int | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """The delay no signal timing can remove: per (period, seed), the mean delay per vehicle when no
    vehicle meets a red.

    Each period is run once per direction group with that group held green at every signal
    (:class:`~signal_marl.controllers.HoldGroupController`, same seed, so the same vehicles); a
    vehicle's floor is its lowest delay over those runs, the one where its own movement never turned
    red. What is left is car following on the approaches (slower drivers ahead, driver imperfection)
    and crossing the junction. Subtracting it from a controller's mean delay gives the delay the
    signal causes."""
    groups = sorted({group for plan in spec(scenario).plans for group in plan.groups})
    holds = [HoldGroupController(group) for group in groups]
    result = evaluate(holds, scenario, periods, seeds, workers=workers, progress=progress)
    if result.failures:
        controller, period, seed, error = result.failures[0]
        raise SimulationError(f"the {controller} run of {period} seed {seed} failed: {error}")
    lowest: dict[tuple[str, int], dict[str, float]] = {}
    for run in result.runs:
        for vehicle in run.vehicles:
            delays = lowest.setdefault((vehicle["period"], vehicle["seed"]), {})
            delays[vehicle["vehicle"]] = min(delays.get(vehicle["vehicle"], math.inf), vehicle["delay_s"])
    return [
        {
            "period": period,
            "seed": seed,
            "floor_delay_s": mean_or_nan(delays.values()),
            "vehicles": len(delays),
        }
        for (period, seed), delays in lowest.items()
    ]


_WORKER_DIED = "its worker process died during the run (SUMO aborted, or the process was killed)"
_NO_WORKER_STARTED = (
    "the evaluation's worker processes ended before any run began (their error is printed above). "
    "Workers start by importing the main module: in a script, call evaluate() under "
    '`if __name__ == "__main__":`, or pass workers=0 to run in this process'
)


def _describe(exc: BaseException) -> str:
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


def _progress(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="evaluating", unit="run", disable=not enabled)


def write_results(evaluation: Evaluation, out: Path) -> None:
    """Write the CSV and Markdown result files into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "summary.csv", SUMMARY_FIELDS, evaluation.summary)
    steps = [row for run in evaluation.runs for row in run.steps]
    step_fields = list(dict.fromkeys(key for row in steps for key in row)) or ["controller"]
    write_csv(out / "steps.csv", step_fields, steps)
    write_csv(out / "greens.csv", GREEN_FIELDS, [g for run in evaluation.runs for g in run.greens])
    queue_seconds = [row for run in evaluation.runs for row in run.queue_seconds]
    write_csv(out / "queue_seconds.csv", QUEUE_SECONDS_FIELDS, queue_seconds)
    write_csv(out / "vehicles.csv", VEHICLE_FIELDS, [v for run in evaluation.runs for v in run.vehicles])
    write_csv(
        out / "failures.csv", FAILURE_FIELDS,
        [dict(zip(FAILURE_FIELDS, f, strict=True)) for f in evaluation.failures],
    )  # fmt: skip
    record = {**evaluation.settings, "software": software_versions()}
    atomic_write_text(out / "evaluation.json", json.dumps(record, indent=2) + "\n")
    # summary.md last: when it is there, all is written
    atomic_write_text(
        out / "summary.md", summary_markdown(evaluation.summary, evaluation.settings.get("scenario"))
    )


_TEXT_FIELDS = frozenset({"controller", "period", "agent", "group", "vehicle", "status", "error"})
"""Columns of the result files that hold text; every other one holds numbers."""
_STEP_FIELDS = ("controller", "period", "seed", "agent", "time_s", "step_s", "phase", "queue_veh")
"""The columns every ``steps.csv`` starts with (the direction groups' and lanes' follow)."""
_INTEGER = re.compile(r"-?[0-9]+")


def load_results(folder: Path | str) -> Evaluation:
    """An evaluation folder written by :func:`evaluate`, read back: its runs (numbers as numbers, an
    empty cell as NaN), failures and ``evaluation.json`` (``settings``, with ``"software"``).

    A folder that is not whole, or whose files another program wrote, is refused with what is wrong."""
    folder = Path(folder)
    settings = load_record(folder)
    runs: dict[tuple[str, str, int], RunRecord] = {}
    for row in load_summary(folder):
        if _run_key(row) in runs:
            raise ConfigurationError(f"{folder / 'summary.csv'} holds the run {_run_key(row)} twice")
        runs[_run_key(row)] = RunRecord(summary=row)
    for name, kind, fields in (("steps.csv", "steps", _STEP_FIELDS), ("greens.csv", "greens", GREEN_FIELDS),
                               ("queue_seconds.csv", "queue_seconds", QUEUE_SECONDS_FIELDS),
                               ("vehicles.csv", "vehicles", VEHICLE_FIELDS)):  # fmt: skip
        for row in _read_rows(folder / name, fields):
            run = runs.get(_run_key(row))
            if run is None:
                raise ConfigurationError(f"{folder / name} holds a row of a run summary.csv does not: {row}")
            getattr(run, kind).append(row)
    failures = [
        tuple(r[k] for k in FAILURE_FIELDS) for r in _read_rows(folder / "failures.csv", FAILURE_FIELDS)
    ]
    return Evaluation(list(runs.values()), failures, settings)


def load_record(folder: Path | str) -> dict[str, Any]:
    """The ``evaluation.json`` of an evaluation folder: what was asked and the software that ran it."""
    record = Path(folder) / "evaluation.json"
    if not record.is_file():
        raise ConfigurationError(
            f"{folder} holds no evaluation.json: give a folder written by 'signal-marl evaluate' or "
            "'signal-marl reproduce' (DIR/evaluation) of this version"
        )
    try:
        settings = json.loads(record.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ConfigurationError(f"{record} is not a readable record of an evaluation ({error})") from None
    kinds = {"scenario": str, "controllers": list, "periods": list, "seeds": list, "software": dict}
    if not isinstance(settings, dict) or any(not isinstance(settings.get(k), t) for k, t in kinds.items()):
        raise ConfigurationError(
            f"{record} is not a record of an evaluation: it needs {', '.join(kinds)} (got {settings!r:.200})"
        )
    return settings


def load_summary(folder: Path | str) -> list[dict[str, Any]]:
    """The rows of an evaluation folder's ``summary.csv`` alone (:data:`SUMMARY_FIELDS`)."""
    return _read_rows(Path(folder) / "summary.csv", SUMMARY_FIELDS)


def load_floor(folder: Path | str) -> list[dict[str, Any]]:
    """The rows of an evaluation folder's ``floor.csv`` (:data:`FLOOR_FIELDS`)."""
    return _read_rows(Path(folder) / FLOOR_FILE, FLOOR_FIELDS)


def _run_key(row: Mapping[str, Any]) -> tuple[str, str, int]:
    return row["controller"], row["period"], row["seed"]


def _read_rows(path: Path, fields: Sequence[str]) -> list[dict[str, Any]]:
    """The rows of a result file whose header starts with ``fields``, each cell back to what
    :func:`write_csv` was given."""
    if not path.is_file():
        raise ConfigurationError(f"{path} is missing: the evaluation folder is not whole")
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            rows = list(reader)
            header = reader.fieldnames or []
    except UnicodeDecodeError as error:
        raise ConfigurationError(
            f"{path} is not UTF-8 text ({error.reason} at byte {error.start}): not a result file"
        ) from None
    if rows and tuple(header[: len(fields)]) != tuple(fields):  # (a file of no run may hold less)
        raise ConfigurationError(f"{path} has the columns {header}, not {list(fields)}: not a result file")
    for number, row in enumerate(rows, start=2):
        if None in row or None in row.values():
            raise ConfigurationError(f"{path} line {number} does not have the header's {len(header)} cells")
    try:
        return [{k: v if k in _TEXT_FIELDS else _number(v) for k, v in row.items()} for row in rows]
    except ValueError as error:
        raise ConfigurationError(f"{path}: {error}") from None


def _number(text: str) -> int | float:
    if text == "":
        return math.nan
    if _INTEGER.fullmatch(text) and text != "-0":  # (write_csv writes -0.0 as -0)
        return int(text)
    return float(text)  # (a ValueError names the cell)


def write_csv(path: Path, fields: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    """Write ``rows`` under the header ``fields`` (floats to 6 significant digits, NaN as empty)."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(fields), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _format(v) for k, v in row.items()})
    atomic_write_text(path, text.getvalue())


def _format(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


def confidence_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval over ``values``."""
    from scipy import stats

    data = [v for v in values if not math.isnan(v)]
    if not data:
        return math.nan, math.nan
    mean = statistics.fmean(data)
    if len(data) < 2:
        return mean, math.nan
    half = stats.t.ppf(0.5 + level / 2, len(data) - 1) * statistics.stdev(data) / math.sqrt(len(data))
    return mean, float(half)


@dataclass(frozen=True)
class PairedComparison:
    """One controller against another in one period, seed by seed (see :func:`paired_comparison`)."""

    seeds: int
    difference: tuple[float, float]
    """Mean and 95% half-width of the controller's value minus the other's, per seed."""
    ratio: tuple[float, float]
    """Mean and 95% half-width of the controller's value over the other's, per seed."""
    lower: int
    """On how many seeds the controller's value was the lower."""


def paired_comparison(
    rows: Sequence[Mapping[str, Any]], controller: str, against: str, key: str = "mean_delay_s"
) -> dict[str, PairedComparison]:
    """Per period, ``controller``'s ``key`` against ``against``'s on the seeds both ran (a failed or
    empty value leaves its seed out; a ratio over zero is left out of the ratio). A seed gives every
    controller the same arrivals, so the per-seed difference and ratio are rid of most of what the
    seeds' demand does to both (common random numbers). ``rows``: :attr:`Evaluation.summary` or the
    rows of a ``summary.csv``."""
    values: dict[tuple[str, str], dict[int, float]] = {}
    for row in rows:
        by_seed = values.setdefault((row["controller"], row["period"]), {})
        seed = int(row["seed"])
        if seed in by_seed:
            raise ConfigurationError(
                f"two rows of {row['controller']!r}, period {row['period']!r}, seed {seed}: "
                "compare the rows of one evaluation"
            )
        value = row[key]
        by_seed[seed] = math.nan if value in ("", None) else float(value)
    known = sorted({c for c, _ in values})
    for name in (controller, against):
        if name not in known:
            raise ConfigurationError(f"no rows of controller {name!r} to compare; the rows have {known}")
    result = {}
    for period in dict.fromkeys(p for _, p in values):
        mine, theirs = values.get((controller, period), {}), values.get((against, period), {})
        pairs = [(mine[s], theirs[s]) for s in sorted(mine.keys() & theirs.keys())]
        pairs = [(a, b) for a, b in pairs if not (math.isnan(a) or math.isnan(b))]
        if pairs:
            result[period] = PairedComparison(
                seeds=len(pairs),
                difference=confidence_interval([a - b for a, b in pairs]),
                ratio=confidence_interval([a / b if b else math.nan for a, b in pairs]),
                lower=sum(a < b for a, b in pairs),
            )
    return result


def format_interval(mean: float, half: float) -> str:
    """``mean ± half`` to two decimals (``-`` for no mean, the mean alone for no interval)."""
    if math.isnan(mean):
        return "-"
    return f"{mean:.2f}" + ("" if math.isnan(half) else f" ± {half:.2f}")


def summary_markdown(rows: Sequence[Mapping[str, Any]], scenario: str | None = None) -> str:
    """Controller-by-period tables of means with 95% confidence intervals across seeds (of
    ``scenario``, when it is given)."""
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    periods = list(dict.fromkeys(r["period"] for r in rows))
    seeds = sorted({r["seed"] for r in rows})
    if not rows:
        return "# Evaluation summary\n\nNo run finished: nothing to summarise (see failures.csv).\n"
    lines = [
        "# Evaluation summary",
        "",
        *([f"Scenario `{scenario}`.", ""] if scenario else []),
        f"Means over {len(seeds)} seeds ({_seed_text(seeds)}) with 95% confidence intervals (Student t)"
        "; (n = k): a mean over the k seeds whose runs finished."
        if len(seeds) > 1
        else f"Values of one seed ({_seed_text(seeds)}): one seed gives no confidence interval.",
        "",
    ]
    metrics = [
        ("mean_delay_s", "Mean delay per vehicle (s)"),
        ("mean_queue_veh", "Mean queue per intersection (veh)"),
        ("throughput_veh", "Throughput (veh)"),
        ("mean_travel_time_s", "Mean travel time of arrived vehicles (s)"),
        ("mean_stops", "Mean stops per vehicle"),
        ("not_inserted", "Vehicles never inserted"),
        ("teleports", "Teleports"),
    ]
    for key, title in metrics:
        lines += [f"## {title}", "", "| controller | " + " | ".join(periods) + " |",
                  "|---|" + "---|" * len(periods)]  # fmt: skip
        for controller in controllers:
            cells = []
            for period in periods:
                values = [
                    float(r[key]) for r in rows if r["controller"] == controller and r["period"] == period
                ]
                short = f" (n = {len(values)})" if len(values) != len(seeds) else ""
                cells.append(format_interval(*confidence_interval(values)) + short)
            lines.append(f"| {controller} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _seed_text(seeds: Sequence[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))
