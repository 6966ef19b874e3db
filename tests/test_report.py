"""`signal-marl reproduce`: it trains or takes a checkpoint, refuses bad settings before it trains,
resumes a stopped run and writes the report."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import platform
import re
import shutil
import sys
from pathlib import Path

import pytest

from signal_marl import ConfigurationError
from signal_marl.cli import main
from signal_marl.controllers import BASELINES
from signal_marl.figures import FIGURE_CAPTIONS
from signal_marl.report import training_network_note
from signal_marl.training import load_checkpoint, save_checkpoint
from tests.conftest import rows, tiny_config


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny run (seed 0, 2 episodes) validated after each episode: its folder and its best.pt."""
    from signal_marl import training

    out = tmp_path_factory.mktemp("dqn")
    return out, training.train(tiny_config(validate_every=1), out, progress=False)


def test_the_stopped_reproduce_names_the_command_that_continues_it():
    from signal_marl.cli import _resume_command, build_parser

    args = build_parser().parse_args(
        ["reproduce", "--out", "my runs/a", "--scenario", "arterial-3-v0", "--seeds", "0-2",
         "--episodes", "150", "--preset", "paper", "--quiet"]
    )  # fmt: skip
    assert _resume_command(args) == (
        "signal-marl reproduce --out 'my runs/a' --resume --scenario arterial-3-v0 --preset paper "
        "--seeds 0-2 --quiet"
    )
    plain = build_parser().parse_args(["reproduce"])
    assert _resume_command(plain) == "signal-marl reproduce --out runs/reproduce --resume"
    reuse = build_parser().parse_args(["reproduce", "--baselines-from", "runs/old", "--quiet"])
    assert _resume_command(reuse) == (
        "signal-marl reproduce --out runs/reproduce --resume --baselines-from runs/old --quiet"
    )


def test_a_stop_names_the_resume_only_once_there_is_something_to_resume(tmp_path, monkeypatch, capsys):
    from signal_marl import report

    def stopped(out, **_):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "reproduce", stopped)
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--quiet"]) == 130  # stopped while torch was imported
    assert capsys.readouterr().err == "stopped before anything was saved: run the same command again\n"
    (out / "training").mkdir(parents=True)
    (out / "training" / "checkpoint.pt").write_bytes(b"saved")
    assert main(["reproduce", "--out", str(out), "--quiet"]) == 130
    assert (
        capsys.readouterr().err
        == f"stopped; continue with: signal-marl reproduce --out {out} --resume --quiet\n"
    )


def test_a_reproduce_with_failed_runs_ends_with_status_1_and_names_them(tmp_path, monkeypatch, capsys):
    from signal_marl import report

    def reproduced(out, **_):
        (out / "evaluation").mkdir(parents=True)
        failures = "controller,period,seed,error\ndqn,evening,10003,SimulationError: SUMO failed\n"
        (out / "evaluation" / "failures.csv").write_text(failures)
        (out / "report.md").write_text("# report\n")
        return out / "report.md"

    monkeypatch.setattr(report, "reproduce", reproduced)
    assert main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 1
    error = capsys.readouterr().err
    assert "FAILED dqn evening seed 10003: SimulationError: SUMO failed" in error
    assert "1 run(s) failed" in error


def test_reproduce_refuses_another_scenarios_checkpoint_before_removing_earlier_results(trained, tmp_path):
    from signal_marl.report import reproduce

    _, checkpoint = trained
    evaluation = tmp_path / "rep" / "evaluation"
    evaluation.mkdir(parents=True)
    (evaluation / "summary.csv").write_text("controller\nfrom an earlier attempt\n")
    with pytest.raises(ConfigurationError, match="was trained on 'douglas-70th-v0', not 'arterial-3-v0'"):
        reproduce(tmp_path / "rep", scenario="arterial-3-v0", checkpoint=checkpoint, seeds="10000",
                  progress=False, resume=True)  # fmt: skip
    assert (evaluation / "summary.csv").read_text() == "controller\nfrom an earlier attempt\n"


def test_reproduce_resumes_an_interrupted_run_and_writes_the_report(trained, tmp_path):
    from signal_marl.report import reproduce

    out, checkpoint = trained
    rep = tmp_path / "rep"
    with pytest.raises(ConfigurationError, match=r"nothing to resume in .*no training checkpoint"):
        reproduce(rep, seeds="10000", progress=False, resume=True)
    (rep / "training").mkdir(parents=True)
    for name in ("checkpoint.pt", "best.pt", "training.csv"):  # a run stopped after its training
        (rep / "training" / name).write_bytes((out / name).read_bytes())
    (rep / "evaluation").mkdir()
    (rep / "evaluation" / "summary.csv").write_text("controller\nfrom an earlier attempt\n")
    before = {name: (rep / "training" / name).read_bytes() for name in ("checkpoint.pt", "training.csv")}
    with pytest.raises(ConfigurationError, match="continue it with --resume"):
        reproduce(rep, episodes=2, seeds="10000", progress=False)
    report = reproduce(rep, seeds="10000", progress=False, resume=True)  # its 2 episodes, not the preset's
    text = report.read_text()
    assert "| training, resumed |" in text
    assert {name: (rep / "training" / name).read_bytes() for name in before} == before  # finished: kept
    assert "## Targets (mean delay per vehicle)" in text
    for period in ("morning", "midday", "evening"):
        assert f"| {period} |" in text
    assert "delay_by_controller.png" in text and "## Wall time per stage" in text
    assert f"*dqn: {FIGURE_CAPTIONS['queue_histogram']}.*" in text
    assert "\n### Mean delay per vehicle (s)\n" in text  # the comparison's tables sit under its heading
    assert "## Delay the signal causes" in text
    delay = {
        (r["controller"], r["period"]): float(r["mean_delay_s"])
        for r in rows(rep / "evaluation" / "summary.csv")
    }
    dqn, act = delay["dqn", "evening"], delay["actuated", "evening"]  # one seed: no interval
    paired = text.split("## The agent against each baseline, seed by seed")[1].split("\n## ")[0]
    table = [line.split(" | ") for line in paired.splitlines() if line.startswith("| ") and " of " in line]
    assert [(p.strip("| "), b) for p, b, *_ in table] == [
        (p, b) for p in ("morning", "midday", "evening") for b in BASELINES
    ]  # every baseline in every period
    (difference, ratio, lower) = next(rest for p, b, *rest in table if (p, b) == ("| evening", "actuated"))
    assert float(difference) == pytest.approx(dqn - act, abs=0.006)
    assert float(ratio) == pytest.approx(dqn / act, abs=0.006) and lower == f"{int(dqn < act)} of 1 |"
    (floor,) = [r for r in rows(rep / "evaluation" / "floor.csv") if r["period"] == "evening"]
    assert 0 < float(floor["floor_delay_s"]) < 15
    controllers = {r["controller"] for r in rows(rep / "evaluation" / "summary.csv")}
    assert controllers == {"dqn", *BASELINES} and "coordinated" in controllers
    with pytest.raises(ConfigurationError, match="already holds a report"):
        reproduce(rep, checkpoint=checkpoint, seeds="10000", progress=False)
    # Another report of the same policy, its baselines and floor taken from this one
    kept = {path.name: path.read_bytes() for path in (rep / "evaluation").iterdir()}
    again = tmp_path / "again"
    text = reproduce(
        again, checkpoint=checkpoint, seeds="10000", progress=False, baselines_from=rep
    ).read_text()
    assert {path.name: path.read_bytes() for path in (rep / "evaluation").iterdir()} == kept  # untouched
    assert (again / "evaluation" / "floor.csv").read_bytes() == kept["floor.csv"]
    for name in ("greens.csv", "vehicles.csv", "queue_seconds.csv"):  # the same runs, the dqn's run again
        assert (again / "evaluation" / name).read_bytes() == kept[name], name
    without_wall = [
        {k: v for k, v in r.items() if k != "wall_s"} for r in rows(again / "evaluation" / "summary.csv")
    ]
    assert without_wall == [
        {k: v for k, v in r.items() if k != "wall_s"} for r in rows(rep / "evaluation" / "summary.csv")
    ]
    merged = json.loads((again / "evaluation" / "evaluation.json").read_text())
    assert merged["baselines_from"] == str(rep / "evaluation") and merged["controllers"] == [
        "dqn",
        *BASELINES,
    ]
    assert "| evaluation of the dqn alone |" in text and "| no-signal floor |" not in text
    assert f"The baselines' runs and the no-signal floor are those of `{rep / 'evaluation'}`" in text
    # ... and refused, before anything is written, where they cannot stand for the new report
    record = json.loads((rep / "evaluation" / "evaluation.json").read_text())
    shutil.copytree(rep / "evaluation", tmp_path / "old")
    (tmp_path / "old" / "evaluation.json").write_text(
        json.dumps({**record, "software": {**record["software"], "libsumo": "1.0.0"}})
    )
    (tmp_path / "short").mkdir()
    for path in (rep / "evaluation").glob("*.*"):  # the same folder without its webster runs
        lines = path.read_text().splitlines(keepends=True)
        kept_lines = [line for line in lines if not line.startswith("webster,")]
        (tmp_path / "short" / path.name).write_text("".join(kept_lines))
    bad = [("10001", tmp_path / "old", r"ran with seeds \[10000\], this report needs \[10001\]"),
           ("10000", tmp_path / "old", r"ran on other software: libsumo 1\.0\.0 \(now "),
           ("10000", tmp_path / "short", r"lacks 3 baseline run\(s\), e\.g\. \('webster', 'evening'"),
           ("10000", out, r"holds no evaluation\.json")]  # fmt: skip
    for seeds, folder, message in bad:
        with pytest.raises(ConfigurationError, match=message):
            reproduce(
                tmp_path / "refused",
                checkpoint=checkpoint,
                seeds=seeds,
                progress=False,
                baselines_from=folder,
            )
        assert not (tmp_path / "refused").exists()
    (tmp_path / "blocked").mkdir()
    (tmp_path / "blocked" / "evaluation").write_text("a file where the results would go")
    with pytest.raises(ConfigurationError, match=r"evaluation is a file, not a folder"):
        reproduce(tmp_path / "blocked", checkpoint=checkpoint, seeds="10000", progress=False,
                  baselines_from=rep)  # fmt: skip
    (rep / "report.md").unlink()  # a resume, which clears the evaluation, cannot take it from there
    with pytest.raises(ConfigurationError, match=r"is this run's own folder"):
        reproduce(rep, seeds="10000", progress=False, resume=True, baselines_from=rep)
    assert {path.name: path.read_bytes() for path in (rep / "evaluation").iterdir()} == kept


def test_reproduce_refuses_bad_evaluation_settings_before_it_trains(trained, tmp_path, monkeypatch):
    from signal_marl import report

    _, checkpoint = trained  # seed 0, 2 episodes, validated: seeds from 0 and 20000 are its own
    monkeypatch.setattr(report, "load_training", lambda: pytest.fail("the training was loaded to train"))
    for kwargs, message in [
        ({"seeds": "9-1"}, "the end is below the start"),
        ({"workers": -3}, "workers must be >= 0"),
        ({"checkpoint": checkpoint, "episodes": 5}, "with a checkpoint there is none"),
        ({"checkpoint": checkpoint, "preset": "paper"}, "with a checkpoint there is none"),
    ]:  # fmt: skip
        with pytest.raises(ConfigurationError, match=message):
            report.reproduce(tmp_path / "rep", progress=False, **kwargs)
    monkeypatch.undo()
    reached = load_checkpoint(checkpoint)["counters"]["next_episode"]  # best.pt's: the training so far
    for seeds, seen in [("0-9", str(list(range(reached + 1)))), ("20000", "[20000]")]:
        with pytest.raises(
            ConfigurationError, match=rf"seed\(s\) {re.escape(seen)} are among those the agent"
        ):
            report.reproduce(tmp_path / "rep", checkpoint=checkpoint, seeds=seeds, progress=False)
    from signal_marl import training

    # before training: three episodes that two workers may share unevenly (one running all three
    # and delivering frames of a fourth, its indices 0, 2, 4, 6, the other of 1), and the validation seed
    base = 1_000_003
    three = training.make_config("default", seed=1, episodes=3)
    assert training.run_seeds(three) == {*range(base, base + 8), 20000}
    elsewhere = dataclasses.replace(three, validation_seeds=(30000, 30001))  # the run's own validation
    assert training.run_seeds(elsewhere) == {*range(base, base + 8), 30000, 30001}
    # resuming a run (one worker, in process) to 5 episodes from a checkpoint of 2 that had reached
    # index 2: indices 2, 3, 4 and the one under way at the end, 5; a checkpoint from before the
    # index was kept counts from 1 * (2 + 1) = 3 on
    state = load_checkpoint(checkpoint)
    state["counters"] = {**state["counters"], "episodes": 2, "next_episode": 2}
    (tmp_path / "run").mkdir()
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", state)
    five = training.make_config("default", episodes=5, seed=7)  # the run's seed (0) is the one taken
    assert training.run_seeds(five, tmp_path / "run") == {*range(6), 20000}
    del state["counters"]["next_episode"]
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", state)
    assert training.run_seeds(five, tmp_path / "run") == {*range(7), 20000}
    # once trained: the indices its batches reached and one more per worker (the fixture: one in process)
    assert training.checkpoint_seeds(checkpoint) == {*range(reached + 1), 20000}
    state = load_checkpoint(checkpoint)  # a run validated on seeds of its own: those count instead
    state["config"] = {**state["config"], "validation_seeds": [10000, 20005]}
    save_checkpoint(tmp_path / "elsewhere.pt", state)
    assert training.checkpoint_seeds(tmp_path / "elsewhere.pt") == {*range(reached + 1), 10000, 20005}
    with pytest.raises(ConfigurationError, match=r"seed\(s\) \[10000\] are among those the agent"):
        report.reproduce(tmp_path / "rep", checkpoint=tmp_path / "elsewhere.pt", progress=False)
    assert not (tmp_path / "rep").exists()


def test_without_the_train_extra_dqn_and_training_say_to_install_it(monkeypatch):
    from signal_marl import report
    from signal_marl.evaluation import resolve_controllers

    for module in [name for name in sys.modules if name.startswith("signal_marl.training")]:
        monkeypatch.delitem(sys.modules, module)  # imported afresh, as in a process without torch
    monkeypatch.setitem(sys.modules, "torch", None)  # its import fails as without the train extra
    with pytest.raises(
        ConfigurationError, match=r"controller 'dqn' needs the package's train extra .*\[train\]"
    ):
        resolve_controllers("dqn", checkpoint="best.pt")
    with pytest.raises(ConfigurationError, match=r"training needs the package's train extra .*\[train\]"):
        report.load_training()
    with pytest.raises(ConfigurationError, match=r"training needs the package's train extra .*\[train\]"):
        report.reproduce(Path("unused"), episodes=1, progress=False)


def test_reproduce_into_a_file_is_refused_before_it_trains(tmp_path, monkeypatch):
    from signal_marl import report, training

    monkeypatch.setattr(training, "train", lambda *args, **kwargs: pytest.fail("it trained"))
    a_file = tmp_path / "runs"
    a_file.write_text("kept\n")
    with pytest.raises(ConfigurationError, match="is a file, not a folder"):
        report.reproduce(a_file, episodes=1, seeds="10000", progress=False)
    assert a_file.read_text() == "kept\n"


def test_the_report_is_written_when_every_run_of_a_baseline_failed(trained, tmp_path):
    from signal_marl.report import _report_text
    from signal_marl.results import SUMMARY_FIELDS, Evaluation, RunRecord

    _, checkpoint = trained
    summary = [
        {**dict.fromkeys(SUMMARY_FIELDS[3:], 1.0), "controller": c, "period": p, "seed": s,
         "mean_delay_s": 10.0 + s + (c == "dqn")}
        for c in ("dqn", "actuated") for p in ("morning", "evening") for s in (0, 1)
    ]  # fmt: skip
    failures = [
        ("webster", p, s, "SimulationError: SUMO failed") for p in ("morning", "evening") for s in (0, 1)
    ]
    result = Evaluation([RunRecord(summary=row) for row in summary], failures)
    out = tmp_path / "report"  # the checkpoint's run lies outside it
    text = _report_text(out, checkpoint, result, [], [], {})
    assert "| morning | actuated | 1.00 ± 0.00 | 1.10 ± " in text and "| webster |" not in text
    assert "## Comparison (means over seeds, 95% confidence intervals)" in text  # seeds 0 and 1
    one_seed = Evaluation([RunRecord(summary=row) for row in summary if row["seed"] == 0], [])
    assert "## Comparison (one seed, no intervals)" in _report_text(out, checkpoint, one_seed, [], [], {})
    link = text.split("![training curve](")[1].split(")")[0]
    assert link.startswith("../") and (out / link).resolve() == (checkpoint.parent / "training_curve.png")
    assert "- webster evening seed 1: SimulationError: SUMO failed" in text


def test_the_reports_verdicts_and_delay_above_the_floor_by_hand(trained, tmp_path):
    from signal_marl.report import _report_text
    from signal_marl.results import SUMMARY_FIELDS, Evaluation, RunRecord

    _, checkpoint = trained
    delays = {  # morning: every target met; evening: none
        "morning": {"dqn": 12.0, "sumo-actuated": 15.0, "actuated": 13.0, "pretimed": 30.0},
        "evening": {"dqn": 18.0, "sumo-actuated": 20.0, "actuated": 17.0, "pretimed": 30.0},
    }
    summary = [
        {**dict.fromkeys(SUMMARY_FIELDS[3:], 1.0), "controller": c, "period": p, "seed": 0, "mean_delay_s": d}
        for p, per in delays.items() for c, d in per.items()
    ]  # fmt: skip
    floor = [{"period": "morning", "seed": 0, "floor_delay_s": 7.0, "vehicles": 10},
             {"period": "evening", "seed": 0, "floor_delay_s": 8.0, "vehicles": 10}]  # fmt: skip
    text = _report_text(
        tmp_path / "r", checkpoint, Evaluation([RunRecord(summary=r) for r in summary], []), floor, [], {}
    )
    # 12 / 15 = 0.80 <= 0.85, 12 < 13, 12 / 30 = 0.40 <= 0.5; 18 / 20 = 0.90, 18 > 17, 18 / 30 = 0.60
    assert "| morning | 12.00 | 15.00 | 0.80 (met) | 13.00 | (met) | 30.00 | 0.40 (met) |" in text
    assert "| evening | 18.00 | 20.00 | 0.90 (not met) | 17.00 | (not met) | 30.00 | 0.60 (not met) |" in text
    # above the floor: (12 - 7) / (15 - 7) = 0.625 and (18 - 8) / (20 - 8) = 0.83
    assert "| morning | 7.00 | 5.00 | 8.00 | 6.00 | 0.62 |" in text
    assert "| evening | 8.00 | 10.00 | 12.00 | 9.00 | 0.83 |" in text
    software = text.split("## Software")[1]  # the versions that set these numbers, now and in training
    assert "| | this report | the training (its last checkpoint) |" in software
    for name in ("signal_marl", "eclipse-sumo", "libsumo", "torch", "torchrl"):
        version = importlib.metadata.version(name)
        assert f"\n| {name} | {version} | {version} |\n" in software
    assert f"| python | {platform.python_version()} | {platform.python_version()} |" in software
    older = load_checkpoint(checkpoint)  # a checkpoint from before the versions were recorded
    del older["software"]
    save_checkpoint(tmp_path / "older.pt", older)
    text = _report_text(tmp_path / "r", tmp_path / "older.pt", Evaluation([], []), [], [], {})
    software = text.split("## Software")[1]
    assert "| | this report |\n|---|---|\n" in software
    assert f"\n| eclipse-sumo | {importlib.metadata.version('eclipse-sumo')} |\n" in software


def test_the_command_line_names_its_version_and_sumos(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"signal-marl {importlib.metadata.version('signal_marl')} (SUMO ")
    sumo, torch = importlib.metadata.version("eclipse-sumo"), importlib.metadata.version("torch")
    assert f"(SUMO {sumo}, torch {torch}, Python {platform.python_version()})\n" in printed


def test_the_report_says_where_the_scenario_trains():
    assert "on the training network of `douglas-70th-v0`" in training_network_note("douglas-70th-v0")
    assert "on the training network of `grid-3x3-v0`" in training_network_note("grid-3x3-v0")
    note = training_network_note("arterial-3-v0")
    assert note.startswith("`arterial-3-v0` defines no training network: both presets train on its full")


def test_reproduce_refuses_an_evaluation_folder_and_leaves_its_figures(tmp_path, monkeypatch):
    from signal_marl import report

    monkeypatch.setattr(report, "load_training", lambda: pytest.fail("the training was loaded to train"))
    (tmp_path / "summary.csv").write_text("controller,period\n")
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "delay_by_controller.png").write_bytes(b"kept")
    with pytest.raises(ConfigurationError, match="holds an evaluation's results: give reproduce a folder"):
        report.reproduce(tmp_path, progress=False)
    assert (tmp_path / "figures" / "delay_by_controller.png").read_bytes() == b"kept"


def test_the_project_targets_come_from_the_packages_file_and_others_can_be_passed(tmp_path):
    from signal_marl.report import _targets_table
    from signal_marl.targets import Target, Targets, project_targets

    assert project_targets() == Targets(
        "dqn", (Target("sumo-actuated", 0.85), Target("actuated"), Target("pretimed", 0.5))
    )
    delays = {"my-agent": 9.0, "webster": 10.0}
    mine = Targets("my-agent", (Target("webster", 0.8),))  # 9 / 10 = 0.9 > 0.8
    assert _targets_table(mine, ["midday"], lambda c, p: delays[c]) == [
        "| period | my-agent (s) | webster (s) | my-agent / webster (target <= 0.8) |",
        "|---|---|---|---|",
        "| midday | 9.00 | 10.00 | 0.90 (not met) |",
    ]
    bad = tmp_path / "targets.json"
    bad.write_text('{"controller": "dqn", "targets": [{"baseline": "actuated", "ratio_at_most": -1}]}')
    with pytest.raises(ConfigurationError, match="needs a ratio > 0"):
        Targets.from_file(bad)
    bad.write_text('{"targets": []}')
    with pytest.raises(ConfigurationError, match="is not a file of targets"):
        Targets.from_file(bad)
