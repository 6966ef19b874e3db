"""Grids and corridors of any size: generated as the built-in ones are, refused beyond 20, safe."""

from __future__ import annotations

import random
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import signal_marl
from signal_marl import grids
from signal_marl.network import networks_root
from signal_marl.scenarios import ARTERIAL_3, GRID_3X3
from tests.test_safety import check_every_rule, record_signal_states


@pytest.fixture
def forget_generated():
    """Unregister the generated scenarios a test asked for, so other tests see the built-in registry."""
    before = set(signal_marl.registered_ids())
    yield
    for scenario_id in set(signal_marl.registered_ids()) - before:
        signal_marl.unregister(scenario_id)


def _elements(text: str) -> set[tuple]:
    return {tuple(sorted(e.attrib.items())) for e in ET.fromstring(text.split("?>", 1)[1])}


def _table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines() if not line.startswith("#")]


def test_the_generated_3x3_grid_is_the_built_in_one_byte_for_byte():
    folder = networks_root() / "grid_3x3"
    for name, text in grids.grid_sources(3, 3, 500, 200).items():
        assert text == (folder / name).read_text(), name
    training = grids.grid_sources(3, 3, 180, 100)["grid_3x3.nod.xml"]
    assert _elements(training) == _elements((folder / "grid_3x3_training.nod.xml").read_text())
    assert _table_rows(grids.grid_volumes_csv(3, 3)) == _table_rows((folder / "volumes.csv").read_text())
    assert grids.grid_plans_and_routes(3, 3) == (GRID_3X3.plans, GRID_3X3.routes)


def test_the_generated_3_signal_corridor_is_the_built_in_one():
    folder = networks_root() / "arterial_3"
    for name, text in grids.corridor_sources(3).items():
        assert _elements(text) == _elements((folder / name).read_text()), name
    assert _table_rows(grids.corridor_volumes_csv(3)) == _table_rows((folder / "volumes.csv").read_text())
    assert grids.corridor_plans_and_routes(3) == (ARTERIAL_3.plans, ARTERIAL_3.routes)


def test_cross_streets_share_the_side_street_volumes_in_whole_vehicles():
    assert grids._split(104, 3) == [35, 35, 34]
    assert grids._split(178, 3) == [59, 59, 60]
    assert grids._split(195, 1) == [195]
    rows = _table_rows(grids.corridor_volumes_csv(2))
    assert rows[0] == "hour,W,E,N1,S1,N2,S2"
    assert rows[1] == "0700,430,566,98,89,97,89"  # N 195 = 98 + 97, S 178 = 89 + 89


def test_grid_ids_name_rows_then_columns_and_skip_the_compass_letters(forget_generated):
    scenario = signal_marl.spec("grid-2x6-v0")
    assert [plan.tls_id for plan in scenario.plans] == [f"{c}{r}" for c in "ABCDFG" for r in "12"]
    assert {route.name for route in scenario.routes} == {"W1", "E1", "W2", "E2"} | {
        f"{end}{c}" for c in "ABCDFG" for end in "NS"
    }
    assert signal_marl.spec("grid-2x6-v0") is scenario  # built once, then registered
    assert len(grids.GRID_COLUMNS) == grids.MAX_SIDE and not set("ENSW") & set(grids.GRID_COLUMNS)


@pytest.mark.parametrize(
    ("scenario_id", "message"),
    [
        ("grid-21x2-v0", "a grid side must have 1 to 20 signals, got 21"),
        ("arterial-21-v0", "a corridor must have 1 to 20 signals, got 21"),
        ("grid-0x3-v0", "no scenario 'grid-0x3-v0' is registered"),
        ("grid-03x3-v0", "Did you mean .grid-3x3-v0."),
    ],
)
def test_sizes_beyond_the_family_are_refused(scenario_id, message):
    with pytest.raises(signal_marl.UnknownScenarioError, match=message):
        signal_marl.spec(scenario_id)


def test_a_corrupted_generated_source_is_rewritten(forget_generated, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = Path(signal_marl.spec("arterial-2-v0").network)
    nodes = folder / "arterial_2.nod.xml"
    good = nodes.read_text()
    nodes.write_text(good[:40])
    signal_marl.unregister("arterial-2-v0")
    with pytest.warns(UserWarning, match="arterial_2.nod.xml does not hold the source generated for it"):
        assert Path(signal_marl.spec("arterial-2-v0").network) == folder
    assert nodes.read_text() == good


@pytest.mark.sumo
@pytest.mark.parametrize("scenario_id", ["grid-2x3-v0", "arterial-4-v0", "grid-1x1-v0"])
def test_generated_networks_run_safely_under_random_actions(scenario_id, forget_generated):
    env = signal_marl.parallel_env(scenario_id, demand="1700", duration_s=400)
    rng = random.Random(0)
    try:
        states = record_signal_states(env)
        env.reset(seed=3)
        while env.agents:
            env.step({agent: rng.randint(0, 1) for agent in env.agents})
        check_every_rule(env, states)
        assert env.time_s == 400
        assert len(env.possible_agents) == len(signal_marl.spec(scenario_id).plans)
    finally:
        env.close()
