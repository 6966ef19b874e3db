"""Pure detector helpers: stuck-vehicle count and DetectorLayout validation (no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from signal_marl.detectors import DetectorLayout, stuck_vehicles
from signal_marl.errors import ConfigurationError


@pytest.mark.parametrize(
    ("previous", "discharged", "queue", "expected"),
    [
        # 5 queued, 2 left: 3 of the old queue remain, and 4 are queued now -> 3 stuck
        ([5], [2], [4], [3]),
        # 5 queued, 1 left, but only 2 queued now -> at most 2 stuck
        ([5], [1], [2], [2]),
        # more discharged than were queued -> nobody stuck, new arrivals do not count
        ([2], [4], [3], [0]),
        # empty before -> nobody stuck
        ([0], [0], [6], [0]),
        # nothing moved and the queue grew -> the whole old queue is stuck
        ([4], [0], [9], [4]),
        # several lanes at once
        ([5, 2, 0, 7], [2, 4, 0, 7], [4, 1, 3, 2], [3, 0, 0, 0]),
    ],
)
def test_stuck_vehicles(previous, discharged, queue, expected):
    result = stuck_vehicles(np.array(previous, float), np.array(discharged, float), np.array(queue, float))
    np.testing.assert_array_equal(result, np.array(expected, float))


def test_stuck_vehicles_never_negative_nor_above_queue():
    rng = np.random.default_rng(1)
    prev, dis, q = (rng.integers(0, 20, size=200).astype(float) for _ in range(3))
    s = stuck_vehicles(prev, dis, q)
    assert np.all(s >= 0)
    assert np.all(s <= q)
    assert np.all(s <= np.maximum(prev - dis, 0))


def test_layout_defaults():
    layout = DetectorLayout()
    assert (layout.advance_m, layout.presence_m, layout.discharge_m) == (137.9, 55.0, 1.0)


@pytest.mark.parametrize("field", ["advance_m", "presence_m", "discharge_m"])
@pytest.mark.parametrize("value", [0, -1.0, float("nan"), "10", None])
def test_layout_rejects_non_positive_or_non_numbers(field, value):
    with pytest.raises(ConfigurationError, match=f"{field} must be a positive distance"):
        DetectorLayout(**{field: value})


@pytest.mark.parametrize("value", [0, -5, float("nan"), "10"])
def test_layout_names_the_queue_zone_field_it_was_given(value):
    with pytest.raises(
        ConfigurationError, match=f"queue_m must be a positive distance in metres, got {value!r}"
    ):
        DetectorLayout(queue_m=value)


def test_layout_takes_numpy_distances():
    assert DetectorLayout(advance_m=np.int64(100), queue_m=np.float32(80.0)).queue_zone_m == 80.0


def test_layout_rejects_presence_beyond_advance():
    with pytest.raises(ConfigurationError, match=r"presence_m \(60\) must not reach beyond advance_m \(50\)"):
        DetectorLayout(advance_m=50, presence_m=60)


def test_layout_accepts_presence_equal_to_advance():
    layout = DetectorLayout(advance_m=80.0, presence_m=80.0, discharge_m=2)
    assert (layout.advance_m, layout.presence_m, layout.discharge_m) == (80.0, 80.0, 2)


def test_layout_rejects_bool():
    with pytest.raises(
        ConfigurationError, match="discharge_m must be a positive distance in metres, got True"
    ):
        DetectorLayout(discharge_m=True)
