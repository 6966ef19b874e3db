"""Behaviour is kept: every baseline's ``summary.csv`` on seeds 10000-10004 is reproduced byte for byte
(but ``wall_s``, a run's wall time) from ``tests/golden/``, which the code before the results module,
the pool and the typed controller specs wrote. The suite runs every baseline on one period, every seed;
``python benchmarks/golden_summaries.py`` checks every period and seed, and ``summary.md``, of every
scenario there."""

from __future__ import annotations

import pytest

import signal_marl
from benchmarks.golden_summaries import GOLDEN, first_difference, without_wall_time

pytestmark = pytest.mark.sumo


def test_golden_files_hold_every_baseline_period_and_seed():
    for scenario in ("douglas-70th-v0", "douglas-70th-turns-v0"):
        lines = without_wall_time((GOLDEN / scenario / "summary.csv").read_text())
        runs = {tuple(line.split(",")[:3]) for line in lines[1:]}
        assert len(runs) == len(lines) - 1 == 6 * 3 * 5, scenario  # six baselines, three periods, five seeds


def test_every_baseline_reproduces_its_golden_summary_on_the_midday(tmp_path):
    out = tmp_path / "eval"
    signal_marl.evaluate(
        "all", "douglas-70th-v0", "midday", "10000-10004", out_dir=out, workers=2, progress=False
    )
    golden = without_wall_time((GOLDEN / "douglas-70th-v0" / "summary.csv").read_text())
    expected = golden[:1] + [line for line in golden[1:] if line.split(",")[1] == "midday"]
    assert len(expected) == 1 + 6 * 5
    assert first_difference(expected, without_wall_time((out / "summary.csv").read_text())) is None
