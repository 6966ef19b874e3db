"""Detector faults: `DetectorFault` specs, and the `FaultLayer` that applies them to each
detector's raw reading every simulated second, between SUMO and everything that reads the detectors
(observations, the reward terms, the infos the baselines read). Ground truth (``measure=True``'s true
queue, pending vehicles, SUMO's trip outputs) never passes through it.

What a detector reads each second, and what each mode makes of it (a fault acts from ``start_s``
to ``end_s``, seconds since the episode's start):

- loops (``advance``, ``stopbar``, ``exit``) read the vehicles that reached them in the second (their
  passages) and, for the advance loop's gap timer, whether a vehicle is on them;
- lane-area detectors (``queue``) read their halting vehicles, their vehicles and their mean speed;
  ``presence`` reads its vehicles.

=============== =========================================== ================================================
mode            loops                                       lane-area detectors
=============== =========================================== ================================================
``stuck-off``   no passages, nobody on the loop             no vehicle (so no queue, no time loss)
``stuck-on``    no passages; a vehicle always on the loop   exactly one stopped vehicle, whatever is there
                (the advance loop's gap reads 0)
``chatter``     each second, with probability               each second, with probability
                ``rate_veh_h / 3600``, one spurious passage  ``rate_veh_h / 3600``, one spurious stopped
                                                            vehicle besides those there
``count-noise`` each passage counts ``max(0, 1 + e)``        the vehicle and halting counts each get ``e``
                times, ``e`` uniform over the whole numbers  (one draw a second, as for loops), never below
                ``-noise_veh .. noise_veh``                  0; vehicles added read stopped
``drop``        each second, with probability               each second, with probability
                ``drop_probability``, the reading is         ``drop_probability``, the reading is missing:
                missing: that second's passages are lost     the last one delivered is repeated (0 at first)
``delay``       a passage sensed at ``t`` in the window is    the reading at ``t`` in the window is the one
                reported at ``t + delay_s`` (even past        sensed at ``t - delay_s`` (no vehicle before the
                ``end_s``)                                   episode's start)
=============== =========================================== ================================================

How the readings use a loop's passages (`SensorBank`): a spurious advance
passage counts a vehicle into the zone between the loops (an arrival; it stays until the zone's queue
detector reads it empty); a spurious stop-bar passage counts a crossing of a vehicle that was not
counted in (its travel time adds nothing); a spurious exit passage counts a discharge of the first
incoming lane (in observation order) feeding that exit. A real passage lost leaves its vehicle
unpaired, as a field input-output count would: a vehicle never counted in crosses with no travel
time, one never counted out stays between the loops until its zone reads empty, and one that
reaches its exit loop before its delayed stop-bar passage is reported is not counted as discharged.

Several faults on one detector apply in the order given. The random draws (which faults are active
in an episode, with ``probability``; chatter, noise and drops each second) come from a generator the
environment derives from its seed at each reset, apart from the one that draws the demand and
SUMO's seed: the same seed gives the same faults, and a fault never changes the traffic.
"""

from __future__ import annotations

import numbers
import random
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from signal_marl.errors import ConfigurationError

DETECTORS = ("advance", "stopbar", "presence", "queue", "exit")
"""The detector kinds a fault can hit (see `signal_marl.detectors`)."""
MODES = ("stuck-off", "stuck-on", "chatter", "count-noise", "drop", "delay")
"""How a detector fails (see `signal_marl.faults`)."""
MODE_PARAMETERS = {"chatter": "rate_veh_h", "count-noise": "noise_veh", "drop": "drop_probability",
                   "delay": "delay_s"}  # fmt: skip
"""Each mode's own parameter (the modes not named here take none)."""

AreaReading = tuple[int, int, float]
"""A lane-area detector's reading of one second: halting vehicles, vehicles, mean speed (m/s; -1 when
empty, as SUMO gives it)."""
EMPTY: AreaReading = (0, 0, -1.0)
"""What a lane-area detector with no vehicle on it reads."""
STUCK_ON: AreaReading = (1, 1, 0.0)
"""What a lane-area detector stuck on reads: one stopped vehicle."""
SECONDS_PER_HOUR = 3600


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _is_whole(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


@dataclass(frozen=True, kw_only=True)
class DetectorFault:
    """A detector fault (what each mode does: `signal_marl.faults`), for the ``faults`` override::

    faults=(DetectorFault(detector="advance", lane="W2C_0", mode="stuck-off"),
            DetectorFault(detector="queue", mode="count-noise", noise_veh=1, probability=0.5))
    """

    detector: str
    """``"advance"``, ``"stopbar"``, ``"presence"``, ``"queue"`` or ``"exit"``."""
    mode: str
    """``"stuck-off"``, ``"stuck-on"``, ``"chatter"``, ``"count-noise"``, ``"drop"`` or ``"delay"``."""
    lane: str | None = None
    """The incoming lane whose detector fails (for ``"exit"``: the exit lane the loop lies on); ``None``:
    that detector of every lane. An advance loop several approaches share fails for all of them."""
    start_s: float = 0
    """When the fault begins, in seconds since the episode's start."""
    end_s: float | None = None
    """When it ends (``None``: it lasts the episode); it acts for ``start_s <= t < end_s``."""
    probability: float = 1.0
    """The chance the fault is active in an episode, drawn at each reset (domain randomisation)."""
    rate_veh_h: float | None = None
    """``chatter``: spurious passages (or vehicles) per hour, at most one a second (0 to 3600)."""
    noise_veh: int | None = None
    """``count-noise``: the largest error, in whole vehicles."""
    drop_probability: float | None = None
    """``drop``: the chance a second's reading is missing."""
    delay_s: int | None = None
    """``delay``: how late the readings come, in whole seconds."""

    def __post_init__(self) -> None:
        if self.detector not in DETECTORS:
            raise ConfigurationError(f"unknown detector {self.detector!r}; valid: {list(DETECTORS)}")
        if self.mode not in MODES:
            raise ConfigurationError(f"unknown fault mode {self.mode!r}; valid: {list(MODES)}")
        if self.lane is not None and not isinstance(self.lane, str):
            raise ConfigurationError(f"lane must be a lane id or None (every lane), got {self.lane!r}")
        if not _is_real(self.start_s) or not self.start_s >= 0:
            raise ConfigurationError(f"start_s must be seconds >= 0, got {self.start_s!r}")
        if self.end_s is not None and (not _is_real(self.end_s) or not self.end_s > self.start_s):
            raise ConfigurationError(
                f"end_s must be after start_s ({self.start_s}) or None (for the whole episode), "
                f"got {self.end_s!r}"
            )
        self._check_probability("probability", self.probability)
        wanted = MODE_PARAMETERS.get(self.mode)
        for name in MODE_PARAMETERS.values():
            given = getattr(self, name)
            if name == wanted and given is None:
                raise ConfigurationError(f"a {self.mode} fault needs {name}")
            if name != wanted and given is not None:
                owner = next(mode for mode, parameter in MODE_PARAMETERS.items() if parameter == name)
                raise ConfigurationError(
                    f"{name} is the {owner} mode's parameter; a {self.mode} fault takes "
                    f"{wanted or 'no parameter'}: leave {name} out"
                )
        if self.mode == "chatter" and (not _is_real(self.rate_veh_h) or not 0 <= self.rate_veh_h <= 3600):
            raise ConfigurationError(f"rate_veh_h must be from 0 to 3600 per hour, got {self.rate_veh_h!r}")
        for name in ("noise_veh", "delay_s"):
            value = getattr(self, name)
            if value is not None and (not _is_whole(value) or value < 0):
                raise ConfigurationError(f"{name} must be a whole number >= 0, got {value!r}")
        if self.drop_probability is not None:
            self._check_probability("drop_probability", self.drop_probability)

    @staticmethod
    def _check_probability(name: str, value: object) -> None:
        if not _is_real(value) or not 0 <= value <= 1:
            raise ConfigurationError(f"{name} must be a probability from 0 to 1, got {value!r}")

    def active_at(self, time_s: int) -> bool:
        """Whether the fault acts at ``time_s`` (seconds since the episode's start)."""
        return self.start_s <= time_s and (self.end_s is None or time_s < self.end_s)


def check_faults(faults: object) -> tuple[DetectorFault, ...]:
    """``faults`` as a tuple of `DetectorFault`, or a `ConfigurationError`."""
    if isinstance(faults, DetectorFault) or not isinstance(faults, Sequence) or isinstance(faults, str):
        raise ConfigurationError(
            f"faults must be a tuple of DetectorFault, e.g. faults=(DetectorFault(detector='advance', "
            f"mode='stuck-off'),), got {faults!r}"
        )
    wrong = [f for f in faults if not isinstance(f, DetectorFault)]
    if wrong:
        raise ConfigurationError(f"faults must hold DetectorFault specs only, got {wrong!r}")
    return tuple(faults)


@dataclass
class _FaultState:
    """One fault on one detector, over one episode."""

    fault: DetectorFault
    last: AreaReading = EMPTY
    """The lane-area reading delivered last (what a dropped second repeats)."""
    history: deque = field(default_factory=deque)
    """``delay``: the lane-area readings of the last ``delay_s + 1`` seconds, or the loop passages
    waiting to be reported (report time, passages, spurious passages)."""


class FaultLayer:
    """The faults of one environment, applied to its detectors' readings every second.

    ``detectors`` gives, per detector kind, each lane's detector id (lanes sharing a detector map to
    the same id); a fault on a lane absent from it is refused, naming the valid lanes."""

    def __init__(self, faults: Sequence[DetectorFault], detectors: Mapping[str, Mapping[str, str]]) -> None:
        self._targets: list[tuple[DetectorFault, list[str]]] = []
        for fault in faults:
            lanes = detectors.get(fault.detector, {})
            if not lanes:
                raise ConfigurationError(
                    f"a {fault.detector} fault: this environment has no {fault.detector} detector"
                    + (" (presence_detector=False)" if fault.detector == "presence" else "")
                )
            if fault.lane is None:
                ids = list(dict.fromkeys(lanes.values()))
            elif fault.lane in lanes:
                ids = [lanes[fault.lane]]
            else:
                raise ConfigurationError(
                    f"a {fault.detector} fault on lane {fault.lane!r}: no such lane has a {fault.detector} "
                    f"detector; valid lanes: {sorted(lanes)} (or lane=None for every lane)"
                )
            self._targets.append((fault, ids))
        self._states: dict[str, list[_FaultState]] = {}
        self._random = random.Random(0)  # the per-second draws: Python's generator is the cheaper per call
        self.faulted: frozenset[str] = frozenset()
        """The ids of the detectors with a fault active in this episode."""
        self.drawn: tuple[DetectorFault, ...] = ()
        """The faults active in this episode (each drawn with its ``probability``)."""

    def reset(self, rng: np.random.Generator | None) -> None:
        """Draw which faults are active in the new episode (none without ``rng``: no episode yet)."""
        self._states, drawn = {}, []
        if rng is not None:
            self._random = random.Random(int(rng.integers(2**63)))
            for fault, ids in self._targets:
                if fault.probability == 1 or rng.random() < fault.probability:
                    drawn.append(fault)
                    for detector_id in ids:
                        self._states.setdefault(detector_id, []).append(_FaultState(fault))
        self.faulted = frozenset(self._states)
        self.drawn = tuple(drawn)

    def loop(self, detector_id: str, passages: list[str], now: int) -> tuple[list[str], int, bool | None]:
        """A loop's second: the real passages it reports, its spurious passages, and whether it shows a
        vehicle on it (``True`` stuck on, ``False`` stuck off, ``None`` as sensed)."""
        phantoms, occupied = 0, None
        for state in self._states[detector_id]:
            passages, phantoms, occupied = self._loop(state, passages, phantoms, occupied, now)
        return passages, phantoms, occupied

    def _loop(
        self, state: _FaultState, passages: list[str], phantoms: int, occupied: bool | None, now: int
    ) -> tuple[list[str], int, bool | None]:
        fault, draw = state.fault, self._random.random
        acting = fault.active_at(now)
        if fault.mode == "delay":
            if acting:
                state.history.append((now + fault.delay_s, passages, phantoms))
                passages, phantoms = [], 0
            while state.history and state.history[0][0] <= now:
                _, late, late_phantoms = state.history.popleft()
                passages, phantoms = [*late, *passages], phantoms + late_phantoms
            return passages, phantoms, occupied
        if not acting:
            return passages, phantoms, occupied
        mode = fault.mode
        if mode == "stuck-off":
            return [], 0, False
        if mode == "stuck-on":
            return [], 0, True
        if mode == "chatter":
            return passages, phantoms + (draw() * SECONDS_PER_HOUR < fault.rate_veh_h), occupied
        if mode == "count-noise":
            kept, extra = [], 0
            for vehicle in passages:  # counted 1 + e times
                error = self._noise(fault.noise_veh)
                if error >= 0:
                    kept.append(vehicle)
                    extra += error
            extra += sum(max(0, 1 + self._noise(fault.noise_veh)) for _ in range(phantoms))
            return kept, extra, occupied
        if draw() < fault.drop_probability:  # drop
            return [], 0, occupied
        return passages, phantoms, occupied

    def _noise(self, k: int) -> int:
        """A whole number drawn uniformly from ``-k .. k``."""
        return int(self._random.random() * (2 * k + 1)) - k

    def area(self, detector_id: str, reading: AreaReading, now: int) -> AreaReading:
        """A lane-area detector's reading of the second, as it reports it."""
        for state in self._states[detector_id]:
            reading = state.last = self._area(state, reading, now)
        return reading

    def _area(self, state: _FaultState, reading: AreaReading, now: int) -> AreaReading:
        fault, draw = state.fault, self._random.random
        if fault.mode == "delay":
            history = state.history
            history.append(reading)
            if len(history) > fault.delay_s + 1:
                history.popleft()
            if not fault.active_at(now):
                return reading
            return history[0] if len(history) == fault.delay_s + 1 else EMPTY
        if not fault.active_at(now):
            return reading
        mode = fault.mode
        if mode == "stuck-off":
            return EMPTY
        if mode == "stuck-on":
            return STUCK_ON
        if mode == "drop":
            return state.last if draw() < fault.drop_probability else reading
        halting, vehicles, speed = reading
        if mode == "chatter":
            extra = int(draw() * SECONDS_PER_HOUR < fault.rate_veh_h)
        else:  # count-noise
            extra = self._noise(fault.noise_veh)
        counted = max(0, vehicles + extra)
        if counted == 0:
            return EMPTY
        if counted > vehicles:  # the vehicles added read stopped
            speed = max(speed, 0.0) * vehicles / counted
        return max(0, halting + extra), counted, speed
