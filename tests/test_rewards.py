"""Reward functions and the reward registry, against hand-computed values (no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from signal_marl import rewards
from signal_marl.detectors import LaneReadings
from signal_marl.errors import ConfigurationError
from signal_marl.rewards import (
    TERM_KEYS,
    PaperWeights,
    RewardInputs,
    get_reward,
    paper_reward,
    pressure_reward,
    queue_reward,
    register_reward,
    reward_names,
    reward_terms,
    wait_change_reward,
)


def readings(
    queue,
    travel_time,
    discharged,
    stuck,
    free_flow,
    halting=None,
    duration=3,
    arrivals=None,
    time_loss=None,
) -> LaneReadings:
    n = len(queue)
    return LaneReadings(
        queue=np.array(queue, dtype=float),
        travel_time_s=np.array(travel_time, dtype=float),
        discharged=np.array(discharged, dtype=float),
        stuck=np.array(stuck, dtype=float),
        arrivals=np.array(arrivals if arrivals is not None else [0] * n, dtype=float),
        halting_s=np.array(halting if halting is not None else [0] * n, dtype=float),
        time_loss_s=np.array(time_loss if time_loss is not None else [0] * n, dtype=float),
        presence=np.zeros(n),
        in_zone=np.zeros(n),
        since_arrival_s=np.zeros(n),
        oldest_wait_s=np.zeros(n),
        free_flow_travel_time_s=np.array(free_flow, dtype=float),
        duration_s=duration,
    )


def inputs(r, counter=0, previous=None, downstream=(), weights=None) -> RewardInputs:
    return RewardInputs(
        readings=r,
        previous=previous,
        counter=counter,
        downstream_queue=np.array(downstream, dtype=float),
        weights=weights or PaperWeights(),
    )


# Two lanes: L = [3, 5] (sum 8), D = [20/10, 30/10] = [2, 3] (sum 5), F = [4, 2] (sum 6), S = [1, 0].
TWO = readings(queue=[3, 5], travel_time=[20, 30], discharged=[4, 2], stuck=[1, 0], free_flow=[10, 10])
# Four lanes: L sum 10, D = [1.5, 0, 2, 1] sum 4.5, F sum 5, S sum 3.
FOUR = readings(
    queue=[4, 0, 6, 0],
    travel_time=[15, 0, 40, 8],
    discharged=[1, 3, 0, 1],
    stuck=[2, 0, 1, 0],
    free_flow=[10, 12, 20, 8],
)


@pytest.fixture
def clean_rewards():
    saved = dict(rewards._REWARDS)
    yield
    rewards._REWARDS.clear()
    rewards._REWARDS.update(saved)


def test_reward_terms_two_lanes():
    terms = reward_terms(inputs(TWO))
    assert tuple(terms) == TERM_KEYS
    assert terms == {
        "queue_veh": 8.0,
        "delay_ratio": 5.0,
        "discharged_veh": 6.0,
        "stuck_veh": 1.0,
        "penalty": 1.0,
    }
    assert all(type(v) is float for v in terms.values())


def test_reward_terms_penalty_with_counter():
    assert reward_terms(inputs(TWO, counter=3))["penalty"] == pytest.approx(0.729)
    assert reward_terms(inputs(TWO, counter=2, weights=PaperWeights(penalty_base=0.5)))["penalty"] == 0.25


def test_paper_reward_counter_zero():
    # -1*8 - 0.5*5 + 2*6*1 - 1*1 = 0.5
    assert paper_reward(inputs(TWO)) == pytest.approx(0.5)


def test_paper_reward_counter_three():
    # -8 - 2.5 + 2*6*0.9**3 - 1 = -11.5 + 8.748 = -2.752
    assert paper_reward(inputs(TWO, counter=3)) == pytest.approx(-2.752)


def test_paper_reward_four_lanes():
    # -1*10 - 0.5*4.5 + 2*5 - 1*3 = -10 - 2.25 + 10 - 3 = -5.25
    assert paper_reward(inputs(FOUR)) == pytest.approx(-5.25)
    # counter 3: discharge term 10 * 0.729 = 7.29 -> -15.25 + 7.29 = -7.96
    assert paper_reward(inputs(FOUR, counter=3)) == pytest.approx(-7.96)


def test_paper_reward_custom_weights():
    w = PaperWeights(queue=-2.0, delay=-1.0, discharged=1.0, stuck=0.0, penalty_base=0.5)
    # -2*8 - 1*5 + 1*6*0.5**1 + 0 = -16 - 5 + 3 = -18
    assert paper_reward(inputs(TWO, counter=1, weights=w)) == pytest.approx(-18.0)


def test_penalty_only_discounts_discharges():
    no_discharge = readings(
        queue=[3, 5], travel_time=[20, 30], discharged=[0, 0], stuck=[1, 0], free_flow=[10, 10]
    )
    # -8 - 2.5 - 1 = -11.5 whatever the counter
    assert paper_reward(inputs(no_discharge, counter=0)) == pytest.approx(-11.5)
    assert paper_reward(inputs(no_discharge, counter=3)) == pytest.approx(-11.5)


def test_queue_reward():
    assert queue_reward(inputs(TWO)) == -8.0
    assert queue_reward(inputs(FOUR)) == -10.0


def test_wait_change_reward_with_previous():
    before = readings([0, 0], [0, 0], [0, 0], [0, 0], [1, 1], halting=[12, 6], duration=3)  # 18/3 = 6
    now = readings([0, 0], [0, 0], [0, 0], [0, 0], [1, 1], halting=[20, 10], duration=15)  # 30/15 = 2
    assert wait_change_reward(inputs(now, previous=before)) == pytest.approx(4.0)
    assert wait_change_reward(inputs(before, previous=now)) == pytest.approx(-4.0)


def test_wait_change_reward_without_previous():
    now = readings([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 1, 1], halting=[3, 6, 0], duration=3)
    # no previous interval: 0 - 9/3 = -3
    assert wait_change_reward(inputs(now)) == pytest.approx(-3.0)


def test_wait_change_reward_zero_duration_divides_by_one():
    now = readings([0], [0], [0], [0], [1], halting=[5], duration=0)
    assert wait_change_reward(inputs(now)) == pytest.approx(-5.0)


def test_pressure_reward():
    # -(8 - (2 + 1.5)) = -4.5
    assert pressure_reward(inputs(TWO, downstream=[2, 1.5])) == pytest.approx(-4.5)
    # downstream more congested than the approaches -> positive
    assert pressure_reward(inputs(TWO, downstream=[10, 0])) == pytest.approx(2.0)
    assert pressure_reward(inputs(TWO, downstream=[0, 0])) == pytest.approx(-8.0)


def test_builtin_rewards_selectable():
    assert reward_names()[:4] == ["paper", "queue", "wait-change", "pressure"]
    assert get_reward("paper") is paper_reward
    assert get_reward("queue") is queue_reward
    assert get_reward("wait-change") is wait_change_reward
    assert get_reward("pressure") is pressure_reward


def test_register_custom_reward(clean_rewards):
    def discharged_only(inp: RewardInputs) -> float:
        return float(inp.readings.discharged.sum())

    register_reward("discharged", discharged_only)
    assert "discharged" in reward_names()
    fn = get_reward("discharged")
    assert fn is discharged_only
    assert fn(inputs(TWO)) == 6.0


def test_register_duplicate_rejected(clean_rewards):
    with pytest.raises(ConfigurationError, match="'paper' is already registered"):
        register_reward("paper", queue_reward)
    assert get_reward("paper") is paper_reward
    register_reward("mine", queue_reward)
    with pytest.raises(ConfigurationError, match="'mine' is already registered"):
        register_reward("mine", paper_reward)
    assert get_reward("mine") is queue_reward


def test_register_non_callable_rejected(clean_rewards):
    with pytest.raises(ConfigurationError, match="must be callable"):
        register_reward("broken", 3.0)
    assert "broken" not in reward_names()


def test_unknown_reward_lists_valid_names():
    with pytest.raises(ConfigurationError) as info:
        get_reward("papr")
    message = str(info.value)
    assert "unknown reward 'papr'" in message
    for name in ("paper", "queue", "wait-change", "pressure"):
        assert repr(name) in message


def test_unknown_reward_is_a_value_error():
    with pytest.raises(ValueError):
        get_reward("nope")


def test_paper_weights_defaults():
    w = PaperWeights()
    assert (w.queue, w.delay, w.discharged, w.stuck, w.penalty_base) == (-1.0, -0.5, 2.0, -1.0, 0.9)


@pytest.mark.parametrize("base", [0.0, -0.1, 1.0001, 2.0])
def test_paper_weights_reject_penalty_base(base):
    with pytest.raises(ConfigurationError, match="penalty_base must lie in"):
        PaperWeights(penalty_base=base)


@pytest.mark.parametrize(
    ("field", "value"),
    [("queue", "a"), ("delay", float("nan")), ("stuck", float("inf")), ("discharged", True),
     ("penalty_base", float("nan")), ("queue", None)],
)  # fmt: skip
def test_paper_weights_must_be_finite_numbers(field, value):
    with pytest.raises(ConfigurationError, match=f"{field} must be a finite number"):
        PaperWeights(**{field: value})


@pytest.mark.parametrize("base", [1.0, 0.5, 1e-6])
def test_paper_weights_accept_penalty_base(base):
    assert PaperWeights(penalty_base=base).penalty_base == base


def test_time_weighted_paper_reward_counts_state_terms_per_keep_step():
    from signal_marl.rewards import paper_time_weighted_reward

    # L = 8, D = 2 + 3 = 5, F = 6, S = 1 over a 15 s change step (5 keep steps of 3 s):
    # 5 * (-1 * 8 - 0.5 * 5 - 1 * 1) + 2 * 6 * 1 = 5 * -11.5 + 12 = -45.5
    r = readings([3, 5], [20, 30], [4, 2], [1, 0], [10, 10], duration=15)
    assert paper_time_weighted_reward(inputs(r)) == pytest.approx(-45.5)
    # Over a 3 s keep step it is the paper's reward: -11.5 + 12 = 0.5
    r3 = readings([3, 5], [20, 30], [4, 2], [1, 0], [10, 10], duration=3)
    assert paper_time_weighted_reward(inputs(r3)) == pytest.approx(0.5)
    assert paper_time_weighted_reward(inputs(r3)) == pytest.approx(paper_reward(inputs(r3)))
    assert "paper-time-weighted" in reward_names()


def test_halting_time_reward_charges_every_halting_second():
    from signal_marl.rewards import halting_time_reward

    # 12 + 6 halting vehicle-seconds over a 3 s keep step; the snapshot queue does not matter.
    keep = readings([3, 5], [0, 0], [0, 0], [0, 0], [1, 1], halting=[12, 6], duration=3)
    assert halting_time_reward(inputs(keep)) == pytest.approx(-18.0)
    # A 15 s change step holding the same queues is charged five times as much.
    change = readings([3, 5], [0, 0], [0, 0], [0, 0], [1, 1], halting=[60, 30], duration=15)
    assert halting_time_reward(inputs(change)) == pytest.approx(5 * halting_time_reward(inputs(keep)))
    empty = readings([0, 0], [0, 0], [0, 0], [0, 0], [1, 1], halting=[0, 0], duration=3)
    assert halting_time_reward(inputs(empty)) == 0.0
    assert "halting-time" in reward_names()


def test_time_loss_reward_is_minus_the_lost_vehicle_seconds():
    from signal_marl.rewards import time_loss_reward

    # 4.5 + 2.25 lost vehicle-seconds; halting and queues do not enter.
    r = readings([3, 5], [0, 0], [0, 0], [0, 0], [1, 1], halting=[9, 9], time_loss=[4.5, 2.25])
    assert time_loss_reward(inputs(r)) == pytest.approx(-6.75)
    assert "time-loss" in reward_names()
