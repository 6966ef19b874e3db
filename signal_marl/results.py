"""Result files of an evaluation: their columns, reading and writing them, and their statistics.

An evaluation folder (written by `evaluate`) holds ``summary.csv``
(`SUMMARY_FIELDS`), ``steps.csv`` (`STEP_FIELDS`, then a column per direction group and
lane), ``greens.csv`` (`GREEN_FIELDS`), ``queue_seconds.csv`` (`QUEUE_SECONDS_FIELDS`),
``vehicles.csv`` (`VEHICLE_FIELDS`), ``failures.csv`` (`FAILURE_FIELDS`), ``summary.md``
(`summary_markdown`), ``evaluation.json`` and, for a report, ``floor.csv`` (`FLOOR_FIELDS`).
The evaluation, the figures and the report read and write them through this module alone.

Statistics across seeds: `confidence_interval` (Student t, from scipy), `paired_comparison`
(seed by seed, common random numbers) and `summary_markdown`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import statistics
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.cache import atomic_write_text
from signal_marl.errors import ConfigurationError
from signal_marl.versions import software_versions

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
"""The files `evaluate` writes."""
FLOOR_FILE = "floor.csv"
"""The no-signal floor of an evaluation folder (the rows of `delay_floor`),
drawn by its figures."""
FLOOR_FIELDS = ("period", "seed", "floor_delay_s", "vehicles")
"""Columns of ``floor.csv``."""
STEP_FIELDS = ("controller", "period", "seed", "agent", "time_s", "step_s", "phase", "queue_veh")
"""The columns every ``steps.csv`` starts with (``queue_<GROUP>`` per direction group and ``q_<LANE>``
per lane follow)."""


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
        """The summary row of every run."""
        return [run.summary for run in self.runs]


def mean_or_nan(values: Iterable[float]) -> float:
    """The mean of ``values``; NaN for none (a run with no vehicle of a kind, a controller with no run)."""
    values = list(values)
    return float(np.mean(values)) if values else math.nan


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
_INTEGER = re.compile(r"-?[0-9]+")


def load_results(folder: Path | str) -> Evaluation:
    """An evaluation folder written by `evaluate`, read back: its runs
    (numbers as numbers, an empty cell as NaN), failures and ``evaluation.json`` (``settings``, with
    ``"software"``).

    A folder that is not whole, or whose files another program wrote, is refused with what is wrong."""
    folder = Path(folder)
    settings = load_record(folder)
    runs: dict[tuple[str, str, int], RunRecord] = {}
    for row in load_summary(folder):
        if _run_key(row) in runs:
            raise ConfigurationError(f"{folder / 'summary.csv'} holds the run {_run_key(row)} twice")
        runs[_run_key(row)] = RunRecord(summary=row)
    for name, kind, fields in (("steps.csv", "steps", STEP_FIELDS), ("greens.csv", "greens", GREEN_FIELDS),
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
    """The rows of an evaluation folder's ``summary.csv`` alone (`SUMMARY_FIELDS`)."""
    return _read_rows(Path(folder) / "summary.csv", SUMMARY_FIELDS)


def load_floor(folder: Path | str) -> list[dict[str, Any]]:
    """The rows of an evaluation folder's ``floor.csv`` (`FLOOR_FIELDS`)."""
    return _read_rows(Path(folder) / FLOOR_FILE, FLOOR_FIELDS)


def _run_key(row: Mapping[str, Any]) -> tuple[str, str, int]:
    return row["controller"], row["period"], row["seed"]


def _read_rows(path: Path, fields: Sequence[str]) -> list[dict[str, Any]]:
    """The rows of a result file whose header starts with ``fields``, each cell back to what
    `write_csv` was given."""
    if not path.is_file():
        raise ConfigurationError(f"{path} is missing: the evaluation folder is not whole")
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            rows = list(reader)
            header = reader.fieldnames or []
    except UnicodeDecodeError as error:
        raise ConfigurationError(f"{path} {_not_utf8(error)}: not a result file") from None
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


def write_csv(
    path: Path, fields: Sequence[str], rows: Iterable[Mapping[str, Any]], digits: int | None = 6
) -> Path:
    """Write ``rows`` under the header ``fields``, whole or not at all, and return ``path``: floats to
    ``digits`` significant digits (``None``: every digit), NaN as empty; a row's keys that are not
    ``fields`` are left out."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(fields), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _format(v, digits) for k, v in row.items()})
    atomic_write_text(path, text.getvalue())
    return path


def _format(value: Any, digits: int | None) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else value if digits is None else f"{value:.{digits}g}"
    return value


@dataclass
class Table:
    """The columns of a result file as read by `read_columns`: text cells, by column name."""

    path: Path
    columns: dict[str, list[str]]
    lines: int
    """How many data rows the file has."""

    def text(self, name: str) -> list[str]:
        """The column ``name``'s cells as text."""
        return self.columns[name]

    def numbers(self, name: str) -> np.ndarray:
        """The column as floats; an empty cell (how `write_csv` writes NaN) is NaN."""
        values = [value or "nan" for value in self.columns[name]]
        try:
            return np.array(values, dtype=float)
        except ValueError:
            for row, value in enumerate(values):
                try:
                    float(value)
                except ValueError:
                    raise ConfigurationError(
                        f"{self.path}: line {row + 2}, column {name!r}: expected a number, got {value!r}"
                    ) from None
            raise


def read_columns(
    path: Path, required: Sequence[str], extra: Callable[[str], bool] = lambda _: False
) -> Table:
    """The ``required`` columns (and those ``extra`` accepts) of a result file with a header row and at
    least one row, wherever they stand in it; a missing file or column, a short row or a file that is
    not UTF-8 is refused with what is wrong."""
    if not path.is_file():
        raise ConfigurationError(f"missing results file {path} (the evaluation writes it; run it first)")
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            return _columns(path, csv.reader(handle), required, extra)
    except UnicodeDecodeError as error:
        raise ConfigurationError(f"{path} {_not_utf8(error)}: not a results file") from None


def _not_utf8(error: UnicodeDecodeError) -> str:
    return f"is not UTF-8 text ({error.reason} at byte {error.start})"


def _columns(
    path: Path, reader: Iterator[list[str]], required: Sequence[str], extra: Callable[[str], bool]
) -> Table:
    header = next(reader, None)
    if header is None:
        raise ConfigurationError(f"{path} is empty: expected a header row and one row per result")
    header = [name.strip() for name in header]
    missing = [name for name in required if name not in header]
    if missing:
        raise ConfigurationError(f"{path} lacks the column(s) {missing}; its header is {header}")
    keep = {name: header.index(name) for name in header if name in required or extra(name)}
    columns: dict[str, list[str]] = {name: [] for name in keep}
    lines = 0
    for number, row in enumerate(reader, start=2):
        if not row:
            continue
        if len(row) < len(header):
            raise ConfigurationError(f"{path}: line {number} has {len(row)} fields, header {len(header)}")
        for name, index in keep.items():
            columns[name].append(row[index].strip())
        lines += 1
    if lines == 0:
        raise ConfigurationError(f"{path} has a header but no rows: the evaluation produced no results")
    return Table(path, columns, lines)


@dataclass(frozen=True)
class Interval:
    """A Student-t confidence interval of a mean over seeds (see `student_t_interval`)."""

    count: int
    """How many values (NaN left out)."""
    mean: float
    """Their mean (NaN for none)."""
    std: float
    """Their sample standard deviation (NaN for fewer than two)."""
    t: float
    """The Student-t quantile of the interval's level, ``count - 1`` degrees of freedom."""
    half_width: float
    """``t * std / sqrt(count)`` (NaN for fewer than two values)."""


def t_quantile(level: float, degrees_of_freedom: int) -> float:
    """The two-sided ``level`` quantile of Student's t (0.975 for ``level`` 0.95), from scipy."""
    from scipy import stats

    return float(stats.t.ppf(0.5 + level / 2, degrees_of_freedom))


def student_t_interval(values: Iterable[float], level: float = 0.95) -> Interval:
    """The ``level`` Student-t confidence interval of the mean of ``values``, NaN left out."""
    data = [v for v in values if not math.isnan(v)]
    if len(data) < 2:
        return Interval(len(data), statistics.fmean(data) if data else math.nan, math.nan, math.nan, math.nan)
    std, t = statistics.stdev(data), t_quantile(level, len(data) - 1)
    return Interval(len(data), statistics.fmean(data), std, t, t * std / math.sqrt(len(data)))


def confidence_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval over ``values``."""
    interval = student_t_interval(values, level)
    return interval.mean, interval.half_width


@dataclass(frozen=True)
class PairedComparison:
    """One controller against another in one period, seed by seed (see `paired_comparison`)."""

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
    seeds' demand does to both (common random numbers). ``rows``: `Evaluation.summary` or the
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
