"""``signal-marl plot``'s diagrams: the network with its detectors, signal timing, time-space diagrams
re-simulated on a corridor, and the controllers compared on one set of axes."""

from __future__ import annotations

import csv
import itertools
import shutil
from pathlib import Path

import pytest

from signal_marl.controllers import make_controller
from signal_marl.diagrams import plot_diagrams
from signal_marl.figures import plot_results
from signal_marl.results import Evaluation, write_results
from signal_marl.runner import run_one
from tests.test_figures import _make_results

CONTROLLERS = ("actuated", "pretimed")
RUN_S = 1600  # the diagrams' window is 600-1500 s into the period


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def arterial(tmp_path_factory) -> tuple[Path, list[Path], list[str]]:
    """An evaluation folder of arterial-3-v0 (two controllers, seed 0, the first 1600 s of the morning)
    and its diagrams."""
    folder = tmp_path_factory.mktemp("arterial")
    runs = [run_one(make_controller(c), "arterial-3-v0", "morning", 0, duration_s=RUN_S) for c in CONTROLLERS]
    settings = {
        "scenario": "arterial-3-v0",
        "controllers": list(CONTROLLERS),
        "periods": ["morning"],
        "seeds": [0],
    }
    write_results(Evaluation(runs, [], settings), folder)
    said: list[str] = []
    return folder, plot_diagrams(folder, say=said.append), said


@pytest.mark.sumo
def test_every_diagram_is_drawn_with_a_csv_beside_it(arterial):
    folder, written, said = arterial
    stems = ["queue_moving_average_by_controller", "delay_over_time_by_controller", "network"]
    stems += [f"{kind}_{c}" for c in CONTROLLERS for kind in ("signal_timing", "time_space")]
    assert {p.relative_to(folder / "figures").as_posix() for p in written} == {
        f"{stem}{suffix}" for stem in stems for suffix in (".png", ".csv")
    }
    assert said == []  # nothing left out, and the re-simulated greens are greens.csv's
    for png in (p for p in written if p.suffix == ".png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.sumo
def test_time_space_trajectories_run_forward_and_never_cross_a_red(arterial):
    folder, _, _ = arterial
    rows = _rows(folder / "figures" / "time_space_actuated.csv")
    assert {r["corridor"] for r in rows} == {"W", "E"}  # the arterial both ways
    for corridor in ("W", "E"):
        signals = [r for r in rows if r["corridor"] == corridor and r["kind"] == "signal"]
        stop_m = {r["id"]: float(r["distance_m"]) for r in signals}
        order = sorted(stop_m, key=stop_m.get)
        assert order == (["J1", "J2", "J3"] if corridor == "W" else ["J3", "J2", "J1"])
        gaps = [stop_m[b] - stop_m[a] for a, b in itertools.pairwise(order)]
        assert all(270 < gap < 300 for gap in gaps)  # 300 m apart, less the junctions' own lanes
        state = {(r["id"], float(r["time_s"])): r["signal"] for r in signals}
        assert set(state.values()) == {"G", "y", "r"}
        assert {t for _, t in state} == {float(t) for t in range(600, 1501)}
        paths: dict[str, list[tuple[float, float]]] = {}
        for r in rows:
            if r["corridor"] == corridor and r["kind"] == "vehicle":
                paths.setdefault(r["id"], []).append((float(r["time_s"]), float(r["distance_m"])))
        assert len(paths) > 50
        crossings = 0
        for path in paths.values():
            assert all(600 <= t <= 1500 for t, _ in path)
            assert all(d1 <= d2 + 1e-6 for (_, d1), (_, d2) in itertools.pairwise(path))
            for (t1, d1), (t2, d2) in itertools.pairwise(path):
                for tls, at in stop_m.items():
                    if d1 < at <= d2 and t2 - t1 <= 3:  # crossed it (on the junction's lanes meanwhile)
                        crossings += 1
                        seconds = range(int(t1) + 1, int(t2) + 1)
                        assert any(state[(tls, float(t))] != "r" for t in seconds), (tls, t1, t2)
        assert crossings > 20


@pytest.mark.sumo
def test_a_re_simulation_that_differs_from_greens_csv_is_said(arterial, tmp_path):
    folder, _, _ = arterial
    copy = tmp_path / "results"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("figures"))
    greens = (copy / "greens.csv").read_text().splitlines()
    header, first, *rest = greens
    fields = first.split(",")
    start = header.split(",").index("start_s")
    fields[start] = str(float(fields[start]) + 1)
    (copy / "greens.csv").write_text("\n".join([header, ",".join(fields), *rest]) + "\n")
    said: list[str] = []
    plot_diagrams(copy, say=said.append)
    controller = fields[0]
    assert said == [f"time_space_{controller}: the re-simulated greens differ from greens.csv (software or "
                    "controller changed since?)"]  # fmt: skip


@pytest.mark.sumo
def test_signal_timing_draws_the_greens_of_greens_csv_within_the_window(arterial):
    folder, _, _ = arterial
    for controller in CONTROLLERS:
        drawn = {(r["agent"], float(r["green_start_s"]), float(r["green_end_s"]))
                 for r in _rows(folder / "figures" / f"signal_timing_{controller}.csv")}  # fmt: skip
        greens = sorted(
            (r["agent"], float(r["start_s"]), float(r["end_s"]))
            for r in _rows(folder / "greens.csv")
            if r["controller"] == controller
        )
        following = {g: n[1] for g, n in itertools.pairwise(greens) if n[0] == g[0]}
        expected = {g for g in greens if g[1] <= 1500 and following.get(g, g[2] + 5) >= 600}
        assert drawn == expected and {a for a, _, _ in drawn} == {"J1", "J2", "J3"}


@pytest.mark.sumo
def test_the_network_picture_lists_every_detector_where_the_layout_puts_it(arterial):
    folder, _, _ = arterial
    rows = _rows(folder / "figures" / "network.csv")
    by_kind: dict[str, set[str]] = {}
    for r in rows:
        by_kind.setdefault(r["kind"], set()).add(r["where"])
    assert by_kind["advance loop"] == {"137.9 m upstream of the stop line"}
    assert by_kind["stop-bar presence zone"] == {"the last 55.0 m before the stop line"}
    assert sum(r["kind"] == "advance loop" for r in rows) == 12  # 3 signals x 4 approaches


def test_controllers_overlaid_are_the_per_controller_figures_numbers(tmp_path):
    results = _make_results(tmp_path / "results")
    with (results / "vehicles.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["controller", "period", "seed", "vehicle", "status", "depart_s", "delay_s"])
        writer.writerows([["fixed", "morning", 1, "a", "arrived", 100, 10],
                          ["fixed", "morning", 2, "b", "arrived", 200, 30],
                          ["fixed", "morning", 1, "c", "in_network", 1000, 5],
                          ["fixed", "morning", 1, "d", "not_inserted", "", 7]])  # fmt: skip
    plot_results(results)
    said: list[str] = []
    plot_diagrams(results, say=said.append)
    assert said == [f"network, time_space: not drawn: {results} holds no evaluation.json naming its scenario"]
    figures = results / "figures"
    delay = [r for r in _rows(figures / "delay_over_time_by_controller.csv") if r["controller"] == "fixed"]
    by_bin = {
        (r["period"], float(r["depart_from_s"])): (int(r["vehicles"]), r["mean_delay_s"]) for r in delay
    }
    assert by_bin[("morning", 0.0)] == (2, "20.0") and by_bin[("morning", 900.0)] == (1, "5.0")
    assert by_bin[("morning", 1800.0)] == (0, "")  # no vehicle: no mean
    overlay = _rows(figures / "queue_moving_average_by_controller.csv")
    for controller in ("fixed", "smart"):
        own: dict[tuple[str, str], float] = {}
        for r in _rows(figures / f"queue_moving_average_{controller}.csv"):
            if r["moving_average_veh"]:
                key = (r["period"], r["time_s"])
                own[key] = own.get(key, 0.0) + float(r["moving_average_veh"])
        mine = {(r["period"], r["time_s"]): float(r["moving_average_veh"]) for r in overlay
                if r["controller"] == controller and r["moving_average_veh"]}  # fmt: skip
        assert mine.keys() == own.keys() and len(mine) > 10
        assert all(mine[k] == pytest.approx(own[k]) for k in mine)
