"""Scenarios from SUMO files a user brings: each bad input named in the issue is refused, with what is
wrong and where, before any episode starts; a .sumocfg's window, options and seed."""

from __future__ import annotations

import re
import shutil
import sys
import warnings

import numpy as np
import pytest

import signal_marl
from signal_marl.errors import ConfigurationError, SimulationError
from signal_marl.sumo_files import edge_volumes_veh_h
from tests.sumo_networks import networks_folder, sumocfg

SINGLE = "single-intersection/single-intersection"


@pytest.fixture
def single(tmp_path):
    """A copy of sumo-rl's single intersection (one signal ``t``: phases GGrr and rrGG) to edit."""
    for suffix in (".net.xml", ".rou.xml"):
        shutil.copy(networks_folder() / f"{SINGLE}{suffix}", tmp_path / f"single{suffix}")
    return tmp_path


def write_config(folder, *, net="single.net.xml", routes="single.rou.xml", extra="", end=900):
    path = folder / "single.sumocfg"
    path.write_text(
        f'<configuration><input><net-file value="{net}"/><route-files value="{routes}"/></input>'
        f'<time><begin value="0"/><end value="{end}"/>{extra}</time></configuration>'
    )
    return path


def edit(path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


def test_a_sumocfg_runs_its_own_window_and_duration_s_shortens_it(single, make_env):
    config = write_config(single, end=900)
    env = make_env(config)
    env.reset(seed=0)
    assert env.possible_agents == ["t"] and env.duration_s == 900
    assert signal_marl.spec(config).periods.keys() == {"routes"}
    env.close()
    short = make_env(config, duration_s=120)
    short.reset(seed=0)
    while short.agents:
        short.step({"t": 0})
    assert short.time_s == 120


def test_the_plan_is_the_programs_green_phases(single):
    scenario = signal_marl.Scenario.from_sumo(write_config(single))
    [plan] = scenario.plans
    assert [(p.name, p.state) for p in plan.phases] == [("0", "GGrr"), ("2", "rrGG")]


def test_a_net_without_traffic_lights(single):
    edit(single / "single.net.xml", 'type="traffic_light"', 'type="priority"')
    text = (single / "single.net.xml").read_text()
    start, end = text.index("<tlLogic"), text.index("</tlLogic>") + len("</tlLogic>")
    (single / "single.net.xml").write_text(text[:start] + text[end:])
    with pytest.raises(ConfigurationError, match="has no traffic light"):
        signal_marl.Scenario.from_sumo(write_config(single))


def test_a_program_with_one_green_phase(single):
    edit(single / "single.net.xml", 'state="rrGG"', 'state="GGrr"')
    with pytest.raises(ConfigurationError, match="signal 't': its program has 1 green phase"):
        signal_marl.Scenario.from_sumo(write_config(single))


def test_route_edges_not_in_the_net(single):
    edit(single / "single.rou.xml", 'edges="n_t t_s"', 'edges="n_t nowhere"')
    with pytest.raises(ConfigurationError, match="nowhere"):
        signal_marl.Scenario.from_sumo(write_config(single))


def test_a_step_length_other_than_one_second(single):
    with pytest.raises(ConfigurationError, match="step-length"):
        signal_marl.Scenario.from_sumo(write_config(single, extra='<step-length value="0.5"/>'))


def test_a_seed_in_the_sumocfg_gives_way_to_the_envs_with_a_warning(single):
    with pytest.warns(UserWarning, match="seed"):
        signal_marl.Scenario.from_sumo(write_config(single, extra='<seed value="42"/>'))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        signal_marl.Scenario.from_sumo(write_config(single))


def test_conflicting_protected_greens_in_the_program(single):
    edit(single / "single.net.xml", 'state="GGrr"', 'state="GGGr"')
    with pytest.raises(ConfigurationError, match="signal 't' gives protected green \\(G\\) to conflicting"):
        signal_marl.parallel_env(write_config(single))


def test_owned_sumo_options_are_refused(single):
    with pytest.raises(ConfigurationError, match="'seed' is set by the environment"):
        signal_marl.Scenario.from_sumo(write_config(single), sumo_options={"seed": 3})
    scenario = signal_marl.Scenario.from_sumo(write_config(single), sumo_options={"time-to-teleport": 60})
    assert scenario.files.sumo_args() == ["--time-to-teleport", "60"]


def test_a_lane_shorter_than_every_detector(single):
    text = (single / "single.net.xml").read_text()
    assert 'id="n_t_0" index="0" speed="13.90" length="148.55"' in text
    for lane in ("n_t_0", "n_t_1"):
        start = text.index(f'id="{lane}"')
        length_at = text.index('length="', start) + len('length="')
        text = text[:length_at] + "5.00" + text[text.index('"', length_at) :]
    (single / "single.net.xml").write_text(text)
    with pytest.raises(ConfigurationError, match=r"signal t: incoming lane n_t_0 is 5\.0 m long"):
        signal_marl.parallel_env(write_config(single))


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_a_broken_additional_file_fails_with_sumos_own_words(single, make_env, backend):
    first = make_env(write_config(single), backend=backend)
    first.reset(seed=0)  # after a first libsumo run, SUMO writes no --error-log
    first.close()
    broken = single / "broken.add.xml"
    loop = '<inductionLoop id="x" lane="n_t_0" pos="1" period="1" file="NUL"/>'
    broken.write_text(f"<additional>\n    {loop}\n<addi")  # cut short
    scenario = signal_marl.Scenario.from_sumo(write_config(single), additional_files=[broken])
    env = make_env(scenario, backend=backend)
    with pytest.raises(SimulationError) as failure:
        env.reset(seed=0)
    message = str(failure.value)  # libsumo fails at start, traci at its first step
    assert re.match(r"SUMO failed (to start|at t=0 s): Error: unexpected end of input\n", message)
    assert f"In file '{broken}'" in message and "At line/column 4/6" in message
    env.close()
    make_env(write_config(single), backend=backend).reset(seed=0)  # and the next start works


def test_a_net_file_that_is_not_whole_xml_is_refused_by_name(single):
    net = single / "single.net.xml"
    whole = net.read_bytes()
    net.write_bytes(whole[: len(whole) // 2])
    expected = rf"network {re.escape(str(net))} is not valid XML \(.* at line \d+, column \d+\)"
    with pytest.raises(ConfigurationError, match=expected):
        signal_marl.Scenario.from_sumo(write_config(single))


def test_register_replace_and_unregister(single):
    scenario = signal_marl.Scenario.from_sumo(write_config(single), id="test-single-v0")
    signal_marl.register(scenario)
    try:
        with pytest.raises(ConfigurationError, match="already registered"):
            signal_marl.register(scenario)
        signal_marl.register(scenario, replace=True)
        assert signal_marl.spec("test-single-v0") is scenario
    finally:
        signal_marl.unregister("test-single-v0")
    with pytest.raises(signal_marl.errors.UnknownScenarioError):
        signal_marl.spec("test-single-v0")


def test_lane_volumes_share_each_movement_among_the_lanes_serving_it(single, make_env):
    # flows of probability 0.2 (north -> south) and 0.5 (west -> east) per second, two lanes each
    env = make_env(write_config(single, end=3600))
    env.reset(seed=0)
    assert env.sensor_lanes["t"] == ["n_t_0", "n_t_1", "w_t_0", "w_t_1"]
    assert env.lane_volumes_veh_h()["t"].tolist() == [[360.0, 360.0, 900.0, 900.0]]


def test_trips_without_routes_count_on_their_fastest_routes_movement_by_movement(make_env):
    """RESCO's cologne1 demand is trips (from and to edges only): routed, each lane carries the
    movements it serves, and an edge's lanes together carry every trip that crosses it."""
    env = make_env(sumocfg("cologne1"))
    env.reset(seed=0)
    [agent] = env.possible_agents
    volumes = env.lane_volumes_veh_h()[agent][0]
    lanes = env.sensor_lanes[agent]
    files = env.scenario.files
    counts = edge_volumes_veh_h(files.route_files, files.begin_s, files.end_s, env._trip_route)[0]
    unrouted = edge_volumes_veh_h(files.route_files, files.begin_s, files.end_s)[0]
    for edge in dict.fromkeys(lane.rsplit("_", 1)[0] for lane in lanes):
        on_edge = [v for lane, v in zip(lanes, volumes, strict=True) if lane.startswith(f"{edge}_")]
        assert np.isclose(sum(on_edge), counts[edge])
        assert counts[edge] >= unrouted.get(edge, 0.0)  # routed trips cross edges besides their ends
    assert len(set(np.round(volumes))) == len(volumes)  # no two lanes alike: movements differ


def test_the_cli_runs_a_sumocfg_and_a_scenario_registered_by_an_imported_module(single, monkeypatch, capsys):
    from signal_marl.cli import main

    config = write_config(single, end=300)
    assert main(["run", "--scenario", str(config), "--controller", "actuated"]) == 0
    assert "demand=routes" in capsys.readouterr().out
    (single / "my_junction.py").write_text(
        "import signal_marl\n"
        f"scenario = signal_marl.Scenario.from_sumo({str(config)!r}, id='my-junction-v0')\n"
        "signal_marl.register(scenario, replace=True)\n"
    )
    monkeypatch.chdir(single)  # --import finds a module in the current folder, as python -m does
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.delitem(sys.modules, "my_junction", raising=False)
    try:
        assert main(["--import", "my_junction", "run", "--scenario", "my-junction-v0"]) == 0
        assert "my-junction-v0  demand=routes  controller=max-pressure" in capsys.readouterr().out
    finally:
        signal_marl.unregister("my-junction-v0")
    assert main(["--import", "no_such_module", "run"]) == 2
    assert "cannot import 'no_such_module' to register its scenarios" in capsys.readouterr().err
    assert main(["run", "--scenario", "my-junction-v0"]) == 2
    assert "signal-marl --import MODULE" in capsys.readouterr().err


def test_all_baselines_leave_out_coordinated_on_a_networks_own_programs_and_say_why(single):
    from signal_marl.controllers import BASELINES
    from signal_marl.evaluation import resolve_controllers

    config = write_config(single)
    with pytest.warns(UserWarning, match="'all' leaves out coordinated: coordinated control needs"):
        resolved = resolve_controllers("all", scenario=str(config))
    assert [c.name for c in resolved] == [name for name in BASELINES if name != "coordinated"]
    with pytest.raises(ConfigurationError, match="direction group"):
        resolve_controllers("coordinated", scenario=str(config))
    assert [c.name for c in resolve_controllers("all", scenario="douglas-70th-turns-v0")] == list(BASELINES)


def test_the_recipe_trains_a_scenario_of_sumo_files_on_its_own_routes(single):
    from signal_marl import training

    config = training.make_config("default", scenario=str(write_config(single)), action="phase")
    assert training.training_demand(config) == "routes"
    assert training.training_demand(training.make_config("default")) == "train-hours"
    env = training.env_factory(config)()
    try:
        assert env.core.action_space("t").n == 2  # the single intersection's two green phases
        assert env.core.config.demand == "routes"
    finally:
        env.close()
