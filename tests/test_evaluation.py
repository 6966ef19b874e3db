"""The evaluation harness over SUMO: records, conservation, reproducibility, baselines, bad input."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

import signal_marl.evaluation as evaluation_module
from signal_marl import ConfigurationError
from signal_marl.cli import main
from signal_marl.controllers import HoldGroupController, make_controller
from signal_marl.evaluation import MAX_SEEDS, PolicyController, delay_floor, evaluate, parse_seeds, run_one
from signal_marl.results import (
    GREEN_FIELDS,
    QUEUE_SECONDS_FIELDS,
    RESULT_FILES,
    SUMMARY_FIELDS,
    VEHICLE_FIELDS,
    load_results,
    paired_comparison,
    summary_markdown,
    write_csv,
    write_results,
)
from signal_marl.signals import KEEP
from signal_marl.versions import software_versions
from tests.conftest import children, running


class KeepPhaseZero:
    """Never changes: the north-south queue grows until vehicles cannot enter the network."""

    name = "keep"
    decision_s = None
    max_out = False
    program = "agent"
    observation = "paper"

    def reset(self, context):
        pass

    def act(self, observations, infos):
        return dict.fromkeys(infos, 0)


def test_vehicles_are_conserved_even_when_insertion_is_blocked():
    record = run_one(KeepPhaseZero(), "douglas-70th-v0", "train", seed=3)
    s = record.summary
    assert s["not_inserted"] > 0  # the red approaches spilled back to the network edge
    assert s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"]
    assert len(record.vehicles) == s["vehicles"]
    delays = [v["delay_s"] for v in record.vehicles if v["status"] == "not_inserted"]
    assert min(delays) > 0


def test_max_insertion_delay_drops_vehicles_that_cannot_enter(make_env):
    counts = {}
    for delay in (None, 60):
        env = make_env(demand="train", max_insertion_delay_s=delay)
        env.reset(seed=3)
        while env.agents:
            env.step({"C": 0})
        counts[delay] = env.pending_vehicles()
        env.close()
    assert len(counts[None]) > 200
    assert len(counts[60]) > 20  # still waiting, each for less than the limit: kept until then
    assert 50 < max(counts[60].values()) <= 60 < max(counts[None].values())


def test_records_of_one_run():
    record = run_one(make_controller("pretimed"), "douglas-70th-v0", "0800", seed=0)
    s = record.summary
    assert s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"]
    assert s["arrived"] > 900
    # Pre-timed: every completed green lasts exactly 60 s, so the max-out countdown is 0.
    assert {g["green_s"] for g in record.greens} == {60}
    assert {g["maxout_countdown_s"] for g in record.greens} == {0}
    assert {g["group"] for g in record.greens} == {"WE", "NS"}
    steps = record.steps
    assert sum(r["step_s"] for r in steps) == 3600 - 10
    assert all(r["queue_veh"] == pytest.approx(r["queue_WE"] + r["queue_NS"], abs=1e-4) for r in steps)
    weighted = sum(r["queue_veh"] * r["step_s"] for r in steps) / 3600  # the first 10 s: none queued yet
    assert s["mean_queue_veh"] == pytest.approx(weighted, abs=1e-4)
    # Every second of the hour counts once per group, at its queue; the steps' means agree with it
    # (the first minimum green, which the steps leave out, has no vehicle halting yet).
    for group in ("WE", "NS"):
        rows = [r for r in record.queue_seconds if r["group"] == group]
        assert all(r["agent"] == "C" and r["seconds"] > 0 for r in rows)
        assert sum(r["seconds"] for r in rows) == 3600
        queued_s = sum(r["queue_veh"] * r["seconds"] for r in rows)
        from_steps = sum(r[f"queue_{group}"] * r["step_s"] for r in steps)
        assert queued_s == pytest.approx(from_steps, abs=0.01)
        assert len(rows) > 3


def test_the_mean_queue_is_per_intersection_over_every_second():
    record = run_one(make_controller("pretimed"), "arterial-3-v0", "0800", seed=0)
    seconds = {}
    for r in record.queue_seconds:
        seconds[r["agent"], r["group"]] = seconds.get((r["agent"], r["group"]), 0) + r["seconds"]
    assert set(seconds.values()) == {3600} and len(seconds) == 3 * 2  # three signals, two groups each
    queued_s = sum(r["queue_veh"] * r["seconds"] for r in record.queue_seconds)
    assert record.summary["mean_queue_veh"] == pytest.approx(queued_s / 3600 / 3) and queued_s > 0


@pytest.mark.parametrize("controller", ["max-pressure", "sumo-actuated"])
def test_every_signal_of_the_grid_is_driven_and_recorded(controller):
    record = run_one(make_controller(controller), "grid-3x3-v0", "0800", seed=0)
    signals = [f"{column}{row}" for column in "ABC" for row in "123"]
    assert sorted({g["agent"] for g in record.greens}) == signals  # each signal changes its greens
    assert sorted({r["agent"] for r in record.steps}) == signals
    seconds = {}
    for r in record.queue_seconds:
        seconds[r["agent"], r["group"]] = seconds.get((r["agent"], r["group"]), 0) + r["seconds"]
    assert set(seconds.values()) == {3600} and len(seconds) == 9 * 2
    s = record.summary
    assert s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"] and s["teleports"] == 0
    assert s["arrived"] > 0.9 * s["vehicles"]  # 0800: 2,928 vehicles demanded in the hour
    through = [v for v in record.vehicles if v["status"] == "arrived"]
    # each drives the whole line: 500 m in, 2 x 300 m between the signals, 200 m out, at most 1.2 x the limit
    assert min(v["travel_time_s"] for v in through) > 1300 / (1.2 * 15.65)


def test_coordinated_signals_keep_their_cycle_and_offsets_on_the_arterial():
    controller = make_controller("coordinated")
    record = run_one(controller, "arterial-3-v0", "morning", seed=0)  # two hours: two plans
    travel = controller.context.lane_travel_s  # lanes: from the east, south, west, north
    into_j1, into_j2 = travel["J1"][0], travel["J2"][0]  # westbound: J3 -> J2 -> J1
    assert 15 < into_j1 < 22 and into_j2 == pytest.approx(into_j1, abs=0.01)  # 300 m less the junctions
    ends = {"WE": [], "NS": []}
    for hour, plans in enumerate(controller.plans):  # westbound is the heavier at 0700 and 0800
        cycle = plans["J1"].cycle_s
        assert {p.cycle_s for p in plans.values()} == {cycle} and 40 < cycle < 60
        assert [plans[a].offset_s for a in ("J1", "J2", "J3")] == [
            0, round(-into_j1) % cycle, round(-into_j1 - into_j2) % cycle
        ]  # fmt: skip
        for green in record.greens:
            plan = plans[green["agent"]]
            if int(green["start_s"] // 3600) != hour or green["start_s"] % 3600 < cycle:
                continue  # another hour's, or the hour's first cycle, which moves the greens into place
            if int(green["end_s"] // 3600) != hour:
                continue
            we_green, ns_green = plan.greens_s
            since = (green["start_s"] - plan.offset_s - plan.start_s(int(green["phase"]))) % cycle
            end = since + green["green_s"]
            if green["group"] == "NS":  # began in the window where WE yields, ended by its force-off
                assert since <= ns_green - 10 and end <= ns_green
            else:  # ended in its window
                assert we_green <= end % cycle <= we_green + ns_green - 10
            ends[green["group"]].append(end)
    assert len(ends["NS"]) > 200 and len(ends["WE"]) > 200


def test_a_controller_with_max_out_has_its_greens_ended_at_max_green():
    keep = PolicyController(lambda observations, infos: dict.fromkeys(observations, KEEP), name="keep")
    keep.max_out = True
    record = run_one(keep, "douglas-70th-v0", "0800", seed=0)
    assert {g["green_s"] for g in record.greens} == {61}  # the first 3 s decision at or after 60 s
    assert len(record.greens) == 3600 // (61 + 5)


def test_a_held_group_never_meets_red_and_the_other_never_gets_green():
    record = run_one(HoldGroupController("WE"), "douglas-70th-v0", "0800", seed=0)
    assert record.greens == []  # the west-east green of t = 0 never ends
    served = [v for v in record.vehicles if v["vehicle"][0] in "WE"]
    starved = [v for v in record.vehicles if v["vehicle"][0] in "NS"]
    assert all(v["status"] == "arrived" for v in served[: len(served) // 2])
    assert all(v["status"] != "arrived" for v in starved)
    assert sum(v["stops"] for v in served) / len(served) < 0.05


def test_the_no_signal_floor_lies_below_every_controller_and_counts_every_vehicle():
    (floor,) = delay_floor(periods="morning", seeds="0", progress=False)
    result = evaluate(["actuated", "webster"], periods="morning", seeds="0", progress=False)
    assert floor["period"] == "morning" and floor["seed"] == 0
    assert floor["vehicles"] == result.summary[0]["vehicles"]  # every demanded vehicle, once
    # Car following alone costs seconds per vehicle; the signal adds more on top under any timing.
    assert 3.0 < floor["floor_delay_s"] < min(r["mean_delay_s"] for r in result.summary) - 3.0


def test_actuated_and_max_pressure_beat_pretimed_in_every_period(tmp_path):
    result = evaluate(["pretimed", "actuated", "max-pressure"], periods="all", seeds="0", progress=False)
    assert not result.failures
    delay = {(row["controller"], row["period"]): row["mean_delay_s"] for row in result.summary}
    for period in ("morning", "midday", "evening"):  # by 30% or more: one seed tells
        for controller in ("actuated", "max-pressure"):
            assert delay[(controller, period)] < 0.7 * delay[("pretimed", period)], (controller, period)


def test_a_multi_seed_evaluation_reproduces_identical_numbers():
    def numbers(result):
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in result.summary]

    first = evaluate("actuated", periods="midday", seeds="0-2", progress=False)
    again = evaluate("actuated", periods="midday", seeds=[2, 1, 0], progress=False, workers=0)  # here
    assert numbers(first) == numbers(again)
    assert [r["seed"] for r in first.summary] == [0, 1, 2]
    assert len({r["mean_delay_s"] for r in first.summary}) == 3  # different seeds, different demand


def test_a_script_without_a_main_guard_is_told_how_to_run_its_workers(tmp_path):
    script = tmp_path / "unguarded.py"  # the workers import it, and so evaluate again while starting
    script.write_text('import signal_marl\n\nsignal_marl.evaluate("actuated", periods="midday", seeds="0")\n')
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    (error,) = [line for line in done.stderr.splitlines() if line.startswith("signal_marl.errors.")]
    assert error.startswith("signal_marl.errors.SimulationError: the evaluation's worker processes ended")
    assert 'under `if __name__ == "__main__":`, or pass workers=0' in error
    with pytest.raises(
        ConfigurationError, match=r"workers must be >= 0 \(0: every run in this process\), got -1"
    ):
        evaluate("actuated", periods="midday", seeds="0", workers=-1)


def test_cli_evaluate_writes_results_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "results"
    code = main(["evaluate", "--controller", "sumo-actuated,webster", "--period", "morning",
                 "--seeds", "0", "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    with open(out / "summary.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["controller"], r["period"], r["seed"]) for r in rows] == [
        ("sumo-actuated", "morning", "0"), ("webster", "morning", "0"),
    ]  # fmt: skip
    for column in (
        "controller",
        "period",
        "seed",
        "mean_delay_s",
        "mean_queue_veh",
        "throughput_veh",
        "vehicles",
    ):
        assert rows[0][column] != ""
    for name in RESULT_FILES:
        assert (out / name).is_file()
    summary = (out / "summary.md").read_text()
    assert "Mean delay per vehicle (s)" in summary
    assert summary.startswith("# Evaluation summary\n\nScenario `douglas-70th-v0`.\n\nValues of one seed")
    assert "Values of one seed (0): one seed gives no confidence interval." in summary
    record = json.loads((out / "evaluation.json").read_text())
    software = record.pop("software")
    assert record == {"scenario": "douglas-70th-v0", "controllers": ["sumo-actuated", "webster"],
                      "periods": ["morning"], "seeds": [0]}  # fmt: skip
    assert software == software_versions() and software["signal_marl"] != "not installed"
    before = {name: (out / name).read_bytes() for name in RESULT_FILES}
    assert main(["evaluate", "--controller", "pretimed", "--seeds", "0", "--out", str(out), "--quiet"]) == 2
    assert "already holds results" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in RESULT_FILES} == before


def test_a_folder_with_a_floor_alone_is_refused_so_no_stale_floor_is_drawn(tmp_path):
    (tmp_path / "floor.csv").write_text("period,seed,floor_delay_s,vehicles\nmorning,0,1.0,10\n")
    before = (tmp_path / "floor.csv").read_bytes()
    with pytest.raises(ConfigurationError, match=r"already holds results \(floor.csv\)"):
        evaluate("pretimed", periods="morning", seeds="0", out_dir=tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["floor.csv"]
    assert (tmp_path / "floor.csv").read_bytes() == before


def _with_ctrl_c() -> None:
    """In the child, before it starts: take Ctrl-C as a terminal's process does, even when the tests
    run where it is ignored (a shell's background job ignores it, and its children inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads child processes from /proc")
@pytest.mark.parametrize(
    ("stop", "status"),
    [("SIGTERM to the command", 128 + signal.SIGTERM), ("Ctrl-C in its terminal", 128 + signal.SIGINT)],
)
def test_a_stopped_evaluation_ends_its_workers_at_once_and_leaves_no_files(stop, status, tmp_path):
    # 20 runs of about 3 s on two workers: the queue holds half a minute of work
    command = [sys.executable, "-m", "signal_marl.cli", "evaluate", "--controller", "pretimed", "--period",
               "evening", "--seeds", "0-19", "--workers", "2", "--out", str(tmp_path), "--quiet"]  # fmt: skip
    scratch = tmp_path / "scratch"  # the runs' temporary files (SUMO's outputs, routes)
    scratch.mkdir()
    environment = {**os.environ, "TMPDIR": str(scratch)}
    with open(tmp_path / "stderr.txt", "w") as stderr:
        parent = subprocess.Popen(command, stderr=stderr, env=environment, start_new_session=True,
                                  preexec_fn=_with_ctrl_c)  # fmt: skip
        deadline = time.monotonic() + 60
        while len(list(scratch.glob("*/signal_marl-eval-*"))) < 2:  # both workers are in a run
            assert time.monotonic() < deadline, "the evaluation's workers never started their runs"
            time.sleep(0.1)
        workers = children(parent.pid)  # the two workers and the spawn resource tracker
        assert len(workers) >= 2
        if stop == "SIGTERM to the command":
            parent.send_signal(signal.SIGTERM)
        else:  # a terminal sends it to the whole process group, the workers too
            os.killpg(parent.pid, signal.SIGINT)
        code = parent.wait(timeout=15)  # not once the queued runs are done
    deadline = time.monotonic() + 10
    while any(map(running, workers)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(map(running, workers)), "a worker outlived the evaluation it ran for"
    assert code == status
    assert "Traceback" not in (tmp_path / "stderr.txt").read_text()
    assert not (tmp_path / "summary.csv").exists()
    assert not [p.name for p in scratch.iterdir()], (
        "the stopped runs' temporary files outlived the evaluation"
    )


def test_cli_evaluate_refuses_an_empty_list_before_writing_anything(tmp_path, capsys):
    empty = [
        (["--controller", ","], "no controller"),
        (["--controller", "pretimed", "--period", ","], "no period"),
    ]
    for flags, message in empty:
        assert main(["evaluate", *flags, "--seeds", "0", "--out", str(tmp_path / "e"), "--quiet"]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_an_evaluation_into_a_file_or_below_one_is_refused_before_any_run(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(evaluation_module, "run_one", lambda *job: pytest.fail("a run began"))
    a_file = tmp_path / "results.csv"
    a_file.write_text("kept\n")
    for out, message in [(a_file, "is a file, not a folder"), (a_file / "sub", "cannot write in")]:
        command = [
            "evaluate",
            "--controller",
            "pretimed",
            "--seeds",
            "0",
            "--workers",
            "0",
            "--out",
            str(out),
        ]
        assert main([*command, "--quiet"]) == 2
        assert message in capsys.readouterr().err
    assert a_file.read_text() == "kept\n"


def test_a_result_file_is_written_whole_or_not_at_all(tmp_path):
    path = tmp_path / "summary.csv"
    write_csv(path, ["a"], [{"a": 1.0}])

    def rows():
        yield {"a": 2.0}
        raise KeyboardInterrupt  # a stop midway

    with pytest.raises(KeyboardInterrupt):
        write_csv(path, ["a"], rows())
    assert path.read_bytes() == b"a\r\n1\r\n"  # the earlier file, whole
    assert [p.name for p in tmp_path.iterdir()] == ["summary.csv"]  # no half-written file left


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_result_file_has_the_permissions_of_any_new_file(tmp_path, umask, mode):
    before = os.umask(umask)
    try:
        write_csv(tmp_path / "summary.csv", ["a"], [{"a": 1.0}])
        assert stat.S_IMODE((tmp_path / "summary.csv").stat().st_mode) == mode
        (tmp_path / "summary.csv").chmod(0o400)  # replaced by a new file, with a new file's mode
        write_csv(tmp_path / "summary.csv", ["a"], [{"a": 2.0}])
        assert stat.S_IMODE((tmp_path / "summary.csv").stat().st_mode) == mode
    finally:
        os.umask(before)


def test_the_umask_is_read_without_proc_too(tmp_path, monkeypatch):
    import builtins

    from signal_marl import cache

    real_open = builtins.open

    def no_proc(path, *args, **kwargs):
        if str(path).startswith("/proc/"):
            raise FileNotFoundError(path)  # a system without /proc
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", no_proc)
    before = os.umask(0o027)
    try:
        assert cache._umask() == 0o027
        assert os.umask(0o027) == 0o027  # and left as it was
        write_csv(tmp_path / "summary.csv", ["a"], [{"a": 1.0}])
    finally:
        os.umask(before)
    assert stat.S_IMODE((tmp_path / "summary.csv").stat().st_mode) == 0o640


def test_cli_run_names_the_valid_controllers(capsys):
    assert main(["run", "--controller", "actuatd"]) == 2
    error = capsys.readouterr().err
    assert "unknown controller 'actuatd'" in error and "'clairvoyant'" in error
    assert "Did you mean 'actuated'?" in error


class BreaksOnSeedOne(KeepPhaseZero):
    """Raises inside the run for seed 1 only."""

    name = "breaks-on-seed-1"

    def reset(self, context):
        self.broken = context.seed == 1

    def act(self, observations, infos):
        if self.broken:
            raise RuntimeError("controller broke on purpose")
        return super().act(observations, infos)


def test_a_failing_seed_is_reported_and_the_others_are_kept(tmp_path):
    out = tmp_path / "r"
    result = evaluate(BreaksOnSeedOne(), periods="morning", seeds="0-2", out_dir=out, progress=False)
    assert [(f[0], f[2]) for f in result.failures] == [("breaks-on-seed-1", 1)]
    assert "controller broke on purpose" in result.failures[0][3]
    assert [r["seed"] for r in result.summary] == [0, 2]
    with open(out / "failures.csv") as handle:
        assert "controller broke on purpose" in handle.read()
    with open(out / "summary.csv") as handle:
        assert [row["seed"] for row in csv.DictReader(handle)] == ["0", "2"]


class DiesOnSeedOne(KeepPhaseZero):
    """Ends its worker process abruptly in the run for seed 1 (as a crash would)."""

    name = "dies-on-seed-1"

    def reset(self, context):
        if context.seed == 1:
            os._exit(1)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_worker_that_dies_fails_its_own_run_and_no_other(tmp_path, monkeypatch, workers):
    scratch = tmp_path / "scratch"  # the temporary folder of this process and of the workers it starts
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    # the dying run breaks the pool: the runs it had not finished go on in new workers; with two
    # workers seed 1 and another had begun, so each runs again alone, to tell which one died
    result = evaluate(DiesOnSeedOne(), periods="morning", seeds="0-3", workers=workers, progress=False)
    assert [r["seed"] for r in result.summary] == [0, 2, 3]
    assert [(f[0], f[2]) for f in result.failures] == [("dies-on-seed-1", 1)]
    assert "its worker process died during the run" in result.failures[0][3]
    # the dead worker's routes, SUMO log and outputs went with the evaluation's own folder
    assert not [p.name for p in scratch.iterdir()], "a dead worker's temporary files were left behind"


def test_after_a_broken_pool_only_a_lone_workers_run_is_blamed():
    from signal_marl.pool import WORKER_DIED, after_a_broken_pool

    # one worker: the run under way killed it; the runs not begun go on
    assert after_a_broken_pool(1, [3, 4, 5], {1, 2, 3}, finished=2) == ([(3, WORKER_DIED)], [], [4, 5])
    # two workers: either may have died, a busy or an idle one, so no run is blamed: the two under
    # way run again alone, even when only one was (its sibling may have died idle)
    assert after_a_broken_pool(2, [3, 4, 5], {1, 2, 3, 4}, finished=2) == ([], [3, 4], [5])
    assert after_a_broken_pool(2, [4, 5], {1, 2, 3, 4}, finished=3) == ([], [4], [5])
    # a worker died idle after runs finished: nothing is blamed, the rest go on
    assert after_a_broken_pool(2, [4, 5], {1, 2, 3}, finished=3) == ([], [], [4, 5])
    # nothing began or finished: the workers die at start, trying again could loop
    failed, alone, queued = after_a_broken_pool(2, [0, 1], set(), finished=0)
    assert [k for k, _ in failed] == [0, 1] and alone == queued == []
    assert all("died before the run began" in error for _, error in failed)


def test_a_lone_run_that_kills_its_worker_is_not_taken_for_a_missing_main_guard(tmp_path):
    result = evaluate(DiesOnSeedOne(), periods="morning", seeds="1", workers=1, progress=False)
    assert result.summary == [] and [f[2] for f in result.failures] == [1]
    assert "__main__" not in result.failures[0][3]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"controllers": "fixed"}, "unknown controller 'fixed'; valid: \\['pretimed', 'webster'"),
        ({"controllers": "pretimed", "periods": "night"}, "unknown period 'night'.*valid: \\['morning'"),
        ({"controllers": "pretimed", "seeds": "3-1"}, "the end is below the start"),
        ({"controllers": "pretimed", "seeds": "a-b"}, "malformed seed range 'a-b'"),
        ({"controllers": 42}, "not a controller"),
        ({"controllers": ["all", "actuated"]}, r"controller\(s\) \['actuated'\] given more than once"),
        ({"controllers": "pretimed", "periods": ["morning", "morning"]}, "a period is given more than once"),
        ({"controllers": "pretimed", "periods": ["all", "morning"]}, "'all' stands for every period"),
        ({"controllers": "pretimed", "checkpoint": "run/best.pt"}, "no controller uses it: add dqn"),
        ({"controllers": []}, "no controller to evaluate"),
        ({"controllers": "pretimed", "periods": []}, "no period to evaluate"),
        ({"controllers": "pretimed", "seeds": [0, 0.5]}, r"seeds must be whole numbers >= 0, got 0.5"),
        ({"controllers": "pretimed", "seeds": [-1]}, r"seeds must be whole numbers >= 0, got -1"),
        ({"controllers": "pretimed", "seeds": [True]}, r"seeds must be whole numbers >= 0, got True"),
        ({"controllers": "pretimed", "seeds": []}, "no seeds to evaluate"),
        ({"controllers": "pretimed", "workers": -1}, "workers must be >= 0"),
        (
            {"controllers": "coordinated-29s"},
            r"cycle_s=29 is shorter than .* minimum greens of a signal \(30 s\)",
        ),
        (
            {"controllers": ["coordinated-80s", "coordinated-80s"]},
            r"\['coordinated-80s'\] given more than once",
        ),
    ],
)
def test_bad_input(kwargs, message, tmp_path):
    with pytest.raises(ConfigurationError, match=message):
        evaluate(progress=False, out_dir=tmp_path / "out", **kwargs)
    assert not (tmp_path / "out").exists()


def test_cli_run_refuses_several_controllers(capsys):
    assert main(["run", "--controller", "all"]) == 2
    assert "run simulates one controller; 'all' stands for ['pretimed', 'webster'" in capsys.readouterr().err


def test_all_periods_may_be_given_as_a_list():
    with pytest.raises(ConfigurationError, match="no seeds"):  # past the periods: ["all"] is taken
        evaluate("pretimed", periods=["all"], seeds=[], progress=False)


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("5") == [5]
    assert parse_seeds("0, 2,5-6,2") == [0, 2, 5, 6]
    for bad in ("", "1-", "-1", "1..3", "x"):
        with pytest.raises(ConfigurationError, match=rf"malformed seed range '{re.escape(bad)}': use forms"):
            parse_seeds(bad)
    with pytest.raises(ConfigurationError, match="malformed seed range '9-1': the end is below the start"):
        parse_seeds("9-1")


def test_parse_seeds_refuses_more_seeds_than_an_evaluation_takes_before_listing_them():
    assert len(parse_seeds(f"0-{MAX_SEEDS - 1}")) == MAX_SEEDS
    assert len(parse_seeds(f"0-{MAX_SEEDS - 2},0-{MAX_SEEDS - 2},{10**12}")) == MAX_SEEDS  # counted once
    for text in (f"0-{MAX_SEEDS}", f"5,7-{MAX_SEEDS + 6}", "0-1000000000000"):  # the last at once
        with pytest.raises(ConfigurationError, match=f"name more than {MAX_SEEDS:,} seeds"):
            parse_seeds(text)
    with pytest.raises(ConfigurationError, match=f"{MAX_SEEDS + 1:,} seeds: one evaluation takes at most"):
        evaluate("pretimed", seeds=range(MAX_SEEDS + 1), progress=False)  # as numbers, too


def test_the_summary_gives_intervals_only_over_several_seeds():
    def row(seed, delay):
        metrics = dict.fromkeys(SUMMARY_FIELDS[4:], 0.0)
        return {**metrics, "controller": "a", "period": "morning", "seed": seed, "mean_delay_s": delay}

    two = summary_markdown([row(1, 10.0), row(2, 12.0)])
    assert "Means over 2 seeds (1, 2) with 95% confidence intervals (Student t)" in two
    assert "| a | 11.00 ± 12.71 |" in two  # t(0.975, 1 dof) = 12.706 times sd 1.414 / sqrt(2)
    one = summary_markdown([row(1, 10.0)])
    assert "one seed gives no confidence interval" in one and "95%" not in one
    short = summary_markdown([row(1, 10.0), row(2, 12.0), {**row(1, 20.0), "controller": "b"}])
    assert "| a | 11.00 ± 12.71 |" in short and "| b | 20.00 (n = 1) |" in short  # b's seed 2 failed
    assert "No run finished" in summary_markdown([]) and "Values of one seed ()" not in summary_markdown([])


def test_paired_comparison_by_hand():
    def row(controller, period, seed, delay):
        return {"controller": controller, "period": period, "seed": seed, "mean_delay_s": delay}

    failed = float("nan")
    rows = [
        *(row("a", "morning", s, d) for s, d in ((1, 10.0), (2, 12.0), (3, 14.0), (4, 9.0), (5, failed))),
        *(row("b", "morning", s, d) for s, d in ((1, 11.0), (2, 12.5), (3, 16.0), (5, 9.0))),  # no seed 4
        row("a", "evening", 1, 20.0), row("b", "evening", 1, 18.0), row("a", "midday", 1, 5.0),
    ]  # fmt: skip
    pairs = paired_comparison(rows, "a", "b")
    assert set(pairs) == {"morning", "evening"}  # midday: no seed that both ran
    morning = pairs["morning"]  # seeds 1-3: seed 4 has no pair and seed 5 a failed value
    # differences -1, -0.5, -2: mean -7/6, standard deviation sqrt(7/12), t(0.975, 2 dof) = 4.302653
    assert morning.seeds == 3 and morning.lower == 3
    assert morning.difference[0] == pytest.approx(-7 / 6)
    assert morning.difference[1] == pytest.approx(4.302653 * (7 / 12) ** 0.5 / 3**0.5, rel=1e-6)
    ratios = [10 / 11, 12 / 12.5, 14 / 16]
    mean = sum(ratios) / 3
    spread = (sum((r - mean) ** 2 for r in ratios) / 2) ** 0.5
    assert morning.ratio == pytest.approx((mean, 4.302653 * spread / 3**0.5), rel=1e-6)
    evening = pairs["evening"]  # one seed: a mean and no interval
    assert (evening.seeds, evening.lower, evening.difference[0], evening.ratio[0]) == (1, 0, 2.0, 20 / 18)
    assert evening.difference[1] != evening.difference[1]  # NaN
    # the rows of a summary.csv: strings, a failed value empty; the same numbers
    text = [{k: "" if v != v else str(v) for k, v in r.items()} for r in rows]
    assert paired_comparison(text, "a", "b") == pairs
    # a zero leaves its seed out of the ratio only
    zero = paired_comparison([row("a", "m", 1, 1.0), row("b", "m", 1, 0.0), row("a", "m", 2, 2.0),
                              row("b", "m", 2, 4.0)], "a", "b")["m"]  # fmt: skip
    assert (zero.seeds, zero.lower, zero.difference[0], zero.ratio[0]) == (2, 1, -0.5, 0.5)
    with pytest.raises(
        ConfigurationError, match=r"no rows of controller 'c' to compare; the rows have \['a', 'b'\]"
    ):
        paired_comparison(rows, "a", "c")
    with pytest.raises(ConfigurationError, match="two rows of 'a', period 'evening', seed 1"):
        paired_comparison([*rows, row("a", "evening", "1", 21.0)], "a", "b")


def test_an_evaluation_folder_reads_back_as_it_was_written(tmp_path):
    written = evaluate(["pretimed", "actuated"], periods="morning", seeds="0", out_dir=tmp_path / "a",
                       workers=0, progress=False)  # fmt: skip
    loaded = load_results(tmp_path / "a")
    assert loaded.settings.pop("software") == software_versions()
    assert loaded.settings == written.settings == {
        "scenario": "douglas-70th-v0", "controllers": ["pretimed", "actuated"], "periods": ["morning"],
        "seeds": [0],
    }  # fmt: skip
    assert [run.summary["controller"] for run in loaded.runs] == ["pretimed", "actuated"]
    first = loaded.runs[0]
    assert first.summary["seed"] == 0 and first.summary["vehicles"] == len(first.vehicles) > 1500
    assert first.summary["mean_delay_s"] == pytest.approx(written.runs[0].summary["mean_delay_s"], rel=1e-5)
    assert len(first.greens) == len(written.runs[0].greens) and first.steps[0]["phase"] in (0, 1)
    write_results(loaded, tmp_path / "b")
    for name in RESULT_FILES:  # the same files again, to the byte
        assert (tmp_path / "b" / name).read_bytes() == (tmp_path / "a" / name).read_bytes(), name


def test_a_result_file_that_is_not_utf8_is_refused_by_name(tmp_path):
    record = {"scenario": "x", "controllers": [], "periods": [], "seeds": [], "software": {}}
    (tmp_path / "evaluation.json").write_text(json.dumps(record))
    (tmp_path / "summary.csv").write_bytes(b"controller,period\npr\xe9timed,0800\n")
    with pytest.raises(ConfigurationError, match=r"summary\.csv is not UTF-8 text \(invalid"):
        load_results(tmp_path)


def test_a_folder_that_is_not_a_whole_evaluation_is_refused_by_name(tmp_path):
    with pytest.raises(ConfigurationError, match=r"holds no evaluation\.json"):
        load_results(tmp_path)
    record = tmp_path / "evaluation.json"
    for text in ("{not json", "[1, 2]", '{"scenario": "douglas-70th-v0"}'):
        record.write_text(text)
        with pytest.raises(ConfigurationError, match=r"evaluation\.json is not a (readable )?record of an"):
            load_results(tmp_path)
    record.write_text(
        json.dumps({"scenario": "x", "controllers": [], "periods": [], "seeds": [], "software": {}})
    )
    with pytest.raises(ConfigurationError, match=r"summary\.csv is missing: the evaluation folder"):
        load_results(tmp_path)
    summary = {**dict.fromkeys(SUMMARY_FIELDS, 1.5), "controller": "pretimed", "period": "0800", "seed": 3}
    write_csv(tmp_path / "summary.csv", SUMMARY_FIELDS, [summary])
    for name, fields in (("steps.csv", ["controller", "period", "seed", "agent", "time_s", "step_s", "phase",
                                        "queue_veh"]), ("greens.csv", GREEN_FIELDS),
                         ("queue_seconds.csv", QUEUE_SECONDS_FIELDS), ("vehicles.csv", VEHICLE_FIELDS),
                         ("failures.csv", ["controller", "period", "seed", "error"])):  # fmt: skip
        write_csv(tmp_path / name, fields, [])
    assert load_results(tmp_path).runs[0].summary == summary  # a whole folder of one run
    write_csv(tmp_path / "greens.csv", ["controller", "period", "seed", "start"],
              [{"controller": "pretimed", "period": "0800", "seed": 3, "start": 13}])  # fmt: skip
    with pytest.raises(ConfigurationError, match=r"greens\.csv has the columns .* not a result file"):
        load_results(tmp_path)
    write_csv(tmp_path / "greens.csv", GREEN_FIELDS, [{**dict.fromkeys(GREEN_FIELDS, 1), "seed": 4}])
    with pytest.raises(ConfigurationError, match=r"greens\.csv holds a row of a run summary\.csv does not"):
        load_results(tmp_path)
    lines = (tmp_path / "summary.csv").read_text().splitlines()
    bad = [
        (lines[1], r"summary\.csv holds the run \('pretimed', '0800', 3\) twice"),
        ("pretimed,0800,x3", r"summary\.csv line 3 does not have the header's 15 cells"),
        ("pretimed,0800,x3" + ",1" * 12, r"summary\.csv: could not convert string to float: 'x3'"),
    ]
    for extra, message in bad:
        (tmp_path / "summary.csv").write_text("\n".join([*lines, extra, ""]))
        with pytest.raises(ConfigurationError, match=message):
            load_results(tmp_path)
