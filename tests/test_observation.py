"""Observation space and layout (no SUMO)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from signal_marl.detectors import CELLS, LaneReadings
from signal_marl.errors import ConfigurationError
from signal_marl.observation import (
    build_observation,
    lane_permutation,
    mirror_symmetries,
    observation_layout,
    observation_size,
    observation_space,
)


def readings(
    queue, travel_time, presence=None, in_zone=None, since_arrival=None, oldest_wait=None
) -> LaneReadings:
    n = len(queue)
    zeros = np.zeros(n)
    return LaneReadings(
        queue=np.array(queue, dtype=float),
        travel_time_s=np.array(travel_time, dtype=float),
        discharged=zeros,
        stuck=zeros,
        arrivals=zeros,
        halting_s=zeros,
        time_loss_s=zeros,
        presence=zeros if presence is None else np.array(presence, dtype=float),
        in_zone=zeros if in_zone is None else np.array(in_zone, dtype=float),
        since_arrival_s=zeros if since_arrival is None else np.array(since_arrival, dtype=float),
        oldest_wait_s=zeros if oldest_wait is None else np.array(oldest_wait, dtype=float),
        free_flow_travel_time_s=np.full(n, 10.0),
        duration_s=3,
    )


@pytest.mark.parametrize(("lanes", "phases", "size"), [(4, 2, 11), (2, 2, 7), (12, 3, 28)])
def test_observation_space(lanes, phases, size):
    space = observation_space(lanes, phases)
    assert space.shape == (size,)
    assert space.dtype == np.float32
    assert np.all(space.low == 0.0)
    assert np.all(np.isposinf(space.high))


def test_build_observation_layout():
    r = readings(queue=[3, 0, 7, 1], travel_time=[12.5, 0.0, 30.25, 9.0])
    obs = build_observation(r, phase=1, num_phases=2, elapsed_green_s=17)
    assert obs.dtype == np.float32
    assert obs.shape == (11,)
    expected = [12.5, 0.0, 30.25, 9.0, 3, 0, 7, 1, 0, 1, 17]
    np.testing.assert_array_equal(obs, np.array(expected, dtype=np.float32))


def test_build_observation_three_phases_first_phase():
    r = readings(queue=[2, 5], travel_time=[11.0, 14.0])
    obs = build_observation(r, phase=0, num_phases=3, elapsed_green_s=0)
    np.testing.assert_array_equal(obs, np.array([11, 14, 2, 5, 1, 0, 0, 0], dtype=np.float32))


def test_build_observation_last_phase():
    r = readings(queue=[2, 5], travel_time=[11.0, 14.0])
    obs = build_observation(r, phase=2, num_phases=3, elapsed_green_s=61)
    np.testing.assert_array_equal(obs[4:], np.array([0, 0, 1, 61], dtype=np.float32))


def test_build_observation_does_not_alias_readings():
    r = readings(queue=[2, 5], travel_time=[11.0, 14.0])
    obs = build_observation(r, phase=0, num_phases=2, elapsed_green_s=3)
    obs[0] = 999.0
    assert r.travel_time_s[0] == 11.0


def test_observation_is_in_space():
    r = readings(queue=[3, 0, 7, 1], travel_time=[12.5, 0.0, 30.25, 9.0])
    space = observation_space(4, 2)
    for phase in (0, 1):
        obs = build_observation(r, phase=phase, num_phases=2, elapsed_green_s=42)
        assert space.contains(obs)
    # Contains is not trivially true: wrong size or a negative entry is outside.
    assert not observation_space(4, 3).contains(obs)
    bad = obs.copy()
    bad[0] = -1.0
    assert not space.contains(bad)


def test_extended_observation_layout():
    r = readings(queue=[3, 0], travel_time=[12.5, 0.0], presence=[2, 1], in_zone=[4, 6])
    obs = build_observation(r, phase=0, num_phases=2, elapsed_green_s=5, kind="extended")
    expected = [12.5, 0.0, 3, 0, 1, 0, 5, 2, 1, 4, 6]
    np.testing.assert_array_equal(obs, np.array(expected, dtype=np.float32))
    assert observation_space(2, 2, "extended").contains(obs)
    assert observation_space(4, 2, "extended").shape == (19,)


def test_timed_observation_layout():
    r = readings(queue=[3, 0], travel_time=[12.5, 0.0], presence=[2, 1], in_zone=[4, 6],
                 since_arrival=[1, 60], oldest_wait=[31, 0])  # fmt: skip
    obs = build_observation(r, phase=1, num_phases=2, elapsed_green_s=0, kind="timed")
    expected = [12.5, 0.0, 3, 0, 0, 1, 0, 2, 1, 4, 6, 1, 60, 31, 0]
    np.testing.assert_array_equal(obs, np.array(expected, dtype=np.float32))
    assert observation_space(2, 2, "timed").contains(obs)
    assert observation_space(4, 2, "timed").shape == (27,)


def test_radar_observation_layout():
    r = readings(queue=[3, 0], travel_time=[12.5, 0.0], presence=[2, 1], in_zone=[4, 6])
    cells = np.arange(12, dtype=float).reshape(2, 6)  # lane by lane, the stop bar's zone first
    obs = build_observation(replace(r, cells=cells), phase=0, num_phases=2, elapsed_green_s=5, kind="radar")
    expected = [12.5, 0.0, 3, 0, 1, 0, 5, 2, 1, 4, 6, *range(12)]
    np.testing.assert_array_equal(obs, np.array(expected, dtype=np.float32))
    assert observation_space(2, 2, "radar").contains(obs)
    assert observation_space(4, 2, "radar").shape == (19 + 4 * CELLS,)


def test_unknown_observation_kind():
    r = readings(queue=[3, 0], travel_time=[12.5, 0.0])
    with pytest.raises(ConfigurationError, match="observation must be one of"):
        build_observation(r, phase=0, num_phases=2, elapsed_green_s=5, kind="full")
    with pytest.raises(ConfigurationError, match="observation must be one of"):
        observation_space(2, 2, "full")


@pytest.mark.parametrize("kind", ["paper", "extended", "timed", "radar"])
def test_a_lane_permutation_is_the_observation_of_the_permuted_readings(kind):
    rng = np.random.default_rng(0)
    r = readings(*(rng.integers(0, 20, 4) for _ in range(6)))
    r = replace(r, cells=rng.integers(0, 5, (4, CELLS)).astype(float))
    order = [1, 2, 0, 3]  # lane i reads what lane order[i] read (a 3-cycle: not its own inverse)

    def permuted(values):
        return None if values is None else np.asarray(values)[order]

    fields = ("queue", "travel_time_s", "presence", "in_zone", "since_arrival_s", "oldest_wait_s", "cells")
    swapped = replace(r, **{name: permuted(getattr(r, name)) for name in fields})
    obs = build_observation(r, phase=1, num_phases=2, elapsed_green_s=7, kind=kind)
    expected = build_observation(swapped, phase=1, num_phases=2, elapsed_green_s=7, kind=kind)
    np.testing.assert_array_equal(obs[lane_permutation(order, 2, kind)], expected)
    hand = replace(readings([1, 2, 3, 4], [10, 20, 30, 40]), cells=np.zeros((4, CELLS)))
    by_hand = build_observation(hand, phase=1, num_phases=2, elapsed_green_s=7, kind=kind)
    assert by_hand[lane_permutation(order, 2, kind)][:8].tolist() == [20, 30, 10, 40, 2, 3, 1, 4]
    with pytest.raises(
        ConfigurationError, match=r"order must be a permutation of range\(4\), got \[0, 0, 1, 2\]"
    ):
        lane_permutation([0, 0, 1, 2], 2, kind)


def test_the_mirror_images_of_a_two_phase_junction():
    # the reference junction's lanes E, S, W, N; phase 0 serves E and W, phase 1 S and N
    images = mirror_symmetries([(0, 2), (1, 3)], 4, "extended")
    lanes = [[image[k] for k in range(4)] for image in images]  # where each lane's travel time comes from
    assert lanes == [[0, 1, 2, 3], [0, 3, 2, 1], [2, 1, 0, 3], [2, 3, 0, 1]]
    assert all(image[8:11] == [8, 9, 10] for image in images)  # phase and elapsed green stay
    assert images[3][11:] == [13, 14, 11, 12, 17, 18, 15, 16]  # presence, then vehicles in the zone
    with pytest.raises(ConfigurationError, match=r"every phase to serve two lanes.*\[\[0, 1, 2\], \[3\]\]"):
        mirror_symmetries([(0, 1, 2), (3,)], 4)
    with pytest.raises(ConfigurationError, match="every lane to be served by one phase"):
        mirror_symmetries([(0, 2), (0, 2)], 4)


def test_the_layout_names_every_entry_once_with_its_unit_lanes_and_phases():
    layout = observation_layout(["a_0", "b_0", "b_1"], ["0", "2", "4"], "radar")
    assert [(e.name, e.unit, e.start, e.stop) for e in layout] == [
        ("travel_time_s", "s", 0, 3), ("queue", "veh", 3, 6), ("phase", "one-hot", 6, 9),
        ("elapsed_green_s", "s", 9, 10), ("presence", "veh", 10, 13), ("in_zone", "veh", 13, 16),
        ("cells", "veh", 16, 34),
    ]  # fmt: skip
    assert layout[6].width == 6 and layout[6].lanes == ("a_0", "b_0", "b_1")
    assert layout[2].phases == ("0", "2", "4") and layout[2].lanes == ()
    assert layout[-1].stop == observation_size(3, 3, "radar")
