"""Baseline signal controllers behind one small protocol, so learned and classic control compare fairly.

Every controller sees what an agent sees (the environment's observations and infos) and acts with the
same keep / change actions through the same signal controller, so each obeys min green, yellow and
all-red. A controller may ask for a shorter keep step (``decision_s = 1``, to end a green on the exact
second) or for SUMO's own program to drive the signals (``program = "sumo-actuated"``).

========================  =============================================================================
name                      rule
========================  =============================================================================
``pretimed``              fixed 60 s greens every cycle (the paper's pre-timed plan; a network's own
                          program's greens, for a scenario of SUMO files)
``webster``               fixed greens from Webster's cycle and splits, re-timed every hour of demand
``actuated``              the paper's fully actuated logic: min green, extension while the 55 m presence
                          detector is occupied (gap out 0 s), max out at 60 s counted while a call
                          waits; the next phase with a call follows (uncalled phases are skipped)
``sumo-actuated``         SUMO's own actuated program (an outside reference)
``max-pressure``          Varaiya's max-pressure decided every 3 s: the phase of greatest pressure (at
                          an isolated two-phase intersection: change when more vehicles queue at red
                          than at green)
``coordinated``           coordinated actuated control, as on an arterial: one cycle for every signal
                          (the longest Webster's), Webster's splits, offsets for a green wave, the
                          side street actuated and forced off, the main street resting in green
========================  =============================================================================
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from signal_marl.errors import ConfigurationError
from signal_marl.signals import CHANGE, KEEP, Timings

if TYPE_CHECKING:
    from signal_marl.registry import Scenario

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
    lane_travel_s: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    """Per agent and incoming lane, its free-flow travel time from the upstream junction (length / speed)."""
    phase_green_s: Mapping[str, tuple[float | None, ...]] = field(default_factory=dict)
    """Per agent and phase, its green time in the plan's fixed-time program, if it has one (the
    network's own program, for a scenario of SUMO files)."""
    phase_cycle: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    """Per agent, the phases a cycle of its plan runs through, in order (absent: every phase), which
    the keep / change action follows (``SignalPlan.cycle``)."""

    def cycle_of(self, agent: str) -> tuple[int, ...]:
        """The phases ``agent``'s cycle runs through."""
        return self.phase_cycle.get(agent) or tuple(range(len(self.phase_lanes[agent])))

    def over_the_cycles(self) -> ControllerContext:
        """This context with each agent's phases (lanes, groups, greens) those of its cycle, in order."""

        def pick(values: Mapping[str, Sequence], agent: str) -> tuple:
            return tuple(values[agent][k] for k in self.cycle_of(agent))

        return dataclasses.replace(
            self,
            phase_lanes={a: pick(self.phase_lanes, a) for a in self.agents},
            phase_groups={a: pick(self.phase_groups, a) for a in self.agents if a in self.phase_groups},
            phase_green_s={a: pick(self.phase_green_s, a) for a in self.agents if a in self.phase_green_s},
            phase_cycle={},
        )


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
    """The observation layout the controller reads (see `signal_marl.observation`)."""

    def reset(self, context: ControllerContext) -> None:
        """Prepare for a new episode."""
        ...

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, dict]) -> dict[str, int]:
        """One action per live agent; agents that are not due may get anything (taken as keep)."""
        ...

    # A controller may also have ``check_scenario(scenario)``, which the evaluation calls before any
    # run to refuse a scenario (a `Scenario`) it cannot run on, and
    # ``action = "phase"``: it sends the next green phase instead of keep (0) / change (1) (see
    # ``EnvConfig.action``; the built-in ones say which they send).


class _Base:
    """Shared plumbing: remembers the context; the scenario's keep step, agent-driven signals."""

    name = "base"
    decision_s: int | None = None
    max_out = False
    program = "agent"
    observation = "paper"
    action = "keep-change"

    def reset(self, context: ControllerContext) -> None:
        self.context = context


class _OneSecondSteps(_Base):
    """Controllers that end greens on the exact second decide every second when keeping."""

    decision_s = 1


class FixedTimeController(_OneSecondSteps):
    """Pre-timed control: each phase keeps its green for a fixed time, every cycle: ``green_s`` if
    given, else the phase's green in the plan's own fixed-time program (a network's), else the timings'
    max green (the paper's 60 s); never less than the minimum green."""

    name = "pretimed"

    def __init__(self, green_s: float | None = None) -> None:
        self.green_s = green_s

    def greens_s(self, agent: str, time_s: float) -> Sequence[float]:
        """Green time of each phase of ``agent``'s plan in force at ``time_s``."""
        t = self.context.timings
        own = self.context.phase_green_s.get(agent) or (None,) * len(self.context.phase_lanes[agent])
        return [
            max(
                t.min_green_s,
                self.green_s if self.green_s is not None else g if g is not None else t.max_green_s,
            )
            for g in own
        ]

    def act(self, observations, infos):
        """Keep each green for its planned time, then change."""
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
        """Time every hour of the episode's demand with Webster's cycle and splits."""
        super().reset(context)
        t = context.timings
        self._greens: dict[str, list[list[float]]] = {}
        for agent in context.agents:
            phases, cycle = context.phase_lanes[agent], context.cycle_of(agent)
            lost = len(cycle) * (t.yellow_s + t.all_red_s)
            per_hour = []
            for volumes in context.lane_volumes_veh_h[agent]:
                ratios = [
                    max(volumes[list(phases[k])], default=0.0) / self.saturation_flow_veh_h for k in cycle
                ]
                _, greens = webster_timing(ratios, lost, t.min_green_s)
                timed = [float(t.min_green_s)] * len(phases)  # a phase outside the cycle: never reached
                for k, green in zip(cycle, greens, strict=True):
                    timed[k] = round(green)
                per_hour.append(timed)
            self._greens[agent] = per_hour

    def greens_s(self, agent: str, time_s: float) -> Sequence[float]:
        """Each phase's green (s) for ``agent`` in the hour of ``time_s``."""
        hours = self._greens[agent]
        return hours[min(int(time_s // 3600), len(hours) - 1)]


def _presence(info: Mapping) -> np.ndarray:
    """The stop-bar presence detector's vehicles per lane, which the actuated controllers read; a
    detector the diagnostics flag (``presence_diagnostic``, with ``diagnostics``) places a recall: it
    reads as a vehicle waiting, so its phases are called every cycle and extend to their max-out,
    as a field controller's fail-safe on a failed detector does."""
    if "presence_veh" not in info:
        raise ConfigurationError(
            "the actuated controllers read the presence detector: the environment needs "
            "presence_detector=True"
        )
    failed = info.get("presence_diagnostic")
    return info["presence_veh"] if failed is None else np.where(failed > 0, 1.0, info["presence_veh"])


class ActuatedController(_OneSecondSteps):
    """The paper's fully actuated control, decided every second, over any number of phases.

    After the minimum green, the green extends while a vehicle is on the 55 m stop-bar presence
    detector of a served lane (gap out 0 s). A waiting vehicle on the presence detector of a red lane is
    a call for the phases that serve that lane; the max-out timer runs only while a call waits and ends
    the green at ``max_green_s`` (60 s). Without a call the green rests. The green goes to the next
    phase in the cycle that has a call: phases without one are skipped. The controller looks first
    when the minimum green ends: a call it finds then counts from the green's start (a green can max
    out up to the minimum green early, never late).
    """

    name = "actuated"
    action = "phase"

    def reset(self, context: ControllerContext) -> None:
        """Start every agent's green timers for a new episode."""
        super().reset(context)
        self._timer = dict.fromkeys(context.agents, 0.0)
        self._last_elapsed = dict.fromkeys(context.agents, 0.0)
        self._phase = dict.fromkeys(context.agents, 0.0)  # every episode starts in phase 0's green

    def act(self, observations, infos):
        """Extend a green while its presence detector is occupied; gap out or max out otherwise."""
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
            presence = _presence(info)
            phases = self.context.phase_lanes[agent]
            phase = int(info["phase"])
            served = set(phases[phase])
            called = [
                k for k in (*range(phase + 1, len(phases)), *range(phase))  # in cycle order
                if any(presence[i] > 0 for i in phases[k] if i not in served)
            ]  # fmt: skip
            if called:
                self._timer[agent] += elapsed - self._last_elapsed[agent]
            self._last_elapsed[agent] = elapsed
            gap_out = not any(presence[i] > 0 for i in served)
            max_out = self._timer[agent] >= t.max_green_s
            actions[agent] = called[0] if called and (gap_out or max_out) else phase
        return actions


@dataclass(frozen=True)
class CoordinationPlan:
    """One signal's timing in a coordinated system, for one hour of demand."""

    cycle_s: int
    greens_s: tuple[int, ...]
    """Green time of each phase (its split less yellow and all-red)."""
    offset_s: int
    """When, modulo the cycle, the coordinated phase's green starts (the signal's local zero)."""
    coordinated_phase: int
    change_s: float
    """Yellow plus all-red after each green."""

    def start_s(self, phase: int) -> float:
        """When ``phase``'s green starts, after the local zero."""
        return sum(self.greens_s[k] + self.change_s for k in self._after_coordinated(phase))

    def head_start_s(self, phase: int, min_green_s: float) -> float:
        """How much earlier than its start ``phase``'s green can begin: the phases between the
        coordinated one and it all gapped out at their minimum greens."""
        return sum(self.greens_s[k] - min_green_s for k in self._after_coordinated(phase)[1:])

    def _after_coordinated(self, phase: int) -> list[int]:
        """The phases from the coordinated one up to ``phase``, in cycle order (``phase`` left out)."""
        n = len(self.greens_s)
        return [(self.coordinated_phase + k) % n for k in range((phase - self.coordinated_phase) % n)]


def _webster_cycle_over_minimum_greens(ratios: Sequence[float], lost_s: float, min_green_s: float) -> int:
    """Webster's cycle, adjusted so that minimum greens do not eat the other phases' greens: each phase
    whose share would fall below the minimum is held there and counted as lost time (our adjustment,
    not Webster's), and the cycle is Webster's for the others; rounded up to the second."""
    held = [False] * len(ratios)
    while True:
        free = [k for k, h in enumerate(held) if not h]
        fixed = lost_s + min_green_s * (len(ratios) - len(free))
        cycle, greens = webster_timing([ratios[k] for k in free], fixed, min_green_s)
        short = [k for k, g in zip(free, greens, strict=True) if g <= min_green_s]
        if not short or len(short) == len(free):
            return math.ceil(cycle - 1e-9)
        for k in short:
            held[k] = True


def _split(cycle_s: int, lost_s: float, ratios: Sequence[float], min_green_s: float) -> list[int]:
    """Whole-second greens filling ``cycle_s`` less the lost time: each phase its minimum plus a share
    of the rest in proportion to what Webster's split gives it above the minimum (largest remainders)."""
    y = np.asarray(ratios, dtype=float)
    usable = cycle_s - lost_s
    webster = usable * y / y.sum() if y.sum() > 0 else np.full(len(y), usable / len(y))
    weights = np.maximum(webster - min_green_s, 0.0)
    shares = weights / weights.sum() if weights.sum() > 0 else np.full(len(y), 1 / len(y))
    spare = math.floor(usable + 1e-9) - round(len(y) * min_green_s)
    exact = spare * shares
    extra = np.floor(exact).astype(int)
    for k in np.argsort(extra - exact, kind="stable")[: spare - int(extra.sum())]:
        extra[k] += 1
    return [round(min_green_s) + int(e) for e in extra]


def _check_cycle(cycle_s: object, timings: Timings | None = None, phase_counts: Sequence[int] = ()) -> None:
    """Refuse a cycle that is not a whole number of seconds, or (given the timings and each signal's
    number of phases) one shorter than some signal's lost time and minimum greens."""
    if cycle_s is None:
        return
    if isinstance(cycle_s, bool) or not isinstance(cycle_s, numbers.Integral) or cycle_s < 1:
        raise ConfigurationError(f"cycle_s must be a whole number of seconds or None, got {cycle_s!r}")
    if timings is not None and phase_counts:
        t = timings
        shortest = max(math.ceil(n * (t.yellow_s + t.all_red_s + t.min_green_s) - 1e-9) for n in phase_counts)
        if cycle_s < shortest:
            raise ConfigurationError(
                f"cycle_s={cycle_s} is shorter than the lost time and minimum greens of a signal "
                f"({shortest} s)"
            )


def coordination_plans(
    context: ControllerContext,
    hour: int,
    cycle_s: int | None = None,
    saturation_flow_veh_h: float = SATURATION_FLOW_VEH_H,
) -> dict[str, CoordinationPlan]:
    """Every signal's `CoordinationPlan` for one hour of ``context``'s demand.

    The cycle (``cycle_s`` unless given) is the longest of the signals' Webster cycles, each with its
    phases held at the minimum green counted as lost time, and is shared by every signal; each signal
    splits it by Webster's flow ratios, no green below the minimum (`_split`). The coordinated
    group is the direction group with the largest critical flow ratio summed over the signals (on a
    tie, the first signal's first), and each signal's coordinated phase is that group's phase with the
    largest flow ratio there (the signal's largest, where the group has no phase). Offsets make a
    green wave: the links between signals are taken heaviest first (the coordinated group's before
    the others), and each that joins two signals not yet timed together sets the green of the phase
    it feeds to start one free-flow travel time of its lane after the green of the phase that feeds
    it (a maximum spanning forest: on a corridor, each segment's heavier direction gets the wave).
    """
    t = context.timings
    change = t.yellow_s + t.all_red_s
    agents = context.agents
    ratios = {
        a: [max(context.lane_volumes_veh_h[a][hour][list(lanes)], default=0.0) / saturation_flow_veh_h
            for lanes in context.phase_lanes[a]]
        for a in agents
    }  # fmt: skip
    lost = {a: len(context.phase_lanes[a]) * change for a in agents}
    _check_cycle(cycle_s, t, [len(phases) for phases in context.phase_lanes.values()])
    if cycle_s is None:
        cycle = max(_webster_cycle_over_minimum_greens(ratios[a], lost[a], t.min_green_s) for a in agents)
    else:
        cycle = int(cycle_s)
    groups = {a: context.phase_groups.get(a) or tuple(str(k) for k in range(len(ratios[a]))) for a in agents}
    critical: dict[str, float] = {}
    for a in agents:
        for group, y in zip(groups[a], ratios[a], strict=True):
            critical[group] = critical.get(group, 0.0) + y
    coordinated_group = max(critical, key=critical.get)
    plans = {}
    for a in agents:
        candidates = [k for k, g in enumerate(groups[a]) if g == coordinated_group] or range(len(ratios[a]))
        coordinated = max(candidates, key=lambda k: ratios[a][k])
        greens = _split(cycle, lost[a], ratios[a], t.min_green_s)
        plans[a] = CoordinationPlan(cycle, tuple(greens), 0, coordinated, change)
    offsets = _green_wave_offsets(context, hour, plans, coordinated_group, groups)
    return {a: dataclasses.replace(plans[a], offset_s=offsets[a]) for a in agents}


def _green_wave_offsets(
    context: ControllerContext,
    hour: int,
    plans: Mapping[str, CoordinationPlan],
    coordinated_group: str,
    groups: Mapping[str, Sequence[str]],
) -> dict[str, int]:
    """Offsets of `coordination_plans` (each group of signals joined by links: the first at 0)."""
    links = []
    for u in context.agents:
        for i, target in enumerate(context.downstream.get(u, ())):
            if target is None or target[0] not in plans:
                continue
            v, j = target
            if v not in context.lane_travel_s:
                raise ConfigurationError(
                    "the coordinated controller times its offsets from the links' travel times: the "
                    "controller context needs lane_travel_s"
                )
            phase_u = next(k for k, lanes in enumerate(context.phase_lanes[u]) if i in lanes)
            phase_v = next(k for k, lanes in enumerate(context.phase_lanes[v]) if j in lanes)
            lag = plans[u].start_s(phase_u) + context.lane_travel_s[v][j] - plans[v].start_s(phase_v)
            weight = (groups[v][phase_v] == coordinated_group, context.lane_volumes_veh_h[v][hour][j])
            links.append((weight, u, v, lag))
    offset = dict.fromkeys(context.agents, 0.0)
    members = {a: [a] for a in context.agents}
    root = {a: a for a in context.agents}
    for _, u, v, lag in sorted(links, key=lambda link: link[0], reverse=True):
        if root[u] == root[v]:
            continue
        shift = offset[u] + lag - offset[v]
        joined = members.pop(root[v])
        for a in joined:
            offset[a] += shift
            root[a] = root[u]
        members[root[u]] += joined
    first = {r: min(m, key=context.agents.index) for r, m in members.items()}
    return {a: round(offset[a] - offset[first[root[a]]]) % plans[a].cycle_s for a in context.agents}


class CoordinatedActuatedController(_OneSecondSteps):
    """Coordinated actuated control, as an arterial's signals run (see `coordination_plans`).

    Each signal counts the cycle from its local zero. The coordinated phase is green at least until
    its split ends (the yield point) and rests in green while no other phase has a call; it yields to
    a call on the stop-bar presence detector of a red lane only where the next phase can still be
    given its minimum green before its own split ends, and only once it has been green at the
    cycle's yield point (so a green that began early, after a gap out, keeps to the yield point).
    Every other phase gaps out as ``actuated``'s do (gap out 0 s), handing its unused time to the
    next phase (the coordinated one, in a two-phase plan), and is forced off where its split ends.
    Re-timed every hour: the plans change on the hour, and the first cycle of an hour moves the
    greens into place (a green may run long or short once).
    """

    name = "coordinated"

    def __init__(self, cycle_s: int | None = None) -> None:
        _check_cycle(cycle_s)
        self.cycle_s = cycle_s
        if cycle_s is not None:  # its rows apart from those of the default cycle and of other cycles
            self.name = f"coordinated-{cycle_s}s"

    def check_scenario(self, scenario: Scenario) -> None:
        """Refuse, before any run, a plan whose phases have no direction groups (which tell the main
        street from the side streets), and a cycle shorter than some signal's lost time and minimum
        greens."""
        ungrouped = [plan.tls_id for plan in scenario.plans if not all(p.group for p in plan.phases)]
        if ungrouped:
            raise ConfigurationError(
                f"coordinated control needs each phase's direction group (Phase(group=...)) to tell the "
                f"main street from the side streets; the phases of signal(s) {ungrouped[:3]} have none "
                "(as a network's own programs): give those plans by hand, or leave coordinated out"
            )
        _check_cycle(self.cycle_s, scenario.timings, [len(plan.phase_cycle) for plan in scenario.plans])

    def reset(self, context: ControllerContext) -> None:
        """Time the coordination plans for every hour of the episode's demand."""
        super().reset(context)
        self._cycle = {agent: context.cycle_of(agent) for agent in context.agents}
        self._over_cycles = context.over_the_cycles()  # phases as positions in each signal's cycle
        hours = len(next(iter(context.lane_volumes_veh_h.values())))
        self.plans = [coordination_plans(self._over_cycles, hour, self.cycle_s) for hour in range(hours)]
        self._red_lanes = {  # per agent and cycle position, the lanes on which a waiting vehicle calls
            agent: [sorted({i for lanes in phases for i in lanes} - set(served)) for served in phases]
            for agent, phases in self._over_cycles.phase_lanes.items()
        }

    def act(self, observations, infos):
        """Follow each signal's cycle, split and offset, yielding to calls as the plan allows."""
        actions = {}
        for agent, info in infos.items():
            if not info["due"]:
                actions[agent] = KEEP
                continue
            presence = _presence(info)
            time_s = info["time_s"]
            plan = self.plans[min(int(time_s // 3600), len(self.plans) - 1)][agent]
            phase = self._cycle[agent].index(int(info["phase"]))  # its position in the cycle
            green = plan.greens_s[phase]
            since = (time_s - plan.offset_s - plan.start_s(phase)) % plan.cycle_s  # the phase's split
            phases = self._over_cycles.phase_lanes[agent]
            if phase == plan.coordinated_phase:
                call = bool(np.any(presence[self._red_lanes[agent][phase]] > 0))
                last_yield = (
                    green + plan.greens_s[(phase + 1) % len(phases)] - self.context.timings.min_green_s
                )
                green_at_yield_point = info["elapsed_green_s"] >= since - green
                actions[agent] = (
                    CHANGE if call and green <= since <= last_yield and green_at_yield_point else KEEP
                )
            else:
                if since >= plan.cycle_s - plan.head_start_s(phase, self.context.timings.min_green_s):
                    since -= plan.cycle_s  # began early, the phases before it having gapped out
                gap_out = not np.any(presence[list(phases[phase])] > 0)
                actions[agent] = CHANGE if gap_out or since >= green else KEEP
        return actions


class SumoActuatedController(_Base):
    """SUMO's own actuated program with the same min / max green drives the signals."""

    name = "sumo-actuated"
    program = "sumo-actuated"

    def act(self, observations, infos):
        """Nothing to decide: SUMO's actuated program drives the signals."""
        return dict.fromkeys(infos, KEEP)


class MaxPressureController(_Base):
    """Varaiya's max-pressure: serve the phase whose queues, less their downstream queues, are largest.

    It decides every 3 s, as the paper's agent does, choosing the phase of greatest pressure (the
    current one on a tie with it; else the first in cycle order): in a two-phase plan, a change when
    the other phase's pressure is greater. A
    lane's queue is every vehicle between its advance loop and its stop bar now, moving or not (the
    loops' count, ``infos[a]["in_zone_veh"]``, current for a downstream signal that is not due too),
    as Varaiya's model counts every vehicle waiting to use a movement: counting only the halted ones,
    a single car stopped on red would cut off a green's moving platoon.
    """

    name = "max-pressure"
    action = "phase"

    def act(self, observations, infos):
        """Serve the phase of highest pressure: the vehicles between the loops of its lanes, less those
        on the lanes they feed at downstream signals."""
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
            order = [*range(phase + 1, len(pressure)), *range(phase)]  # on a tie, the next in the cycle
            best = max(order, key=lambda k: pressure[k])
            actions[agent] = best if pressure[best] > pressure[phase] else phase
        return actions


class HoldGroupController(_Base):
    """Holds one direction group's green at every signal for the whole episode (changing once, at the
    first decision, where another group starts green). Not a baseline: under it, that group's vehicles
    never meet a red, which is how `delay_floor` measures the delay no
    signal timing can remove."""

    def __init__(self, group: str) -> None:
        self.group = group
        self.name = f"hold-{group}"

    def act(self, observations, infos):
        """Keep the held direction group green (change away from any other)."""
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
    "coordinated": CoordinatedActuatedController,
}
BASELINES = tuple(_CONTROLLERS)
"""What ``--controller all`` evaluates: every baseline, in this order."""
LOADED_CONTROLLERS = ("dqn", "clairvoyant")
"""Names `signal_marl.evaluation.resolve_controllers` builds from other modules: a trained
checkpoint (`signal_marl.training`) and the clairvoyant bound (`signal_marl.experimental.planning`)."""


def controller_names() -> list[str]:
    """The baseline names `make_controller` knows, in the order ``--controller all`` runs them."""
    return list(_CONTROLLERS)


def make_controller(name: str) -> Controller:
    """A fresh baseline by name (`parse_controller`); ``coordinated-80s`` is
    ``coordinated`` on an 80 s cycle."""
    from signal_marl.specs import BaselineSpec, CoordinatedSpec, parse_controller

    spec = parse_controller(name)
    if isinstance(spec, CoordinatedSpec):
        return CoordinatedActuatedController(spec.cycle_s)
    if isinstance(spec, BaselineSpec):
        return _CONTROLLERS[spec.kind]()
    raise ConfigurationError(
        f"{name!r} is not a baseline: evaluate or run it (signal_marl.evaluation.resolve_controllers); "
        f"the baselines are {controller_names()}"
    )
