"""The evaluation harness: run controllers on the same demand, seeds and sensors, and record everything.

``evaluate(controllers, scenario, periods, seeds, out_dir)`` runs every (controller, period, seed) in
worker processes (libsumo runs one simulation per process) and returns, and with ``out_dir`` writes:

- ``summary.csv``: one row per run (see `SUMMARY_FIELDS`); ``summary.md``:
  means with 95% confidence intervals across seeds, controller by period;
- ``steps.csv``: per environment step and agent, the phase and the true queue (time-mean over the
  step) per direction group and per lane;
- ``greens.csv``: every completed green with the paper's max-out countdown (max green - green);
- ``queue_seconds.csv``: per agent and direction group, the simulated seconds spent at each queue
  length (the true halting vehicles on the group's incoming lanes, read every second);
- ``vehicles.csv``: every vehicle demanded: arrived, still in the network or never inserted, with
  travel time, delay (time loss + insertion delay), waiting time and stops;
- ``failures.csv``: runs that failed, with their seed and error (the others are kept);
- ``evaluation.json``: what was asked (scenario, controllers, periods, seeds) and the versions of
  the software that ran it (`software_versions`).
"""

from __future__ import annotations

import math
import numbers
import os
import pickle
import re
import tempfile
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.controllers import (
    BASELINES,
    Controller,
    ControllerContext,
    CoordinatedActuatedController,
    HoldGroupController,
    make_controller,
)
from signal_marl.errors import ConfigurationError, SimulationError
from signal_marl.pool import describe, run_in_pool
from signal_marl.registry import Scenario, spec
from signal_marl.results import FLOOR_FILE, RESULT_FILES, Evaluation, RunRecord, mean_or_nan, write_results
from signal_marl.runner import run_one
from signal_marl.specs import ClairvoyantSpec, ControllerSpec, CoordinatedSpec, TrainedSpec, parse_controller

Policy = Callable[[Mapping[str, np.ndarray], Mapping[str, dict]], dict[str, int]]


MAX_SEEDS = 100_000
"""The most seeds one text of seeds may name (each is a simulated run per controller and period)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"``, ``"0,2,5-7"`` -> a sorted list of distinct non-negative seeds (at most
    `MAX_SEEDS`)."""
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
    """Seeds as text (`parse_seeds`) or whole numbers >= 0 -> a sorted list of distinct seeds;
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
    """Wraps a plain ``policy(observations, infos) -> actions`` callable as a `Controller`."""

    decision_s = None
    max_out = False
    program = "agent"
    observation = "paper"

    def __init__(self, policy: Policy, name: str = "policy") -> None:
        self.policy, self.name = policy, name

    def reset(self, context: ControllerContext) -> None:
        """Pass the episode's context on to the policy's own ``reset``, if it has one."""
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset(context)

    def act(self, observations, infos):
        """The policy's actions for these observations and infos."""
        return self.policy(observations, infos)


def resolve_controllers(
    controllers: str | Controller | Policy | Sequence[Any],
    checkpoint: Path | str | None = None,
    scenario: str | None = None,
) -> list[Controller]:
    """Controllers from names (``"all"``: the baselines; ``"dqn"``: the policy in ``checkpoint``,
    checked against ``scenario``; ``"clairvoyant"``: the rollout planner's bound, and its variants
    such as ``"clairvoyant-time-loss-sight-137.9m"`` or ``"clairvoyant-over-dqn"`` (planning over the
    policy in ``checkpoint``), see `signal_marl.experimental.planning`), their specs
    (`signal_marl.specs`), controller objects or plain policies."""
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
        elif isinstance(item, str | ControllerSpec):
            settings = parse_controller(item) if isinstance(item, str) else item
            resolved.append(_built(settings, checkpoint, scenario))
            uses_checkpoint |= isinstance(settings, TrainedSpec) or getattr(settings, "over_trained", False)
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


def _built(spec: ControllerSpec, checkpoint: Path | str | None, scenario: str | None) -> Controller:
    """The controller of ``spec`` (a trained policy's from ``checkpoint``, checked against ``scenario``)."""
    if isinstance(spec, TrainedSpec):
        return _trained(spec.name, checkpoint, scenario)
    if isinstance(spec, ClairvoyantSpec):
        from signal_marl.experimental.planning import ClairvoyantController

        base = _trained(spec.name, checkpoint, scenario) if spec.over_trained else None
        return ClairvoyantController.from_spec(spec, base)
    if isinstance(spec, CoordinatedSpec):
        return CoordinatedActuatedController(spec.cycle_s)
    return make_controller(spec.kind)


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
    """Raise `ConfigurationError` if ``out`` holds an evaluation's result files or a floor
    already: results are never overwritten, and a stale floor would be drawn with new results."""
    existing = [name for name in (*RESULT_FILES, FLOOR_FILE) if (out / name).exists()]
    if existing:
        raise ConfigurationError(
            f"{out} already holds results ({', '.join(existing)}); choose another folder or remove them"
        )


def check_output_folder(out: Path) -> None:
    """Make ``out`` if it is missing; raise `ConfigurationError` unless it is a folder this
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
    `Controller`, a ``policy(observations, infos)`` callable, or a list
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
        for (c, _, p, s), record, error in run_in_pool(run_one, parallel, count):
            if record is not None:
                runs[(index[id(c)], p, s)] = record
            else:
                failures.append((c.name, p, s, error))
            bar.update(1)
    for c, _, p, s in local:
        try:
            runs[(index[id(c)], p, s)] = run_one(c, scenario_spec, p, s)
        except Exception as exc:  # noqa: BLE001
            failures.append((c.name, p, s, describe(exc)))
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
    (`HoldGroupController`, same seed, so the same vehicles); a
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


def _progress(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="evaluating", unit="run", disable=not enabled)
