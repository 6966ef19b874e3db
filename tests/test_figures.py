"""Figures of an evaluation folder, from small synthetic CSVs whose plotted numbers are known by hand."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from signal_marl import figure_data
from signal_marl.errors import ConfigurationError
from signal_marl.figures import caption, plot_results

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CONTROLLERS = ("fixed", "smart")
PERIODS = ("morning", "evening")
SEEDS = ("9", "10")  # numeric order: 9 is the smallest seed (as text, "10" sorts first)
SUMMARY_HEADER = (
    "controller,period,seed,mean_delay_s,mean_queue_veh,throughput_veh,vehicles,arrived,in_network,"
    "not_inserted,teleports,mean_travel_time_s,mean_waiting_s,mean_stops,wall_s"
).split(",")
DELAYS = {  # (controller, period) -> delay per seed
    ("fixed", "morning"): {"9": 30.0, "10": 34.0},
    ("fixed", "evening"): {"9": 40.0, "10": 40.0},
    ("smart", "morning"): {"9": 20.0, "10": 26.0},
    ("smart", "evening"): {"9": 10.0, "10": 12.0, "11": 17.0},  # a third seed: df = 2
}
SMART_STEPS_S = (3.0, 15.0)  # the smart controller's steps alternate between these lengths


def _fixed_steps(seed: str) -> list[tuple[float, float, float, float]]:
    """(time_s, step_s, queue_WE, queue_NS): 200 steps of 5 s; WE alternates 0/1, NS is 2 (seed 9) or 3."""
    ns = 2.0 if seed == "9" else 3.0
    return [(5.0 * i, 5.0, float((i - 1) % 2), ns) for i in range(1, 201)]


def _smart_steps(seed: str) -> list[tuple[float, float, float, float]]:
    """Steps alternating 3 s / 15 s up to 1008 s; WE ramps 1, 2, 3, ...; NS 0.4 then 0.6 (bins 0 and 1)."""
    rows, t, i = [], 0.0, 0
    while t < 1000:
        step = SMART_STEPS_S[i % 2]
        t += step
        i += 1
        rows.append((t, step, float(i), 0.4 if i % 2 else 0.6 + (seed == "10")))
    return rows


STEPS = {"fixed": _fixed_steps, "smart": _smart_steps}
QUEUE_SECONDS = {  # controller -> seed -> group -> {queue: seconds}, in every period (1000 s each)
    "fixed": {
        "9": {"WE": {0: 250, 1: 500, 2: 250}, "NS": {2: 1000}},
        "10": {"WE": {0: 250, 1: 500, 2: 250}, "NS": {3: 1000}},
    },
    "smart": {  # WE: 0.4 % of the time at 40, beyond the 99.5 % every histogram shows
        "9": {"WE": {1: 600, 2: 396, 40: 4}, "NS": {0: 400, 1: 600}},
        "10": {"WE": {1: 600, 2: 396, 40: 4}, "NS": {0: 400, 2: 600}},
    },
}
GREENS = {  # controller -> (group, start_s, green_s) per green, in every period and seed
    "fixed": [("WE", 0.0, 60.0), ("NS", 65.0, 60.0), ("WE", 130.0, 60.0), ("NS", 195.0, 60.0)],
    "smart": [("WE", 0.0, 80.0), ("NS", 85.0, 10.0), ("WE", 120.0, 72.5), ("NS", 197.5, 12.0)],
}


def _write(path: Path, header: list[str], rows: list[list[object]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)


def _make_results(folder: Path, groups: tuple[str, str] = ("WE", "NS")) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    summary = []
    for (controller, period), per_seed in DELAYS.items():
        for seed, delay in per_seed.items():
            summary.append([controller, period, seed, delay, 1, 100, 110, 100, 10, 0, 0, 60, 20, 1, 0.5])
    _write(folder / "summary.csv", SUMMARY_HEADER, summary)
    a, b = groups
    header = ["controller", "period", "seed", "agent", "time_s", "step_s", "phase", "queue_veh"]
    header += [f"queue_{a}", f"queue_{b}", "q_lane_0", "q_lane_1"]
    steps, greens, queue_seconds = [], [], []
    for controller in CONTROLLERS:
        for period in PERIODS:
            for seed in SEEDS:
                for t, step, qa, qb in STEPS[controller](seed):
                    steps.append([controller, period, seed, "C", t, step, 0, qa + qb, qa, qb, 99, 99])
                for group, counts in QUEUE_SECONDS[controller][seed].items():
                    name = a if group == "WE" else b
                    queue_seconds += [[controller, period, seed, "C", name, q, n] for q, n in counts.items()]
                for group, start, green in GREENS[controller]:
                    name = a if group == "WE" else b
                    greens.append(
                        [controller, period, seed, "C", 2, name, start, start + green, green, 60 - green]
                    )
    _write(folder / "steps.csv", header, steps)
    greens_header = "controller,period,seed,agent,phase,group,start_s,end_s,green_s,maxout_countdown_s"
    _write(folder / "greens.csv", greens_header.split(","), greens)
    queue_header = "controller,period,seed,agent,group,queue_veh,seconds"
    _write(folder / "queue_seconds.csv", queue_header.split(","), queue_seconds)
    return folder


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def figures(tmp_path_factory) -> tuple[Path, list[Path]]:
    results = _make_results(tmp_path_factory.mktemp("results"))
    return results / "figures", plot_results(results)


def test_writes_every_figure_as_png_with_a_csv_beside_it(figures):
    out, written = figures
    stems = [f"{kind}_{c}" for c in CONTROLLERS for kind in ("maxout_timeline", "maxout_histogram")]
    stems += [f"{kind}_{c}" for c in CONTROLLERS for kind in ("queue_histogram", "queue_moving_average")]
    stems.append("delay_by_controller")
    expected = {out / f"{stem}{suffix}" for stem in stems for suffix in (".png", ".csv")}
    assert set(written) == expected
    assert len(written) == len(expected)
    for path in written:
        assert path.is_file()
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == PNG_MAGIC
            from matplotlib.image import imread

            height, width = imread(path).shape[:2]
            assert width > 600 and height > 400


def _expected_grid_values(steps, column: int, grid_s: float = 5.0) -> list[float]:
    """Resample by a plain search: each grid time takes the value of the first step ending at or after it."""
    values, last_end = [], steps[-1][0]
    k = 1
    while k * grid_s <= last_end:
        g = k * grid_s
        values.append(next(row[column] for row in steps if row[0] >= g))
        k += 1
    return values


def test_moving_average_of_known_series(figures):
    out, _ = figures
    rows = _rows(out / "queue_moving_average_fixed.csv")
    assert {r["seed"] for r in rows} == {"9"}  # the smallest seed, numerically
    morning_we = [r for r in rows if r["period"] == "morning" and r["group"] == "WE"]
    morning_ns = [r for r in rows if r["period"] == "morning" and r["group"] == "NS"]
    assert [float(r["time_s"]) for r in morning_we] == [5.0 * k for k in range(1, 201)]
    assert morning_we[0]["clock"] == "07:00" and morning_we[-1]["clock"] == "07:17"  # 07:16:40 rounds up
    assert all(r["moving_average_veh"] == "" for r in morning_we[:99])  # NaN, written empty
    assert all(float(r["moving_average_veh"]) == pytest.approx(0.5) for r in morning_we[99:])  # 0,1,0,1...
    assert len(morning_ns) == 200  # both groups' moving averages
    assert all(float(r["moving_average_veh"]) == pytest.approx(2.0) for r in morning_ns[99:])  # seed 9's 2

    rows = _rows(out / "queue_moving_average_smart.csv")
    we = [r for r in rows if r["period"] == "evening" and r["group"] == "WE"]
    expected = _expected_grid_values(_smart_steps("9"), column=2)
    assert [float(r["queue_veh"]) for r in we] == expected
    assert expected[:6] == [2.0, 2.0, 2.0, 3.0, 4.0, 4.0]  # steps end at 3, 18, 21, 36: 5 s -> step 2
    for k in (99, 150, len(expected) - 1):
        assert float(we[k]["moving_average_veh"]) == pytest.approx(sum(expected[k - 99 : k + 1]) / 100)


def test_queue_histogram_counts_the_seconds_pooled_over_seeds_and_periods(figures):
    out, _ = figures
    # From queue_seconds.csv, not from the steps' means (the fixed WE steps alternate 0 and 1 only).
    rows = _rows(out / "queue_histogram_fixed.csv")
    seconds = {(r["group"], int(r["queue_veh"])): float(r["time_s"]) for r in rows}
    assert [seconds[("WE", q)] for q in (0, 1, 2, 3)] == [1000.0, 2000.0, 1000.0, 0.0]  # 2 periods x 2 seeds
    assert [seconds[("NS", q)] for q in (0, 1, 2, 3)] == [0.0, 0.0, 2000.0, 2000.0]  # 2 in seed 9, 3 in 10
    share = {(r["group"], int(r["queue_veh"])): float(r["share_of_time"]) for r in rows}
    assert share[("WE", 1)] == pytest.approx(0.5) and share[("NS", 3)] == pytest.approx(0.5)

    rows = _rows(out / "queue_histogram_smart.csv")
    seconds = {(r["group"], int(r["queue_veh"])): float(r["time_s"]) for r in rows}
    assert [seconds[("NS", q)] for q in (0, 1, 2)] == [1600.0, 1200.0, 1200.0]
    # The shared x axis ends at 3 (fixed NS); smart WE's 0.4 % at 40 is beyond it, and its CSV row kept.
    assert [seconds[("WE", q)] for q in (0, 1, 2, 3, 40)] == [0.0, 2400.0, 1584.0, 0.0, 16.0]
    assert {r["queue_veh"] for r in rows} == {"0", "1", "2", "3", "40"}
    assert {r["queue_veh"] for r in _rows(out / "queue_histogram_fixed.csv")} == {"0", "1", "2", "3"}


def test_queue_histogram_legend_gives_the_exact_mean_and_the_time_beyond_the_axis(tmp_path, monkeypatch):
    from signal_marl import figures

    results = figure_data.load_plot_data(_make_results(tmp_path))
    histograms = {c: figure_data.queue_histogram(results, c) for c in results.controllers}
    assert figure_data.queue_range(histograms.values()) == (0, 3)
    drawn, original = [], figures._figure

    def spy(*args):
        drawn.append(original(*args))
        return drawn[-1]

    monkeypatch.setattr(figures, "_figure", spy)
    figures._queue_histogram_figure(results, "smart", figures._Output(tmp_path), (0, 3), histograms["smart"])
    legend = [t.get_text() for t in drawn[0].axes[0].get_legend().get_texts()]
    # WE: (2400 x 1 + 1584 x 2 + 16 x 40) / 4000 = 1.552; NS: (1200 x 1 + 1200 x 2) / 4000 = 0.9
    assert legend == ["WE (mean 1.6 veh; 0.4% of the time above 3)", "NS (mean 0.9 veh)"]


def test_maxout_histogram_bins_are_5_s_wide_and_centred_on_multiples_of_5(figures):
    out, _ = figures
    rows = _rows(out / "maxout_histogram_smart.csv")
    counts = {(r["group"], float(r["bin_centre_s"])): int(r["greens"]) for r in rows if int(r["greens"])}
    # Per (period, seed): WE countdowns -20 and -12.5 (bin [-12.5, -7.5)), NS 50 and 48 (both bin 50).
    assert counts == {("WE", -20.0): 4, ("WE", -10.0): 4, ("NS", 50.0): 8}
    assert all(float(r["bin_high_s"]) - float(r["bin_low_s"]) == 5.0 for r in rows)
    fixed = _rows(out / "maxout_histogram_fixed.csv")
    assert {(r["group"], float(r["bin_centre_s"])): int(r["greens"]) for r in fixed if int(r["greens"])} == {
        ("WE", 0.0): 8,
        ("NS", 0.0): 8,
    }
    assert [r["bin_low_s"] for r in fixed] == [r["bin_low_s"] for r in rows]  # shared x range


def test_a_rare_green_far_past_max_green_does_not_set_every_figure_s_axis(tmp_path):
    folder = _make_results(tmp_path / "results")
    with (folder / "greens.csv").open("a", newline="") as handle:  # 1000 more fixed greens, one of 400 s
        writer = csv.writer(handle)
        for k in range(1000):
            green = 400.0 if k == 0 else 60.0
            start = 1000 + 70 * k
            writer.writerow(["fixed", "morning", "9", "C", 2, "WE", start, start + green, green, 60 - green])
    results = figure_data.load_plot_data(folder)
    assert figure_data.countdown_range(results) == (-20.0, 50.0)  # smart's -20: every controller's 99.9 %
    plot_results(folder)
    fixed = _rows(folder / "figures" / "maxout_histogram_fixed.csv")
    assert float(fixed[0]["bin_low_s"]) == -22.5  # the bin of -20, not of -340
    we = [r for r in fixed if r["group"] == "WE"]
    assert sum(int(r["greens"]) for r in we) == 8 + 999  # the 400 s green is left out of the bins
    assert sum(float(r["share_of_group_greens"]) for r in we) == pytest.approx(1007 / 1008)
    countdowns = results.greens.numbers("maxout_countdown_s")
    assert figure_data.below_text(countdowns, -20.0) == "1 green below -20 s not shown, the lowest -340 s"


def test_maxout_timeline_uses_the_smallest_seed_and_clock_times(figures):
    out, _ = figures
    rows = _rows(out / "maxout_timeline_smart.csv")
    assert {r["seed"] for r in rows} == {"9"}
    assert len(rows) == 2 * len(GREENS["smart"])
    evening = sorted((r for r in rows if r["period"] == "evening"), key=lambda r: float(r["start_s"]))
    assert [r["start_clock"] for r in evening] == ["15:00", "15:01", "15:02", "15:03"]  # 197.5 s -> 15:03
    assert [float(r["maxout_countdown_s"]) for r in evening] == [-20.0, 50.0, -12.5, 48.0]


def test_resampling_starts_at_the_first_grid_time_a_step_covers():
    time_s = np.arange(11.0, 31.0)  # 1 s steps from 10 s on, as the evaluation records them
    grid, values = figure_data.resample(time_s, np.ones_like(time_s), time_s * 10)
    assert grid.tolist() == [15.0, 20.0, 25.0, 30.0]  # 10 s is the first step's start, not covered
    assert values.tolist() == [150.0, 200.0, 250.0, 300.0]


def _t975_df1() -> float:
    return math.tan(math.pi * (0.975 - 0.5))  # Student t with 1 df is the standard Cauchy


def _t975_df2() -> float:
    p = 0.975
    return (2 * p - 1) / math.sqrt(2 * p * (1 - p))  # closed form for 2 df


def test_delay_means_and_student_t_intervals(figures):
    out, _ = figures
    rows = {(r["controller"], r["period"]): r for r in _rows(out / "delay_by_controller.csv")}
    assert set(rows) == set(DELAYS)
    r = rows[("fixed", "morning")]
    assert int(r["seeds"]) == 2
    assert float(r["mean_delay_s"]) == pytest.approx(32.0)
    assert float(r["std_delay_s"]) == pytest.approx(math.sqrt(8.0))
    assert float(r["t_975"]) == pytest.approx(_t975_df1(), rel=1e-6)
    assert float(r["ci95_half_width_s"]) == pytest.approx(_t975_df1() * math.sqrt(8.0) / math.sqrt(2))
    assert float(r["ci95_low_s"]) == pytest.approx(32.0 - _t975_df1() * 2.0)
    r = rows[("smart", "evening")]
    assert int(r["seeds"]) == 3 and float(r["mean_delay_s"]) == pytest.approx(13.0)
    assert float(r["ci95_half_width_s"]) == pytest.approx(_t975_df2() * math.sqrt(13.0) / math.sqrt(3))
    assert float(rows[("fixed", "evening")]["ci95_half_width_s"]) == 0.0  # identical seeds


def test_the_no_signal_floor_is_drawn_when_the_folder_has_one(tmp_path):
    results = _make_results(tmp_path / "results")
    _write(results / "floor.csv", ["period", "seed", "floor_delay_s", "vehicles"],
           [["morning", 9, 5.0, 100], ["morning", 10, 7.0, 100]])  # fmt: skip
    plot_results(results)
    rows = {(r["controller"], r["period"]): r for r in _rows(results / "figures" / "delay_by_controller.csv")}
    floor = rows.pop(("no-signal floor", "morning"))
    assert int(floor["seeds"]) == 2 and float(floor["mean_delay_s"]) == pytest.approx(6.0)
    assert set(rows) == set(DELAYS)  # no floor for the evening, which floor.csv does not cover


def test_a_controller_keeps_its_colour_whichever_others_are_plotted(tmp_path, monkeypatch):
    import matplotlib.axes

    drawn = set()
    original = matplotlib.axes.Axes.bar

    def bar(self, *args, **kwargs):
        drawn.add((kwargs.get("label"), kwargs.get("color")))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "bar", bar)
    for run, names in {"one": ("pretimed", "dqn"), "two": ("my-rule", "dqn")}.items():
        folder = _make_results(tmp_path / run)
        for table in folder.glob("*.csv"):
            text = table.read_text()
            for old, new in zip(CONTROLLERS, names, strict=True):
                text = text.replace(f"\n{old},", f"\n{new},")
            table.write_text(text)
        plot_results(folder)
    controllers = {(label, colour) for label, colour in drawn if label in {"pretimed", "dqn", "my-rule"}}
    assert controllers == {("pretimed", "tab:gray"), ("dqn", "tab:red"), ("my-rule", "tab:orange")}


def test_custom_output_folder(tmp_path):
    out = tmp_path / "elsewhere"
    written = plot_results(_make_results(tmp_path / "results", groups=("EW", "SN")), out)
    assert all(path.parent == out for path in written) and len(written) == 18
    assert not (tmp_path / "results" / "figures").exists()
    # The direction groups come from the column names.
    assert {r["group"] for r in _rows(out / "queue_histogram_fixed.csv")} == {"EW", "SN"}
    assert {r["group"] for r in _rows(out / "maxout_histogram_fixed.csv")} == {"EW", "SN"}
    assert {r["group"] for r in _rows(out / "queue_moving_average_smart.csv")} == {"EW", "SN"}


def test_figures_for_a_paper_in_pdf_and_svg_are_the_same_for_the_same_results(tmp_path):
    results = _make_results(tmp_path / "results")
    first = plot_results(results, tmp_path / "a", ("pdf", "png", "svg"))
    assert [p.suffix for p in first[:4]] == [".pdf", ".png", ".svg", ".csv"]  # each figure, then its CSV
    assert len(first) == 9 * 4
    for path in first:
        data = path.read_bytes()
        if path.suffix == ".pdf":
            assert data.startswith(b"%PDF") and b"/FontFile2" in data  # TrueType fonts embedded
            assert b"/Type3" not in data and b"/CreationDate" not in data
        elif path.suffix == ".svg":
            assert b"<svg" in data and b"<dc:date>" not in data
        elif path.suffix == ".png":
            assert data[:8] == PNG_MAGIC
    again = plot_results(results, tmp_path / "b", ("pdf", "png", "svg"))
    assert [p.read_bytes() for p in again] == [p.read_bytes() for p in first]


@pytest.mark.parametrize(
    ("formats", "message"),
    [(("pdf", "jpg"), "unknown figure format 'jpg': choose one or more of png, pdf, svg"),
     ((), "no figure format"), (("svg", "SVG"), "figure format svg given twice"),
     ("pdf", "a sequence of format names")],
)  # fmt: skip
def test_a_bad_figure_format_is_refused_before_anything_is_written(tmp_path, formats, message):
    results = _make_results(tmp_path / "results")
    with pytest.raises(ConfigurationError, match=message):
        plot_results(results, tmp_path / "out", formats)
    assert not (tmp_path / "out").exists()


def test_cli_plot_takes_the_formats_comma_separated(tmp_path, capsys):
    from signal_marl.cli import main

    results = _make_results(tmp_path / "results")
    assert main(["plot", str(results), "--format", "png,pdf"]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted({Path(p).suffix for p in printed}) == [".csv", ".pdf", ".png"]
    # 27 of the paper's figures, 9 diagrams: the controllers' queues overlaid and a signal timing each
    assert all(Path(p).is_file() for p in printed) and len(printed) == 27 + 9
    assert main(["plot", str(results), "--format", "tiff"]) == 2
    assert "unknown figure format 'tiff'" in capsys.readouterr().err
    a_file = tmp_path / "figure.png"
    a_file.write_bytes(b"kept")
    assert main(["plot", str(results), "--out", str(a_file)]) == 2  # one line, no traceback
    assert capsys.readouterr().err.startswith(f"signal-marl: error: [Errno 17] File exists: '{a_file}'")
    assert a_file.read_bytes() == b"kept"


def test_missing_folder(tmp_path):
    with pytest.raises(ConfigurationError, match="does not exist"):
        plot_results(tmp_path / "nowhere")


def test_a_report_folder_points_to_its_evaluation(tmp_path):
    _make_results(tmp_path / "evaluation")
    with pytest.raises(ConfigurationError, match=f"plot that folder .*--out {tmp_path / 'figures'}"):
        plot_results(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluation"]  # nothing drawn


@pytest.mark.parametrize("name", ["summary.csv", "steps.csv", "greens.csv", "queue_seconds.csv"])
def test_missing_file_is_named(tmp_path, name):
    (_make_results(tmp_path) / name).unlink()
    with pytest.raises(ConfigurationError, match=f"missing results file .*{name}"):
        plot_results(tmp_path)


@pytest.mark.parametrize("name", ["summary.csv", "steps.csv", "greens.csv", "queue_seconds.csv"])
def test_empty_results(tmp_path, name):
    path = _make_results(tmp_path) / name
    path.write_text(path.read_text().splitlines()[0] + "\n")
    with pytest.raises(ConfigurationError, match=f"{name} has a header but no rows"):
        plot_results(tmp_path)
    path.write_text("")
    with pytest.raises(ConfigurationError, match=f"{name} is empty"):
        plot_results(tmp_path)


def test_missing_column_and_bad_number(tmp_path):
    path = _make_results(tmp_path) / "summary.csv"
    text = path.read_text()
    path.write_text(text.replace("mean_delay_s", "delay", 1))
    with pytest.raises(ConfigurationError, match=r"summary.csv lacks the column\(s\) \['mean_delay_s'\]"):
        plot_results(tmp_path)
    lines = text.splitlines()
    lines[2] = lines[2].replace(",34.0,", ",slow,")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        ConfigurationError, match="line 3, column 'mean_delay_s': expected a number, got 'slow'"
    ):
        plot_results(tmp_path)


def test_steps_without_group_queues(tmp_path):
    path = _make_results(tmp_path) / "steps.csv"
    text = path.read_text()
    path.write_text(text.replace("queue_WE", "qWE", 1).replace("queue_NS", "qNS", 1))
    with pytest.raises(ConfigurationError, match="no per-group queue column"):
        plot_results(tmp_path)


def test_controllers_whose_names_hold_a_dot_get_figures_of_their_own(tmp_path):
    # the planners' names give their sight in metres: -sight-137.9m and -sight-137.5m must not share
    # a file (cutting at the last dot gave both ...-sight-137.png)
    results = _make_results(tmp_path / "results")
    names = {"fixed": "clairvoyant-sight-137.5m", "smart": "clairvoyant-sight-137.9m"}
    for csv_file in results.glob("*.csv"):
        lines = csv_file.read_text().splitlines(keepends=True)
        renamed = [names[line.split(",", 1)[0]] + "," + line.split(",", 1)[1] if k else line
                   for k, line in enumerate(lines)]  # fmt: skip
        csv_file.write_text("".join(renamed))
    paths = plot_results(results)
    assert len(set(paths)) == len(paths)
    for name in names.values():
        png = results / "figures" / f"queue_histogram_{name}.png"
        assert png in paths and png.read_bytes().startswith(PNG_MAGIC)
        assert (results / "figures" / f"queue_histogram_{name}.csv").is_file()
        assert caption(png).startswith(f"{name}: ")


def test_maxout_timeline_draws_one_line_per_signal(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    from signal_marl import figures

    results = _make_results(tmp_path / "results")
    greens = _rows(results / "greens.csv")
    second = [{**row, "agent": "J2", "start_s": float(row["start_s"]) + 1} for row in greens]
    _write(results / "greens.csv", list(greens[0]), [list(row.values()) for row in greens + second])
    lines, drawing, plot, timeline = [], [], Axes.plot, figures._maxout_timeline

    def recording_plot(self, x, y, *args, **kwargs):
        if drawing and not args:  # the lines joining a signal's greens (its markers pass a format)
            lines.append(list(x))
        return plot(self, x, y, *args, **kwargs)

    def recording_timeline(*args, **kwargs):
        drawing.append(True)
        try:
            return timeline(*args, **kwargs)
        finally:
            drawing.pop()

    monkeypatch.setattr(Axes, "plot", recording_plot)
    monkeypatch.setattr(figures, "_maxout_timeline", recording_timeline)
    plot_results(results, tmp_path / "figures")
    per_figure = len(PERIODS) * 2 * 2  # periods x groups x signals, in each controller's figure
    assert len(lines) == len(CONTROLLERS) * per_figure
    assert all(len(x) == 2 for x in lines)  # each signal's two greens of a group, not the four of both
    assert [0.0, 130.0] in lines and [1.0, 131.0] in lines  # fixed's WE greens at C, and at J2


def test_a_results_file_that_is_not_utf8_is_refused_with_a_clear_error(tmp_path, capsys):
    from signal_marl.cli import main

    results = _make_results(tmp_path / "results")
    summary = results / "summary.csv"
    header, rest = summary.read_bytes().split(b"\n", 1)
    summary.write_bytes(header + b"\n\xe9" + rest)  # a byte that is not UTF-8, as a Latin-1 editor saves
    with pytest.raises(ConfigurationError, match=r"summary\.csv is not UTF-8 text"):
        plot_results(results)
    assert main(["plot", str(results)]) == 2
    assert "is not UTF-8 text" in capsys.readouterr().err
