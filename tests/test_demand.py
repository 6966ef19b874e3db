"""Volume tables, demand schedules and SUMO route text (no SUMO)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from signal_marl.demand import DemandSchedule, Route, load_volumes, resolve_demand, routes_xml
from signal_marl.errors import DemandError
from signal_marl.network import networks_root
from signal_marl.registry import PAPER_PERIODS

ROUTES = ("N", "S", "W", "E")
DOUGLAS = networks_root() / "douglas_70th" / "volumes.csv"
TRAIN_RANGE = (135.0, 2400.0)


@pytest.fixture(scope="module")
def table():
    return load_volumes(DOUGLAS, ROUTES)


def write(tmp_path, text: str):
    path = tmp_path / "volumes.csv"
    path.write_text(text)
    return path


def resolve(name, table, seed=0):
    return resolve_demand(name, table, PAPER_PERIODS, ROUTES, np.random.default_rng(seed), TRAIN_RANGE)


# ------------------------------------------------------------------------------------- load_volumes


def test_douglas_table(table):
    assert table.hours == ("0700", "0800", "1100", "1200", "1500", "1600", "1700")
    assert dict(table.rates["1700"]) == {"N": 185.0, "S": 225.0, "W": 862.0, "E": 699.0}
    assert dict(table.rates["0700"]) == {"N": 195.0, "S": 178.0, "W": 430.0, "E": 566.0}
    assert dict(table.rates["1100"]) == {"N": 88.0, "S": 99.0, "W": 527.0, "E": 545.0}


def test_extra_columns_and_comments_are_ignored(tmp_path):
    path = write(tmp_path, "# a comment\nhour,N,S,note\n\n0700,1,2.5,x\n  # indented comment\n0800, 3 ,4,y\n")
    t = load_volumes(path, ("N", "S"))
    assert t.hours == ("0700", "0800")
    assert dict(t.rates["0700"]) == {"N": 1.0, "S": 2.5}
    assert dict(t.rates["0800"]) == {"N": 3.0, "S": 4.0}


def test_a_spreadsheets_byte_order_mark_is_no_part_of_the_header(tmp_path):
    path = tmp_path / "volumes.csv"
    path.write_bytes("hour,N\n0700,5\n".encode("utf-8-sig"))
    assert dict(load_volumes(path, ("N",)).rates["0700"]) == {"N": 5.0}


def test_a_quoted_field_over_two_lines_is_reported_at_its_line(tmp_path):
    path = write(tmp_path, 'hour,N,S,W,E\n0700,1,2,3,4\n0800,1,"2\n",x,4\n')
    with pytest.raises(DemandError, match=r"line 4: W='x' is not a number"):
        load_volumes(path, ROUTES)


def test_zero_volume_is_allowed(tmp_path):
    t = load_volumes(write(tmp_path, "hour,N\n0700,0\n"), ("N",))
    assert t.rates["0700"]["N"] == 0.0


def test_missing_file(tmp_path):
    with pytest.raises(DemandError, match="does not exist"):
        load_volumes(tmp_path / "nope.csv", ROUTES)


def test_missing_column(tmp_path):
    path = write(tmp_path, "hour,N,S,W\n0700,1,2,3\n")
    with pytest.raises(DemandError, match=r"lacks column\(s\) \['E'\]"):
        load_volumes(path, ROUTES)


def test_missing_hour_column(tmp_path):
    path = write(tmp_path, "time,N,S,W,E\n0700,1,2,3,4\n")
    with pytest.raises(DemandError, match=r"lacks column\(s\) \['hour'\]"):
        load_volumes(path, ROUTES)


def test_negative_value(tmp_path):
    path = write(tmp_path, "hour,N,S,W,E\n0700,1,2,3,4\n0800,1,-5,3,4\n")
    with pytest.raises(DemandError, match=r"line 3: S='-5'; volumes must be finite and >= 0"):
        load_volumes(path, ROUTES)


@pytest.mark.parametrize("text", ["nan", "NaN", "inf", "-inf"])
def test_non_finite_value(tmp_path, text):
    path = write(tmp_path, f"hour,N,S,W,E\n0700,1,2,{text},4\n")
    with pytest.raises(DemandError, match=rf"line 2: W='{text}'; volumes must be finite"):
        load_volumes(path, ROUTES)


@pytest.mark.parametrize("text", ["lots", "1,5", ""])
def test_non_number(tmp_path, text):
    path = write(tmp_path, f'hour,N,S,W,E\n0700,1,2,3,"{text}"\n')
    with pytest.raises(DemandError, match=rf"line 2: E='{re.escape(text)}' is not a number"):
        load_volumes(path, ROUTES)


def test_short_row_is_not_a_number(tmp_path):
    path = write(tmp_path, "hour,N,S,W,E\n0700,1,2\n")
    with pytest.raises(DemandError, match="line 2: W='' is not a number"):
        load_volumes(path, ROUTES)


@pytest.mark.parametrize("hour", ["7am", "700", "0730", "2400", "07:00", "", "abcd"])
def test_bad_hour(tmp_path, hour):
    path = write(tmp_path, f"hour,N,S,W,E\n{hour},1,2,3,4\n")
    with pytest.raises(DemandError, match=rf"line 2: hour must look like 0700, got '{re.escape(hour)}'"):
        load_volumes(path, ROUTES)


def test_duplicate_hour(tmp_path):
    path = write(tmp_path, "hour,N,S,W,E\n0700,1,2,3,4\n0800,1,2,3,4\n0700,5,6,7,8\n")
    with pytest.raises(DemandError, match="line 4: hour 0700 appears twice"):
        load_volumes(path, ROUTES)


def test_header_only_table(tmp_path):
    path = write(tmp_path, "# nothing yet\nhour,N,S,W,E\n")
    with pytest.raises(DemandError, match="has no rows"):
        load_volumes(path, ROUTES)


def test_empty_file(tmp_path):
    path = write(tmp_path, "")
    with pytest.raises(DemandError, match=r"lacks column\(s\) \['hour', 'N', 'S', 'W', 'E'\]"):
        load_volumes(path, ROUTES)


# ----------------------------------------------------------------------------------- resolve_demand


def test_train_draws_each_route_uniformly(table):
    s = resolve("train", table, seed=3)
    assert s.name == "train"
    assert len(s.blocks) == 1
    assert s.duration_s == 3600
    block = s.blocks[0]
    assert list(block) == list(ROUTES)
    assert all(135.0 <= v < 2400.0 for v in block.values())
    assert len(set(block.values())) == 4  # each route has its own draw


def test_train_reproducible_and_seed_dependent(table):
    a = resolve("train", table, seed=7).blocks[0]
    b = resolve("train", table, seed=7).blocks[0]
    c = resolve("train", table, seed=8).blocks[0]
    assert dict(a) == dict(b)
    assert dict(a) != dict(c)


def test_train_distribution_covers_range(table):
    rng = np.random.default_rng(0)
    draws = np.array(
        [
            list(resolve_demand("train", table, PAPER_PERIODS, ROUTES, rng, TRAIN_RANGE).blocks[0].values())
            for _ in range(1000)
        ]
    ).ravel()
    assert draws.min() >= 135.0
    assert draws.max() < 2400.0
    # U(135, 2400): mean 1267.5, quartiles 701.25 and 1833.75 (4000 draws; sd of the mean ~10)
    assert draws.mean() == pytest.approx(1267.5, abs=50)
    assert np.quantile(draws, 0.25) == pytest.approx(701.25, abs=60)
    assert np.quantile(draws, 0.75) == pytest.approx(1833.75, abs=60)
    # same generator stream -> successive episodes differ
    assert len(np.unique(draws)) == draws.size


def test_train_uses_the_given_range(table):
    rng = np.random.default_rng(0)
    s = resolve_demand("train", table, PAPER_PERIODS, ROUTES, rng, (500.0, 500.0))
    assert dict(s.blocks[0]) == dict.fromkeys(ROUTES, 500.0)


def test_train_hours_scales_a_drawn_hour_of_the_table(table):
    drawn_hours = set()
    for seed in range(200):
        block = resolve("train-hours", table, seed=seed).blocks[0]
        ratios = {}
        for hour, rates in table.rates.items():
            ratios[hour] = [block[r] / rates[r] for r in ROUTES]
        # Some hour of the table explains the block with every factor in [0.75, 1.25]
        fits = [h for h, k in ratios.items() if all(0.75 <= x <= 1.25 for x in k)]
        assert fits, block
        drawn_hours.update(fits)
    assert drawn_hours == set(table.hours)  # every hour gets drawn
    s = resolve("train-hours", table, seed=5)
    assert s.name == "train-hours" and s.duration_s == 3600
    assert dict(s.blocks[0]) == dict(resolve("train-hours", table, seed=5).blocks[0])
    assert dict(s.blocks[0]) != dict(resolve("train-hours", table, seed=6).blocks[0])


def test_evening_period(table):
    s = resolve("evening", table)
    assert s.name == "evening"
    assert len(s.blocks) == 3
    assert s.duration_s == 10800
    assert [dict(b) for b in s.blocks] == [
        {"N": 137.0, "S": 143.0, "W": 589.0, "E": 598.0},
        {"N": 153.0, "S": 185.0, "W": 766.0, "E": 690.0},
        {"N": 185.0, "S": 225.0, "W": 862.0, "E": 699.0},
    ]


def test_morning_period(table):
    s = resolve("morning", table)
    assert s.duration_s == 7200
    assert [b["W"] for b in s.blocks] == [430.0, 331.0]


def test_single_hour(table):
    s = resolve("1700", table)
    assert s.name == "1700"
    assert s.duration_s == 3600
    assert [dict(b) for b in s.blocks] == [{"N": 185.0, "S": 225.0, "W": 862.0, "E": 699.0}]


def test_unknown_demand_lists_valid_names(table):
    with pytest.raises(DemandError) as info:
        resolve("night", table)
    message = str(info.value)
    assert "unknown demand 'night'" in message
    for name in ("train", "morning", "midday", "evening", "0700", "0800", "1100", "1200", "1500", "1700"):
        assert repr(name) in message


def test_period_naming_missing_hour(table):
    periods = {"late": ("1700", "1800")}
    with pytest.raises(DemandError, match=r"period 'late' names hours \['1800'\] missing"):
        resolve_demand("late", table, periods, ROUTES, np.random.default_rng(0), TRAIN_RANGE)


# --------------------------------------------------------------------------------------- routes_xml

DOUGLAS_ROUTES = (
    Route("N", ("N2C", "C2S")),
    Route("S", ("S2C", "C2N")),
    Route("W", ("W2C", "C2E")),
    Route("E", ("E2C", "C2W")),
)


def flow_rate(flow) -> float:
    match = re.fullmatch(r"exp\(([0-9.]+)\)", flow.get("period"))
    assert match, flow.get("period")
    return float(match.group(1))


def test_routes_xml_evening(table):
    root = ET.fromstring(routes_xml(resolve("evening", table), DOUGLAS_ROUTES))
    assert root.tag == "routes"
    assert [(v.get("id"), v.get("vClass")) for v in root.iter("vType")] == [("car", "passenger")]
    assert {r.get("id"): r.get("edges") for r in root.iter("route")} == {
        "N": "N2C C2S",
        "S": "S2C C2N",
        "W": "W2C C2E",
        "E": "E2C C2W",
    }
    flows = list(root.iter("flow"))
    assert len(flows) == 12
    assert {f.get("id") for f in flows} == {f"{r}.{i}" for r in ROUTES for i in range(3)}
    by_id = {f.get("id"): f for f in flows}
    for i, begin in enumerate((0, 3600, 7200)):
        for r in ROUTES:
            f = by_id[f"{r}.{i}"]
            assert f.get("route") == r
            assert f.get("type") == "car"
            assert int(f.get("begin")) == begin
            assert int(f.get("end")) == begin + 3600
    # 1700 (block 2), W = 862 veh/h -> 862/3600 veh/s
    assert flow_rate(by_id["W.2"]) == pytest.approx(862 / 3600, abs=1e-9)
    assert flow_rate(by_id["N.0"]) == pytest.approx(137 / 3600, abs=1e-9)
    assert flow_rate(by_id["E.1"]) == pytest.approx(690 / 3600, abs=1e-9)


def test_routes_xml_skips_zero_rates():
    schedule = DemandSchedule("x", ({"a": 0.0, "b": 360.0}, {"a": 1800.0, "b": 0.0}))
    routes = (Route("a", ("e1", "e2")), Route("b", ("e3",)))
    root = ET.fromstring(routes_xml(schedule, routes))
    flows = [(f.get("id"), f.get("begin"), flow_rate(f)) for f in root.iter("flow")]
    assert flows == [("b.0", "0", pytest.approx(0.1)), ("a.1", "3600", pytest.approx(0.5))]
    assert [r.get("id") for r in root.iter("route")] == ["a", "b"]


def test_routes_xml_departs_on_the_only_lane_of_one_lane_edges():
    schedule = DemandSchedule("x", ({"a": 100.0, "b": 100.0},))
    routes = (Route("a", ("one", "x")), Route("b", ("two", "y")))
    lanes = {"one": 1, "two": 2, "x": 1, "y": 1}
    depart = {
        f.get("route"): f.get("departLane")
        for f in ET.fromstring(routes_xml(schedule, routes, lanes)).iter("flow")
    }
    assert depart == {"a": "first", "b": "best"}
    unknown = {
        f.get("route"): f.get("departLane") for f in ET.fromstring(routes_xml(schedule, routes)).iter("flow")
    }
    assert unknown == {"a": "best", "b": "best"}


def test_routes_xml_period_text():
    text = routes_xml(DemandSchedule("x", ({"a": 900.0},)), (Route("a", ("e",)),))
    assert 'period="exp(0.250000000)"' in text


def test_routes_xml_escapes_flow_ids():
    text = routes_xml(DemandSchedule("x", ({"a&b": 100.0},)), (Route("a&b", ("e",)),))
    root = ET.fromstring(text)
    assert [f.get("id") for f in root.iter("flow")] == ["a&b.0"]


def test_error_line_numbers_count_comment_lines(tmp_path):
    path = write(tmp_path, "# volumes\n\nhour,N,S,W,E\n0700,1,2,3,oops\n")
    with pytest.raises(DemandError, match="line 4: E='oops' is not a number"):
        load_volumes(path, ["N", "S", "W", "E"])
