"""``signal-marl reproduce``: train the paper's agent, evaluate it beside every baseline, write a report.

Stages (each timed in the report): train with `signal_marl.training.train` (or take
``checkpoint``), evaluate ``dqn`` and every baseline on the three periods over seeds the agent
never trained on, measure the no-signal delay floor on the same seeds
(`delay_floor`, ``OUT/evaluation/floor.csv``), draw the paper's figures,
and write ``OUT/report.md``.

``baselines_from`` takes the baselines' runs and the floor from an earlier ``reproduce`` folder of
the same scenario, seeds and software instead of running them again (they do not depend on the
agent), so a new checkpoint is evaluated and reported in the time of its own runs.

An interrupted run (Ctrl-C or SIGTERM saves the training's checkpoint first) continues with
``resume``: the training from its last checkpoint (a finished one is kept), then every later stage
again, replacing what an earlier attempt of them wrote.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType

from signal_marl.cache import atomic_write_text
from signal_marl.controllers import BASELINES
from signal_marl.errors import ConfigurationError
from signal_marl.evaluation import (
    check_output_folder,
    check_workers,
    checked_seeds,
    delay_floor,
    evaluate,
    refuse_existing_results,
)
from signal_marl.figures import caption
from signal_marl.registry import spec as scenario_spec
from signal_marl.results import (
    FLOOR_FIELDS,
    FLOOR_FILE,
    RESULT_FILES,
    Evaluation,
    format_interval,
    load_floor,
    load_record,
    load_results,
    load_summary,
    mean_or_nan,
    paired_comparison,
    summary_markdown,
    write_csv,
    write_results,
)
from signal_marl.targets import Targets, project_targets
from signal_marl.versions import software_versions

EVALUATION_SEEDS = "10000-10004"
"""Held out: training episode ``k`` of a run with seed ``s`` uses seed ``s * 1000003 + k``."""


PRESET_NOTE = """\
The `paper` preset is Tan et al.'s recipe as published: plain DQN on the paper's observation and
reward, 3 s keep steps, training demand U(135, 2400) veh/h per approach. The `default` preset changes
what kept it from beating actuated control here:

- observation `extended`: per lane also the vehicles on the 55 m presence detector and between the
  advance loop and the stop bar (input-output count). With queues alone the agent cannot tell
  whether traffic is still arriving on green, which is what actuated control acts on;
- reward `halting-time`: minus the halting vehicle-seconds of the step (the stopped delay it added).
  The paper's reward counts its queue terms once per decision whatever the step lasts, so a 15 s
  change looks as cheap as a 3 s keep; the target is also discounted by simulated time
  (gamma per 3 s, gamma**5 across a change);
- keep steps of 1 s (a change still serves 4 s yellow, 1 s all-red and 10 s minimum green), with one
  gradient step every 3 decisions, as many as the paper's 3 s steps give;
- greens max out at 60 s (`max_out`), in training and here, as in a field controller (and in the
  `sumo-actuated` and `pretimed` baselines; `actuated`'s max-out timer runs only while a vehicle
  waits on red, so with none waiting its green rests past 60 s): the agent's keep is masked there. Without it
  a policy can hold one approach red for good, and the validations of training now and then caught
  such a collapse (hundreds of seconds of delay);
- Double DQN, observations scaled to order one, rewards scaled by 0.01, Huber loss;
- training demand `train-hours`: an hour of the volume table per episode, every approach scaled by
  U(0.75, 1.25), on the run's own seeds (never the evaluation seeds);
- every 25 episodes the greedy policy is run on seed 20000 of the three periods (by default:
  `validation_seeds`, `validation_periods`) and the best one is
  kept (`best.pt`, which `reproduce` evaluates after a `default` training; the `paper` preset does
  not validate, so its last policy is evaluated)."""


def training_network_note(scenario_id: str) -> str:
    """Where the presets train on ``scenario_id``, for the report's configuration."""
    scenario = scenario_spec(scenario_id)
    if scenario.training_sources is None:
        return (
            f"`{scenario.id}` defines no training network: both presets train on its full network and "
            "drop vehicles that wait 120 s to enter it."
        )
    return (
        f"Both presets train on the training network of `{scenario.id}` (the same signals, lanes and "
        "detectors, with shorter approaches and exits, beyond every detector, so the agent's readings are "
        "the same) and drop vehicles that wait 120 s to enter it."
    )


def load_training() -> ModuleType:
    """`signal_marl.training`, which needs the package's ``train`` extra (torch, torchrl, tyro)."""
    try:
        import signal_marl.training as training
    except ImportError as exc:
        raise ConfigurationError(
            f"training needs the package's train extra ({exc}): pip install -e '.[train]'"
        ) from None
    return training


def reproduce(
    out: Path,
    scenario: str | None = None,
    episodes: int | None = None,
    checkpoint: Path | None = None,
    preset: str | None = None,
    seeds: str = EVALUATION_SEEDS,
    workers: int | None = None,
    progress: bool = True,
    resume: bool = False,
    baselines_from: Path | None = None,
    targets: Targets | None = None,
) -> Path:
    """Run every stage into ``out`` and return the path of ``report.md`` (``resume``: continue an
    interrupted run in ``out``, see above; ``preset``: the training's, ``"default"`` unless the resumed
    run's own; ``scenario``: the checkpoint's or the resumed run's own, else the reference one;
    ``baselines_from``: an earlier ``reproduce`` folder whose baselines and floor to take, see above;
    ``targets``: what the report checks the DQN's delay against, default the project's,
    `project_targets`)."""
    out = Path(out)
    if (out / "report.md").exists():
        raise ConfigurationError(f"{out} already holds a report; choose another folder or remove it")
    if (out / "summary.csv").exists() or (out / "evaluation.json").exists():  # its figures/ would go
        raise ConfigurationError(
            f"{out} holds an evaluation's results: give reproduce a folder of its own (it writes its "
            "evaluation into OUT/evaluation and its figures into OUT/figures)"
        )
    seed_list = checked_seeds(seeds)  # bad evaluation settings are refused now, not after the training
    check_workers(workers)
    if checkpoint is not None and (episodes is not None or preset is not None):
        raise ConfigurationError(
            "episodes and preset set the training, and with a checkpoint there is none: give either"
        )
    stages: dict[str, float] = {}
    training = load_training()
    if checkpoint is not None:
        # a bad file, or another scenario's than the one given, is refused before anything is removed
        scenario = training.load_checkpoint(Path(checkpoint), scenario)["scenario"]
        _refuse_seeds_used(seed_list, training.checkpoint_seeds(Path(checkpoint)))
    earlier = _earlier_evaluation(Path(baselines_from), out) if baselines_from is not None else None
    if earlier is not None and checkpoint is not None:  # (a training's scenario is checked below)
        _check_earlier_baselines(earlier, scenario, seed_list)
    if not resume:  # an occupied folder is found now, not after the training
        if checkpoint is None:
            training.refuse_existing_run(out / "training")
        refuse_existing_results(out / "evaluation")
    if checkpoint is None:
        if resume and not (out / "training" / "checkpoint.pt").exists():
            raise ConfigurationError(
                f"nothing to resume in {out}: it holds no training checkpoint ({out / 'training'}); "
                "run without --resume, or give the --checkpoint the earlier attempt evaluated"
            )
        if resume:
            given = {"preset": preset, "scenario": scenario}
            run = training.check_resume(out / "training", {k: v for k, v in given.items() if v is not None})
            preset, scenario = run.preset, run.scenario
            episodes = run.episodes if episodes is None else episodes  # the run keeps its length
        scenario = scenario or "douglas-70th-v0"
        if earlier is not None:
            _check_earlier_baselines(earlier, scenario, seed_list)
        overrides = {"scenario": scenario} | ({"episodes": episodes} if episodes is not None else {})
        try:
            config = training.make_config(preset or "default", **overrides)
        except ValueError as error:  # the configuration's own checks, e.g. of the episodes
            raise ConfigurationError(str(error)) from None
        _refuse_seeds_used(seed_list, training.run_seeds(config, out / "training" if resume else None))
        check_output_folder(out)  # (the evaluation checks its own folder before its first run)
        start = time.perf_counter()
        checkpoint = training.train(config, out / "training", resume=resume, progress=progress)
        stages["training, resumed" if resume else "training"] = time.perf_counter() - start
    if resume:  # the later stages run again on the checkpoint
        for path in [out / "evaluation" / name for name in (*RESULT_FILES, FLOOR_FILE)]:
            path.unlink(missing_ok=True)
    start = time.perf_counter()
    if baselines_from is None:
        result = evaluate(["dqn", *BASELINES], scenario, "all", seed_list, out_dir=out / "evaluation",
                          workers=workers, progress=progress, checkpoint=checkpoint)  # fmt: skip
        stages["evaluation"] = time.perf_counter() - start
        start = time.perf_counter()
        floor = delay_floor(scenario, "all", seed_list, workers=workers, progress=progress)
        stages["no-signal floor"] = time.perf_counter() - start
    else:
        check_output_folder(out / "evaluation")  # as evaluate does with its own out_dir, before the runs
        agent = evaluate("dqn", scenario, "all", seed_list, workers=workers, progress=progress,
                         checkpoint=checkpoint)  # fmt: skip
        result = _with_earlier_baselines(agent, earlier)
        write_results(result, out / "evaluation")
        floor = load_floor(earlier)
        stages["evaluation of the dqn alone"] = time.perf_counter() - start
    write_csv(out / "evaluation" / FLOOR_FILE, FLOOR_FIELDS, floor)  # drawn on the delay figure
    start = time.perf_counter()
    from signal_marl.figures import plot_results

    figures = plot_results(out / "evaluation", out / "figures")
    stages["figures"] = time.perf_counter() - start
    report = out / "report.md"
    atomic_write_text(
        report,
        _report_text(out, Path(checkpoint), result, floor, figures, stages, targets),
    )
    return report


_SAME_SOFTWARE = ("signal_marl", "signal_marl source", "eclipse-sumo", "libsumo", "numpy", "python")
"""What must not have changed for the baselines' runs to stand for today's."""


def _earlier_evaluation(folder: Path, out: Path) -> Path:
    """The evaluation folder of an earlier ``reproduce`` folder (or that folder itself), never the
    one this report writes into (which a resumed run clears)."""
    evaluation = folder / "evaluation" if (folder / "evaluation").is_dir() else folder
    if evaluation.resolve() == (out / "evaluation").resolve():
        raise ConfigurationError(
            f"--baselines-from {folder} is this run's own folder: give the folder of an earlier report"
        )
    return evaluation


def _check_earlier_baselines(evaluation: Path, scenario: str, seeds: Sequence[int]) -> None:
    """Refuse an earlier evaluation whose baselines and floor cannot stand for this report's: another
    scenario, seeds, periods or software, a baseline missing, a run missing or failed, no floor."""
    asked = load_record(evaluation)
    periods = list(scenario_spec(scenario).periods)
    for key, value in {"scenario": scenario, "seeds": list(seeds), "periods": periods}.items():
        if asked[key] != value:
            raise ConfigurationError(
                f"the baselines of {evaluation} ran with {key} {asked[key]!r}, this report needs "
                f"{value!r}: give a folder evaluated so, or leave --baselines-from out"
            )
    now = software_versions()
    changed = [f"{n} {asked['software'].get(n)} (now {now[n]})" for n in _SAME_SOFTWARE
               if asked["software"].get(n) != now[n]]  # fmt: skip
    if changed:
        raise ConfigurationError(f"the baselines of {evaluation} ran on other software: {', '.join(changed)}")
    wanted = {(b, p, s) for b in BASELINES for p in periods for s in seeds}
    summary = load_summary(evaluation)
    missing = sorted(wanted - {(r["controller"], r["period"], r["seed"]) for r in summary})
    if missing:
        raise ConfigurationError(f"{evaluation} lacks {len(missing)} baseline run(s), e.g. {missing[0]}")
    floor = {(r["period"], r["seed"]) for r in load_floor(evaluation)}
    if floor != {(p, s) for p in periods for s in seeds}:
        raise ConfigurationError(
            f"{evaluation / FLOOR_FILE} does not hold the floor of every period and seed"
        )


def _with_earlier_baselines(agent: Evaluation, evaluation: Path) -> Evaluation:
    """The dqn's evaluation with the baselines' runs of an earlier one, in the order of a whole one."""
    earlier = load_results(evaluation)
    order = {name: k for k, name in enumerate(BASELINES)}
    periods = {p: k for k, p in enumerate(agent.settings["periods"])}
    baselines = sorted(
        (run for run in earlier.runs if run.summary["controller"] in order),
        key=lambda run: (
            order[run.summary["controller"]],
            periods[run.summary["period"]],
            run.summary["seed"],
        ),
    )
    settings = {**agent.settings, "controllers": ["dqn", *BASELINES], "baselines_from": str(evaluation),
                "baselines_software": earlier.settings["software"]}  # fmt: skip
    return Evaluation(agent.runs + baselines, agent.failures, settings)


def _refuse_seeds_used(seeds: Sequence[int], used: set[int]) -> None:
    """The agent is evaluated on seeds it never trained or was validated on."""
    seen = sorted(used.intersection(seeds))
    if seen:
        raise ConfigurationError(
            f"evaluation seed(s) {seen} are among those the agent trained or was validated on; "
            f"choose others (the default {EVALUATION_SEEDS} are none of the default validation's)"
        )


def _report_text(
    out: Path,
    checkpoint: Path,
    result,
    floor: Sequence[dict],
    figures: Sequence[Path],
    stages: dict[str, float],
    targets: Targets | None = None,
) -> str:
    payload = load_training().load_checkpoint(checkpoint)
    config = payload["config"]
    rows = result.summary
    periods = list(dict.fromkeys(r["period"] for r in rows))
    several = len({r["seed"] for r in rows}) > 1  # seeds enough for an interval

    def mean_delay(controller: str, period: str) -> float:
        values = [r["mean_delay_s"] for r in rows if r["controller"] == controller and r["period"] == period]
        return mean_or_nan(values)

    lines = [
        "# signal_marl: the paper's DQN agent against pre-timed and actuated control",
        "",
        f"Scenario `{payload['scenario']}`; DQN checkpoint `{_relative(checkpoint, out)}` "
        f"(the policy after {payload['counters']['episodes']} of {config['episodes']} training episodes, "
        f"{payload['counters']['frames']} decisions; preset `{config['preset']}`). Evaluation seeds were "
        "never used in training."
        + (
            f" The baselines' runs and the no-signal floor are those of "
            f"`{result.settings['baselines_from']}` (`--baselines-from`: the same scenario, seeds, periods "
            "and software)."
            if result.settings.get("baselines_from")
            else ""
        ),
        "",
        "## Targets (mean delay per vehicle)",
        "",
        *_targets_table(targets or project_targets(), periods, mean_delay),
    ]
    lines += [
        "", "## Delay the signal causes", "",
        "Part of every vehicle's delay is not the signal's: slower drivers ahead on the one-lane approaches,",
        "driver imperfection and crossing the junction. The no-signal floor is the mean delay per vehicle",
        "when no vehicle meets a red (each period run once per direction group with that group held green,",
        "each vehicle taken from the run where its movement never turned red; `evaluation/floor.csv`,",
        "the dashed line of `delay_by_controller.png`). What is above it is the delay the signal causes.",
        "",
        "| period | no-signal floor (s) | dqn - floor (s) | sumo-actuated - floor (s) | actuated - floor (s) "
        "| dqn / sumo-actuated, above the floor |",
        "|---|---|---|---|---|---|",
    ]  # fmt: skip
    for period in periods:
        base = mean_or_nan([f["floor_delay_s"] for f in floor if f["period"] == period])
        dqn, sumo, act = (mean_delay(c, period) - base for c in ("dqn", "sumo-actuated", "actuated"))
        lines.append(f"| {period} | {base:.2f} | {dqn:.2f} | {sumo:.2f} | {act:.2f} | {dqn / sumo:.2f} |")
    lines += [
        "", "## The agent against each baseline, seed by seed", "",
        "Each seed gives every controller the same arrivals, so comparing two controllers seed by seed",
        "rids the comparison of most of what the seeds' demand does to both. Mean and 95% confidence",
        "interval over the seeds of the dqn's mean delay minus the baseline's and of the dqn's over the",
        "baseline's (the mean of the per-seed ratios, not the ratio of the means above), and on how many",
        "seeds the dqn's was the lower."
        + ("" if several else " One seed gives no interval."),
        "",
        "| period | baseline | dqn - baseline (s) | dqn / baseline, per seed | dqn lower on |",
        "|---|---|---|---|---|",
    ]  # fmt: skip
    ran = {r["controller"] for r in rows}  # a controller whose every run failed is listed below
    pairs = {b: paired_comparison(rows, "dqn", b) for b in BASELINES if b in ran and "dqn" in ran}
    for period in periods:
        for baseline, by_period in pairs.items():
            if (pair := by_period.get(period)) is not None:
                lines.append(
                    f"| {period} | {baseline} | {format_interval(*pair.difference)} | "
                    f"{format_interval(*pair.ratio)} | {pair.lower} of {pair.seeds} |"
                )
    if result.failures:
        lines += ["", "Failed runs:", ""] + [f"- {c} {p} seed {s}: {e}" for c, p, s, e in result.failures]
    summary = summary_markdown(rows).split("\n", 2)[2].replace("\n## ", "\n### ")  # its title dropped
    heading = "means over seeds, 95% confidence intervals" if several else "one seed, no intervals"
    lines += ["", f"## Comparison ({heading})", "", summary]
    lines += ["## Figures", ""]
    for png in (p for p in figures if p.suffix == ".png"):
        lines += [f"![{png.stem}]({_link(png, out)})", "", f"*{caption(png)}*", ""]
    curve = checkpoint.parent / "training_curve.png"
    if curve.exists():
        lines += ["", "## Training curve", "", f"![training curve]({_link(curve, out)})"]
    lines += [
        "", "## Configuration", "",
        PRESET_NOTE, "", training_network_note(config["scenario"]),
        "", "```json", json.dumps(config, indent=2), "```", "",
        "## Wall time per stage", "", "| stage | wall time (s) |", "|---|---|",
        *[f"| {stage} | {seconds:.1f} |" for stage, seconds in stages.items()], "",
        *_software_table(payload.get("software")), "",
    ]  # fmt: skip
    return "\n".join(lines)


def _software_table(training: dict[str, str] | None) -> list[str]:
    """The versions this report was made with, beside those of the training's last checkpoint (which
    a checkpoint from before they were recorded lacks)."""
    now = software_versions()
    if training is None:
        header, rows = "| | this report |\n|---|---|", [f"| {k} | {v} |" for k, v in now.items()]
    else:
        header = "| | this report | the training (its last checkpoint) |\n|---|---|---|"
        names = dict.fromkeys([*now, *training])
        rows = [f"| {k} | {now.get(k, '-')} | {training.get(k, '-')} |" for k in names]
    return ["## Software", "", header, *rows]


def _targets_table(
    targets: Targets, periods: Sequence[str], mean_delay: Callable[[str, str], float]
) -> list[str]:
    """Per period, the controller's mean delay and each baseline's, and whether each target is met."""
    mine = targets.controller
    header = [f"{mine} (s)"]
    for target in targets.targets:
        base = target.baseline
        check = (
            f"{mine} < {base}"
            if target.ratio_at_most is None
            else f"{mine} / {base} (target <= {target.ratio_at_most:g})"
        )
        header += [f"{base} (s)", check]
    lines = ["| period | " + " | ".join(header) + " |", "|---|" + "---|" * len(header)]
    for period in periods:
        delay = mean_delay(mine, period)
        cells = [f"{delay:.2f}"]
        for target in targets.targets:
            base = mean_delay(target.baseline, period)
            mark = _mark(target.met(delay, base))
            cells += [f"{base:.2f}", mark if target.ratio_at_most is None else f"{delay / base:.2f} {mark}"]
        lines.append(f"| {period} | " + " | ".join(cells) + " |")
    return lines


def _mark(ok: bool) -> str:
    return "(met)" if ok else "(not met)"


def _link(path: Path, base: Path) -> str:
    """``path`` as a link in a Markdown file in ``base``: relative to it, wherever it lies."""
    return Path(os.path.relpath(Path(path).resolve(), Path(base).resolve())).as_posix()


def _relative(path: Path, base: Path) -> str:
    """``path`` as the report names it in its text: below ``base`` relative to it, else as given."""
    try:
        return str(Path(path).resolve().relative_to(Path(base).resolve()))
    except ValueError:
        return str(path)
