"""Rewards: pure functions of an agent's detector readings and signal state.

``paper`` (default) is Tan et al.'s multi-goal reward,
``R = w1*sum(L) + w2*sum(D) + w3*sum(F)*P + w4*sum(S)`` with ``P = C**counter``, where per incoming
lane L is the queue, D the delay ratio (mean travel time / free-flow travel time), F the vehicles
discharged and S the vehicles stuck in the queue since the previous decision, and ``counter`` counts
the decisions taken after the green passed the recommended maximum. Every term is reported in the
infos (`TERM_KEYS`) so other combinations can be built from them. Also available: ``queue``
(``-sum(L)``), ``wait-change`` (drop in mean halting vehicles from the previous interval) and
``pressure`` (``-(sum(L) - downstream queue)``), ``paper-time-weighted`` (the paper's terms with
L, D and S counted once per 3 s of the interval) and ``halting-time`` (minus the halting
vehicle-seconds of the interval: the stopped delay it added, so a 15 s change step and five 3 s keep
steps are charged alike) and ``time-loss`` (minus the vehicle-seconds lost in the detection zones:
the delay, also of vehicles slowed but not stopped). `register_reward` adds custom ones.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from signal_marl.detectors import LaneReadings
from signal_marl.errors import ConfigurationError


@dataclass(frozen=True)
class PaperWeights:
    """The paper's reward weights (its Table 2)."""

    queue: float = -1.0
    delay: float = -0.5
    discharged: float = 2.0
    stuck: float = -1.0
    penalty_base: float = 0.9
    """``C`` in ``P = C**counter``."""

    def __post_init__(self) -> None:
        for name in ("queue", "delay", "discharged", "stuck", "penalty_base"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ConfigurationError(f"{name} must be a finite number, got {value!r}")
        if not 0.0 < self.penalty_base <= 1.0:
            raise ConfigurationError(f"penalty_base must lie in (0, 1], got {self.penalty_base!r}")


@dataclass(frozen=True)
class RewardInputs:
    """Everything a reward may depend on, for one agent and one decision interval."""

    readings: LaneReadings
    previous: LaneReadings | None
    """The agent's readings of the interval before (``None`` on its first decision)."""
    counter: int
    """Decisions taken since the current green passed the recommended maximum green."""
    downstream_queue: np.ndarray
    """Queue on each exit lane where it is another signal's approach (0 elsewhere)."""
    weights: PaperWeights


RewardFn = Callable[[RewardInputs], float]

TERM_KEYS = ("queue_veh", "delay_ratio", "discharged_veh", "stuck_veh", "penalty")


def delay_ratio(readings: LaneReadings) -> np.ndarray:
    """Per-lane D: mean travel time over the free-flow (desired) travel time."""
    return readings.travel_time_s / readings.free_flow_travel_time_s


def reward_terms(inputs: RewardInputs) -> dict[str, float]:
    """The paper's terms: sum L, sum D, sum F, sum S and the penalty P = C**counter."""
    r = inputs.readings
    return {
        "queue_veh": float(r.queue.sum()),
        "delay_ratio": float(delay_ratio(r).sum()),
        "discharged_veh": float(r.discharged.sum()),
        "stuck_veh": float(r.stuck.sum()),
        "penalty": float(inputs.weights.penalty_base**inputs.counter),
    }


def paper_reward(inputs: RewardInputs) -> float:
    """Tan et al. (2019), Eq. 2."""
    t, w = reward_terms(inputs), inputs.weights
    return (
        w.queue * t["queue_veh"]
        + w.delay * t["delay_ratio"]
        + w.discharged * t["discharged_veh"] * t["penalty"]
        + w.stuck * t["stuck_veh"]
    )


def paper_time_weighted_reward(inputs: RewardInputs, decision_s: float = 3.0) -> float:
    """The paper's reward with its state terms (L, D, S) weighted by the interval's length in units
    of ``decision_s`` (the paper's 3 s keep step, whatever keep step the agent takes), so that a 15 s
    change step counts its queues as five 3 s keep steps would; the discharge term already sums over
    the interval. Without this, changing looks cheaper than keeping."""
    t, w = reward_terms(inputs), inputs.weights
    weight = inputs.readings.duration_s / decision_s
    state = w.queue * t["queue_veh"] + w.delay * t["delay_ratio"] + w.stuck * t["stuck_veh"]
    return weight * state + w.discharged * t["discharged_veh"] * t["penalty"]


def queue_reward(inputs: RewardInputs) -> float:
    """Minus the total queue."""
    return -float(inputs.readings.queue.sum())


def halting_time_reward(inputs: RewardInputs) -> float:
    """Minus the halting vehicle-seconds in the detection zones over the interval (veh*s)."""
    return -float(inputs.readings.halting_s.sum())


def time_loss_reward(inputs: RewardInputs) -> float:
    """Minus the vehicle-seconds lost in the detection zones over the interval (veh*s)."""
    return -float(inputs.readings.time_loss_s.sum())


def wait_change_reward(inputs: RewardInputs) -> float:
    """Drop in mean halting vehicles (halting vehicle-seconds per second) since the previous interval."""

    def mean_halting(r: LaneReadings) -> float:
        return float(r.halting_s.sum()) / max(r.duration_s, 1)

    before = mean_halting(inputs.previous) if inputs.previous is not None else 0.0
    return before - mean_halting(inputs.readings)


def pressure_reward(inputs: RewardInputs) -> float:
    """Minus the pressure: incoming queue less the queue on the exit lanes' downstream approaches."""
    return -(float(inputs.readings.queue.sum()) - float(inputs.downstream_queue.sum()))


_REWARDS: dict[str, RewardFn] = {
    "paper": paper_reward,
    "queue": queue_reward,
    "wait-change": wait_change_reward,
    "pressure": pressure_reward,
    "paper-time-weighted": paper_time_weighted_reward,
    "halting-time": halting_time_reward,
    "time-loss": time_loss_reward,
}


def register_reward(name: str, fn: RewardFn) -> None:
    """Make ``fn`` selectable as ``reward=name``; it receives `RewardInputs`."""
    if not isinstance(name, str) or not name:
        raise ConfigurationError(f"a reward name must be a non-empty string, got {name!r}")
    if not callable(fn):
        raise ConfigurationError(f"reward {name!r} must be callable, got {fn!r}")
    if name in _REWARDS:
        raise ConfigurationError(f"reward {name!r} is already registered")
    _REWARDS[name] = fn


def reward_names() -> list[str]:
    """Every reward name the ``reward`` override takes, built-in and registered."""
    return list(_REWARDS)


def get_reward(name: str) -> RewardFn:
    """The reward function registered as ``name``."""
    try:
        return _REWARDS[name]
    except KeyError:
        raise ConfigurationError(f"unknown reward {name!r}; valid: {reward_names()}") from None
