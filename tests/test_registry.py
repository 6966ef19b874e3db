"""The scenario registry (no SUMO)."""

from __future__ import annotations

import dataclasses
import shutil

import pytest

import signal_marl
from signal_marl import registry
from signal_marl.demand import load_volumes
from signal_marl.errors import ConfigurationError, UnknownScenarioError
from signal_marl.network import networks_root
from signal_marl.scenarios import DOUGLAS_70TH


@pytest.fixture
def clean_registry():
    saved = dict(registry._REGISTRY)
    yield
    registry._REGISTRY.clear()
    registry._REGISTRY.update(saved)


def test_builtin_ids():
    ids = signal_marl.registered_ids()
    assert "douglas-70th-v0" in ids
    assert "arterial-3-v0" in ids
    assert "grid-3x3-v0" in ids
    assert ids == sorted(ids)


def test_spec_returns_scenario():
    s = signal_marl.spec("douglas-70th-v0")
    assert s.id == "douglas-70th-v0"
    assert [p.tls_id for p in s.plans] == ["C"]
    assert [p.tls_id for p in signal_marl.spec("arterial-3-v0").plans] == ["J1", "J2", "J3"]
    assert sorted(p.tls_id for p in signal_marl.spec("grid-3x3-v0").plans) == [
        "A1", "A2", "A3", "B1", "B2", "B3", "C1", "C2", "C3",
    ]  # fmt: skip


def test_unknown_id_suggests_closest():
    with pytest.raises(UnknownScenarioError) as info:
        signal_marl.spec("douglas-70th-v1")
    message = str(info.value)
    assert "no scenario 'douglas-70th-v1' is registered" in message
    assert "Did you mean 'douglas-70th-v0'?" in message
    assert isinstance(info.value, KeyError)
    assert not message.startswith('"')  # not KeyError's quoted repr


def test_a_far_off_id_gets_no_guess():
    with pytest.raises(UnknownScenarioError) as info:
        signal_marl.spec("nope")
    assert "Did you mean" not in str(info.value) and "Registered: ['arterial-3-v0'" in str(info.value)
    with pytest.raises(UnknownScenarioError, match="Did you mean 'grid-3x3-v0'"):
        signal_marl.spec("grid")


def test_unknown_id_arterial_suggestion():
    with pytest.raises(UnknownScenarioError, match="Did you mean 'arterial-3-v0'"):
        signal_marl.spec("arterial-v0")


@pytest.mark.parametrize(
    "bad",
    ["Douglas-70th-v0", "douglas-70th", "douglas-70th-v", "douglas_70th-v0", "-douglas-v0", "douglas v0", ""],
)
def test_scenario_id_validation(bad):
    with pytest.raises(ConfigurationError, match="scenario id"):
        dataclasses.replace(DOUGLAS_70TH, id=bad)


@pytest.mark.parametrize("good", ["a-v0", "douglas-70th-v12", "x1-y2-v3"])
def test_scenario_id_accepted(good):
    assert dataclasses.replace(DOUGLAS_70TH, id=good).id == good


def test_scenario_id_rejects_trailing_newline():
    with pytest.raises(
        ConfigurationError, match=r"scenario id 'douglas-70th-v0\\n' must be lower-case words"
    ):
        dataclasses.replace(DOUGLAS_70TH, id="douglas-70th-v0\n")


def test_scenario_needs_distinct_plans():
    with pytest.raises(ConfigurationError, match="needs distinct signal plans"):
        dataclasses.replace(DOUGLAS_70TH, id="empty-v0", plans=())
    plan = DOUGLAS_70TH.plans[0]
    with pytest.raises(ConfigurationError, match=r"needs distinct signal plans, got \['C', 'C'\]"):
        dataclasses.replace(DOUGLAS_70TH, id="twice-v0", plans=(plan, plan))


@pytest.mark.parametrize("bad", [(-1.0, 10.0), (100.0, 50.0)])
def test_scenario_train_range(bad):
    with pytest.raises(ConfigurationError, match="train_range_veh_h"):
        dataclasses.replace(DOUGLAS_70TH, id="range-v0", train_range_veh_h=bad)


def test_register_and_duplicate(clean_registry):
    extra = dataclasses.replace(DOUGLAS_70TH, id="douglas-70th-v9", description="test copy")
    signal_marl.register(extra)
    assert signal_marl.spec("douglas-70th-v9") is extra
    with pytest.raises(ConfigurationError, match="'douglas-70th-v9' is already registered"):
        signal_marl.register(dataclasses.replace(extra, description="another"))
    assert signal_marl.spec("douglas-70th-v9").description == "test copy"


def test_builtin_duplicate_rejected(clean_registry):
    with pytest.raises(ConfigurationError, match="'douglas-70th-v0' is already registered"):
        signal_marl.register(dataclasses.replace(DOUGLAS_70TH, description="impostor"))
    assert signal_marl.spec("douglas-70th-v0") is DOUGLAS_70TH


def test_pprint_registry(capsys):
    signal_marl.pprint_registry()
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert any(line.startswith("douglas-70th-v0 ") for line in lines)
    assert any(line.startswith("arterial-3-v0 ") for line in lines)
    assert "signals: J1, J2, J3; periods: morning, midday, evening" in out
    assert "signals: C; periods: morning, midday, evening" in out
    assert DOUGLAS_70TH.description in out


def test_every_grid_signal_is_offered_the_reference_intersections_demand():
    grid, reference = signal_marl.spec("grid-3x3-v0"), signal_marl.spec("douglas-70th-v0")
    offered, wanted = (
        load_volumes(networks_root() / s.network / s.volumes, [r.name for r in s.routes]).rates
        for s in (grid, reference)
    )
    assert list(offered) == list(wanted)
    for plan in grid.plans:
        for phase in plan.phases:
            for into, out_of in phase.green:
                (route,) = [r for r in grid.routes if into in r.edges]  # through-only: one route per approach
                assert route.edges[route.edges.index(into) + 1] == out_of
                direction = route.name[0]  # W1 enters from the west, NA from the north, ...
                assert phase.group == ("WE" if direction in "WE" else "NS")
                assert all(offered[h][route.name] == wanted[h][direction] for h in wanted), into
    assert [len(r.edges) for r in grid.routes] == [4] * 12  # each crosses three signals


def test_a_volume_table_of_one_hour_gets_a_period_of_its_own(tmp_path, make_env):
    """The paper's periods need hours the table lacks: the scenario runs its table's hours instead."""
    source = networks_root() / "douglas_70th"
    for name in ("douglas_70th.nod.xml", "douglas_70th.edg.xml", "douglas_70th.con.xml"):
        shutil.copy(source / name, tmp_path / name)
    (tmp_path / "volumes.csv").write_text("hour,N,S,W,E\n0800,133,104,331,412\n")
    reference = signal_marl.spec("douglas-70th-v0")
    scenario = dataclasses.replace(reference, id="one-hour-v0", network=str(tmp_path), training_sources=None)
    assert dict(scenario.periods) == {"day": ("0800",)}
    assert dict(reference.periods) == {"morning": ("0700", "0800"), "midday": ("1100", "1200"),
                                       "evening": ("1500", "1600", "1700")}  # fmt: skip
    env = make_env(scenario, demand="day")
    env.reset(seed=0)
    assert env.duration_s == 3600
