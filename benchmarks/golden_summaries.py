"""The full golden check: every baseline's ``summary.csv`` and ``summary.md`` on seeds 10000-10004, every
period, reproduced byte for byte from the files in ``tests/golden/<scenario>/``.

Run: ``python benchmarks/golden_summaries.py [--scenario douglas-70th-v0] [--workers 2]`` (about 2-4
minutes for ``douglas-70th-v0`` and 5-10 minutes for ``douglas-70th-turns-v0`` on 2 cores); it exits 1
and names the first differing line when a file differs. The test suite checks a subset
(``tests/test_golden.py``). Only ``wall_s``, the wall time of a run, is left out of the comparison.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

GOLDEN = Path(__file__).resolve().parent.parent / "tests" / "golden"
SEEDS = "10000-10004"


def without_wall_time(text: str) -> list[str]:
    """The lines of a ``summary.csv`` text without their last cell, ``wall_s`` (a run's wall time)."""
    lines = text.splitlines(keepends=True)
    assert lines and lines[0].rstrip("\r\n").endswith(",wall_s"), lines[:1]
    return [line.rstrip("\r\n").rsplit(",", 1)[0] + line[len(line.rstrip("\r\n")) :] for line in lines]


def first_difference(expected: list[str], got: list[str]) -> str | None:
    """The first line where ``got`` differs from ``expected``, described; ``None`` when they agree."""
    for number, (want, have) in enumerate(zip(expected, got, strict=False), start=1):
        if want != have:
            return f"line {number}: expected {want!r}, got {have!r}"
    if len(expected) != len(got):
        return f"{len(expected)} lines expected, got {len(got)}"
    return None


def check(scenario: str, workers: int | None) -> list[str]:
    """Evaluate every baseline on every period of ``scenario`` and seeds 10000-10004; the differences
    from the golden files."""
    from signal_marl import evaluate

    golden = GOLDEN / scenario
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "eval"
        evaluate("all", scenario, "all", SEEDS, out_dir=out, workers=workers, progress=True)
        summary, markdown = (out / "summary.csv").read_bytes(), (out / "summary.md").read_bytes()
    problems = []
    csv_difference = first_difference(
        without_wall_time((golden / "summary.csv").read_bytes().decode()), without_wall_time(summary.decode())
    )
    if csv_difference:
        problems.append(f"{scenario} summary.csv {csv_difference}")
    if markdown != (golden / "summary.md").read_bytes():
        md_difference = first_difference(
            (golden / "summary.md").read_text().splitlines(), markdown.decode().splitlines()
        )
        problems.append(f"{scenario} summary.md {md_difference or 'differs in its line endings'}")
    return problems


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--scenario", action="append", default=None,
        help="a scenario of tests/golden/ (repeat; default: every one there)",
    )  # fmt: skip
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    scenarios = args.scenario or sorted(p.name for p in GOLDEN.iterdir() if p.is_dir())
    problems = [problem for scenario in scenarios for problem in check(scenario, args.workers)]
    for problem in problems:
        print(f"DIFFERS: {problem}", file=sys.stderr)
    if not problems:
        print(f"identical: {', '.join(scenarios)} (summary.csv but wall_s, summary.md)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
