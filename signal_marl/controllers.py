"""Baseline signal controllers behind one small protocol, so learned and classic control compare fairly.

Every controller sees what an agent sees (the environment's observations and infos) and acts with the
same keep / change actions through the same signal controller, so each obeys min green, yellow and
all-red. A controller may ask for a shorter keep step (``decision_s = 1``, to end a green on the exact
second) or for SUMO's own program to drive the signals (``program = "sumo-actuated"``).

========================  =============================================================================
name                      rule
========================  =============================================================================
``pretimed``              fixed 60 s greens every cycle (the paper's pre-timed plan)
``webster``               fixed greens from Webster's cycle and splits, re-timed every hour of demand
``actuated``              the paper's fully actuated logic: min green, extension while the 55 m presence
                          detector is occupied (gap out 0 s), max out at 60 s counted while a call waits
``sumo-actuated``         SUMO's own actuated program (an outside reference)
``max-pressure``          Varaiya's max-pressure with the paper's 3 s keep / change decisions (at an
                          isolated intersection: change when more vehicles queue at red than at green)
========================  =============================================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from signal_marl.errors import ConfigurationError, closest_hint
from signal_marl.signals import CHANGE, KEEP, Timings

SATURATION_FLOW_VEH_H = 1800.0
"""Saturation flow per through lane used by Webster's method."""


@dataclass(frozen=True)
class ControllerContext:
    """What a controller may know about the intersections before the episode starts."""

    agents: tuple[str, ...]
    timings: Timings
    phase_lanes: Mapping[str, tuple[tuple[int, ...], ...]]
    """Per agent and phase, the indices of the incoming lanes the phase serves."""
    lane_volumes_veh_h: Mapping[str, np.ndarray]
    """Per agent, demand per hour block and incoming lane (shape ``hours x lanes``)."""
    downstream: Mapping[str, tuple[tuple[str, int] | None, ...]]
    """Per agent and incoming lane, the ``(agent, lane index)`` its exit lane leads to, if any."""
    seed: int | None = None
    """The episode's seed, for controllers with randomness of their own."""
    phase_groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Per agent, the direction group of each phase (``("WE", "NS")`` for the reference plan)."""
    duration_s: float | None = None
    """The episode's simulated length (``None``: not known)."""
    backend: str = "libsumo"
    """The simulation backend the episode runs on (see ``EnvConfig.backend``)."""


@runtime_checkable
class Controller(Protocol):
    """A signal control strategy acting through the environment's keep (0) / change (1) actions."""

    name: str
    decision_s: int | None
    """Keep step the controller needs (``None``: the scenario's, 3 s)."""
    max_out: bool
    """Whether greens end at ``max_green_s`` whatever the controller says (``Timings.max_out``)."""
    program: str
    """``"agent"`` (acts through the signal controller) or ``"sumo-actuated"``."""
    observation: str
    """The observation layout the controller reads (see :mod:`signal_marl.observation`)."""

    def reset(self, context: ControllerContext) -> None:
        """Prepare for a new episode."""
        ...

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, dict]) -> dict[str, int]:
        """One action per live agent; agents that are not due may get anything (taken as keep)."""
        ...


class _Base:
    """Shared plumbing: remembers the context; the scenario's keep step, agent-driven signals."""

    name = "base"
    decision_s: int | None = None
    max_out = False
    program = "agent"
    observation = "paper"

    def reset(self, context: ControllerContext) -> None:
        self.context = context


class _OneSecondSteps(_Base):
    """Controllers that end greens on the exact second decide every second when keeping."""

    decision_s = 1


class FixedTimeController(_OneSecondSteps):
    """Pre-timed control: each phase keeps its green for a fixed time, every cycle."""

    name = "pretimed"

    def __init__(self, green_s: float | None = None) -> None:
        self.green_s = green_s

    def greens_s(self, agent: str, time_s: float) -> Sequence[float]:
        """Green time of each phase of ``agent``'s plan in force at ``time_s``."""
        green = self.green_s if self.green_s is not None else self.context.timings.max_green_s
        return [green] * len(self.context.phase_lanes[agent])

    def act(self, observations, infos):
        actions = {}
        for agent, info in infos.items():
            target = self.greens_s(agent, info["time_s"])[int(info["phase"])]
            actions[agent] = CHANGE if info["due"] and info["elapsed_green_s"] >= target else KEEP
        return actions


def webster_timing(
    critical_flow_ratios: Sequence[float], lost_time_s: float, min_green_s: float, max_cycle_s: float = 150.0
) -> tuple[float, list[float]]:
    """Webster's optimum cycle ``C0 = (1.5 L + 5) / (1 - Y)`` and greens ``(C0 - L) * y_i / Y``.

    The cycle is kept within ``[L + n * min_green, max_cycle_s]``; greens never drop below the minimum.
    """
    y = np.asarray(critical_flow_ratios, dtype=float)
    shortest = lost_time_s + len(y) * min_green_s
    total = float(y.sum())
    if total <= 0:
        return shortest, [float(min_green_s)] * len(y)
    cycle = max_cycle_s if total >= 1 else (1.5 * lost_time_s + 5.0) / (1.0 - total)
    cycle = min(max(cycle, shortest), max_cycle_s)
    greens = np.maximum((cycle - lost_time_s) * y / total, min_green_s)
    return float(cycle), [float(g) for g in greens]


class WebsterController(FixedTimeController):
    """Pre-timed control with Webster's cycle and splits, computed for each hour of the demand."""

    name = "webster"

    def __init__(self, saturation_flow_veh_h: float = SATURATION_FLOW_VEH_H) -> None:
        super().__init__()
        self.saturation_flow_veh_h = saturation_flow_veh_h

    def reset(self, context: ControllerContext) -> None:
        super().reset(context)
        t = context.timings
        self._greens: dict[str, list[list[float]]] = {}
        for agent in context.agents:
            phases = context.phase_lanes[agent]
            lost = len(phases) * (t.yellow_s + t.all_red_s)
            per_hour = []
            for volumes in context.lane_volumes_veh_h[agent]:
                ratios = [
                    max(volumes[list(lanes)], default=0.0) / self.saturation_flow_veh_h for lanes in phases
                ]
                _, greens = webster_timing(ratios, lost, t.min_green_s)
                per_hour.append([round(g) for g in greens])
            self._greens[agent] = per_hour

    def greens_s(self, agent: str, time_s: float) -> Sequence[float]:
        hours = self._greens[agent]
        return hours[min(int(time_s // 3600), len(hours) - 1)]


class ActuatedController(_OneSecondSteps):
    """The paper's fully actuated control, decided every second.

    After the minimum green, the green extends while a vehicle is on the 55 m stop-bar presence
    detector of a served lane (gap out 0 s). A waiting vehicle on the presence detector of a red lane is
    a call; the max-out timer runs only while a call waits and ends the green at ``max_green_s``
    (60 s). Without a call the green rests. The controller looks first when the minimum green ends: a
    call it finds then counts from the green's start (a green can max out up to the minimum green
    early, never late).
    """

    name = "actuated"

    def reset(self, context: ControllerContext) -> None:
        super().reset(context)
        self._timer = dict.fromkeys(context.agents, 0.0)
        self._last_elapsed = dict.fromkeys(context.agents, 0.0)
        self._phase = dict.fromkeys(context.agents, 0.0)  # every episode starts in phase 0's green

    def act(self, observations, infos):
        actions = {}
        t = self.context.timings
        for agent, info in infos.items():
            elapsed = info["elapsed_green_s"]
            if info["phase"] != self._phase[agent]:  # a new green began since the last look
                self._phase[agent] = info["phase"]
                self._timer[agent] = 0.0
                self._last_elapsed[agent] = 0.0
            if not info["due"]:
                actions[agent] = KEEP
                continue
            if "presence_veh" not in info:
                raise ConfigurationError(
                    "the actuated controller reads the presence detector: the environment needs "
                    "presence_detector=True"
                )
            phases = self.context.phase_lanes[agent]
            served = list(phases[int(info["phase"])])
            presence = info["presence_veh"]
            others = [i for i in range(len(presence)) if i not in served]
            call = bool(np.any(presence[others] > 0))
            if call:
                self._timer[agent] += elapsed - self._last_elapsed[agent]
            self._last_elapsed[agent] = elapsed
            gap_out = not np.any(presence[served] > 0)
            max_out = self._timer[agent] >= t.max_green_s
            actions[agent] = CHANGE if call and (gap_out or max_out) else KEEP
        return actions


class SumoActuatedController(_Base):
    """SUMO's own actuated program with the same min / max green drives the signals."""

    name = "sumo-actuated"
    program = "sumo-actuated"

    def act(self, observations, infos):
        return dict.fromkeys(infos, KEEP)


class MaxPressureController(_Base):
    """Varaiya's max-pressure: serve the phase whose queues, less their downstream queues, are largest.

    With the paper's semantics it decides every 3 s whether to keep or change to the next phase. A
    lane's queue is every vehicle between its advance loop and its stop bar now, moving or not (the
    loops' count, ``infos[a]["in_zone_veh"]``, current for a downstream signal that is not due too),
    as Varaiya's model counts every vehicle waiting to use a movement: counting only the halted ones,
    a single car stopped on red would cut off a green's moving platoon.
    """

    name = "max-pressure"

    def act(self, observations, infos):
        queues = {a: info["in_zone_veh"] for a, info in infos.items()}
        actions = {}
        for agent, info in infos.items():
            if not info["due"]:
                actions[agent] = KEEP
                continue
            net = queues[agent].copy()
            for i, target in enumerate(self.context.downstream[agent]):
                if target is not None and target[0] in queues:
                    net[i] -= queues[target[0]][target[1]]
            pressure = [net[list(lanes)].sum() for lanes in self.context.phase_lanes[agent]]
            phase = int(info["phase"])
            next_phase = (phase + 1) % len(pressure)
            actions[agent] = CHANGE if pressure[next_phase] > pressure[phase] else KEEP
        return actions


class HoldGroupController(_Base):
    """Holds one direction group's green at every signal for the whole episode (changing once, at the
    first decision, where another group starts green). Not a baseline: under it, that group's vehicles
    never meet a red, which is how :func:`~signal_marl.evaluation.delay_floor` measures the delay no
    signal timing can remove."""

    def __init__(self, group: str) -> None:
        self.group = group
        self.name = f"hold-{group}"

    def act(self, observations, infos):
        actions = {}
        for agent, info in infos.items():
            groups = self.context.phase_groups[agent]
            elsewhere = self.group in groups and groups[int(info["phase"])] != self.group
            actions[agent] = CHANGE if info["due"] and elsewhere else KEEP
        return actions


_CONTROLLERS: dict[str, type] = {
    "pretimed": FixedTimeController,
    "webster": WebsterController,
    "actuated": ActuatedController,
    "sumo-actuated": SumoActuatedController,
    "max-pressure": MaxPressureController,
}
BASELINES = tuple(_CONTROLLERS)
"""What ``--controller all`` evaluates: every baseline, in this order."""
LOADED_CONTROLLERS = ("dqn", "clairvoyant")
"""Names :func:`signal_marl.evaluation.resolve_controllers` builds from other modules: a trained
checkpoint (:mod:`signal_marl.dqn`) and the clairvoyant bound (:mod:`signal_marl.planning`)."""


def controller_names() -> list[str]:
    return list(_CONTROLLERS)


def make_controller(name: str) -> Controller:
    """A fresh controller by name."""
    try:
        return _CONTROLLERS[name]()
    except KeyError:
        valid = [*controller_names(), *LOADED_CONTROLLERS]
        raise ConfigurationError(
            f"unknown controller {name!r}; valid: {valid}.{closest_hint(name, valid)}"
        ) from None
