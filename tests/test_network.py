"""Network build: the cache, concurrent builders, bad sources and corrupted cached files."""

from __future__ import annotations

import multiprocessing
import re
import shutil
import warnings

import numpy as np
import pytest

import signal_marl
from signal_marl import NetworkBuildError
from signal_marl.cache import cached_problem
from signal_marl.network import build_network, networks_root, read_topology
from tests.conftest import run_episode

SOURCES = ["douglas_70th.nod.xml", "douglas_70th.edg.xml", "douglas_70th.con.xml"]


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def sources(tmp_path):
    folder = tmp_path / "douglas_70th"
    shutil.copytree(networks_root() / "douglas_70th", folder)
    return folder


def test_build_is_cached_by_content(private_cache, sources):
    net = build_network(sources, SOURCES)
    assert net.is_relative_to(private_cache)
    stamp = net.stat().st_mtime_ns
    assert build_network(sources, SOURCES) == net
    assert net.stat().st_mtime_ns == stamp  # not rebuilt
    edges = sources / "douglas_70th.edg.xml"
    edges.write_text(edges.read_text().replace('speed="15.65"', 'speed="13.89"', 1))
    rebuilt = build_network(sources, SOURCES)
    assert rebuilt != net and rebuilt.is_file()


def test_topology_of_the_reference_intersection(private_cache, sources):
    (topology,) = read_topology(build_network(sources, SOURCES)).values()
    assert topology.tls_id == "C"
    assert sorted((link.in_edge, link.out_edge) for link in topology.links) == [
        ("E2C", "C2W"), ("N2C", "C2S"), ("S2C", "C2N"), ("W2C", "C2E"),
    ]  # fmt: skip
    by_edge = {link.in_edge: link.index for link in topology.links}
    ns, we = {by_edge["N2C"], by_edge["S2C"]}, {by_edge["W2C"], by_edge["E2C"]}
    expected = {tuple(sorted((a, b))) for a in ns for b in we}
    assert set(topology.conflicts) == expected
    approaches = {link.in_lane for link in topology.links}
    assert all(topology.lane_length_m[lane] > 700 for lane in approaches)
    assert all(
        200 < topology.lane_length_m[lane] < 250 for lane in topology.lane_length_m if lane not in approaches
    )
    assert set(topology.lane_speed_m_s.values()) == {15.65}


def _build(args):
    folder, names = args
    return str(build_network(folder, names))


def test_concurrent_builds_agree_and_leave_one_valid_file(private_cache, sources):
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        paths = pool.map(_build, [(sources, SOURCES)] * 4)
    assert len(set(paths)) == 1
    text = open(paths[0]).read()
    assert text.rstrip().endswith("</net>")
    leftovers = [p.name for p in (private_cache / "networks").rglob("*tmp*")]
    assert leftovers == []


def test_missing_source_names_the_file(private_cache, sources):
    (sources / "douglas_70th.con.xml").unlink()
    with pytest.raises(NetworkBuildError, match=r"douglas_70th\.con\.xml does not exist"):
        build_network(sources, SOURCES)


def test_malformed_source_gives_the_file_and_netconvert_message(private_cache, sources):
    edges = sources / "douglas_70th.edg.xml"
    edges.write_text(edges.read_text().replace("</edges>", "<edge id="))
    with pytest.raises(NetworkBuildError) as info:
        build_network(sources, SOURCES)
    message = str(info.value)
    assert "douglas_70th.edg.xml" in message
    assert "Error" in message  # netconvert's own words follow
    assert not list((private_cache / "networks").rglob("*.net.xml"))


def test_unknown_source_kind(private_cache, sources):
    with pytest.raises(NetworkBuildError, match="unknown kind"):
        build_network(sources, [*SOURCES, "volumes.csv"])


def test_topology_of_the_grid():
    grid = signal_marl.spec("grid-3x3-v0")
    topologies = read_topology(build_network(networks_root() / grid.network, grid.sources))
    assert sorted(topologies) == sorted(f"{c}{r}" for c in "ABC" for r in "123")
    center = topologies["B2"]
    assert sorted((link.in_edge, link.out_edge) for link in center.links) == [
        ("A2toB2", "B2toC2"), ("B1toB2", "B2toB3"), ("B3toB2", "B2toB1"), ("C2toB2", "B2toA2"),
    ]  # fmt: skip
    corner = topologies["A1"]
    assert sorted((link.in_edge, link.out_edge) for link in corner.links) == [
        ("A2toA1", "A1toNA"), ("B1toA1", "A1toW1"), ("NAtoA1", "A1toA2"), ("W1toA1", "A1toB1"),
    ]  # fmt: skip
    for tls_id, topology in topologies.items():
        assert len(topology.conflicts) == 4, tls_id  # each of 2 west-east links with each of 2 north-south
        inside = [lane for lane in topology.in_lanes if lane[0] not in "NSWE"]  # from a neighbouring signal
        assert all(280 < topology.lane_length_m[lane] < 300 for lane in inside), tls_id
        entries = set(topology.in_lanes) - set(inside)
        assert all(topology.lane_length_m[lane] > 480 for lane in entries), tls_id


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _trajectory(make_env):
    env = make_env("douglas-70th-v0", demand="1700")
    steps = run_episode(env, lambda obs, infos: {"C": 1}, seed=3, max_steps=15)
    env.close()
    return env.net_file, env.detector_file, steps


def _same(a, b):
    assert len(a) == len(b)
    for (obs_a, rewards_a, _), (obs_b, rewards_b, _) in zip(a, b, strict=True):
        assert rewards_a == rewards_b
        np.testing.assert_array_equal(obs_a["C"], obs_b["C"])


def test_a_truncated_cached_network_is_rebuilt_with_a_warning(private_cache, make_env):
    net, _, clean = _trajectory(make_env)
    assert net.is_relative_to(private_cache)
    _truncate(net)
    with pytest.warns(UserWarning, match=rf"cached file {re.escape(str(net))} does not match its recorded"):
        again, _, rebuilt = _trajectory(make_env)
    assert again == net and net.read_text().rstrip().endswith("</net>")
    _same(clean, rebuilt)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # whole again: trusted without a word
        assert build_network(networks_root() / "douglas_70th", SOURCES) == net


def test_a_cached_network_from_before_digests_is_rebuilt_quietly(private_cache, sources):
    net = build_network(sources, SOURCES)
    net.with_name("net.net.xml.sha256").unlink()
    _truncate(net)
    assert cached_problem(net) == "has no recorded digest"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert build_network(sources, SOURCES) == net
    assert cached_problem(net) is None and net.read_text().rstrip().endswith("</net>")


def test_concurrent_builders_rebuild_a_corrupted_network_and_agree(private_cache, sources):
    net = build_network(sources, SOURCES)
    _truncate(net)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        paths = pool.map(_build, [(sources, SOURCES)] * 4)
    assert set(paths) == {str(net)}
    assert cached_problem(net) is None and net.read_text().rstrip().endswith("</net>")
    assert [p.name for p in (private_cache / "networks").rglob("*tmp*")] == []


def test_a_truncated_detector_file_is_rewritten_with_a_warning(private_cache, make_env):
    _, detectors, clean = _trajectory(make_env)
    whole = detectors.read_bytes()
    _truncate(detectors)
    expected = rf"cached file {re.escape(str(detectors))} does not hold the content its name records"
    with pytest.warns(UserWarning, match=expected):
        _, again, rewritten = _trajectory(make_env)
    assert again == detectors and detectors.read_bytes() == whole
    _same(clean, rewritten)
