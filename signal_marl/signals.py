"""Signal timings, phase plans and the signal controller: the only writer of traffic-light state.

The controller is a small state machine over whole simulated seconds. Its safety rules hold whatever
actions arrive: a change always serves yellow, then all-red, then the full minimum green of the next
phase before the next decision, and a green is never shown to two conflicting movements (plans are
checked against the network's conflict matrix when the environment is built).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from signal_marl.cache import write_by_content
from signal_marl.errors import ConfigurationError
from signal_marl.network import ProgramPhase, SignalTopology

KEEP = 0
CHANGE = 1

Movement = tuple[str, str]
"""A movement as ``(incoming_edge_id, outgoing_edge_id)``."""


def _whole_seconds(name: str, value: float, minimum: float) -> None:
    if not isinstance(value, numbers.Real) or isinstance(value, bool | np.bool_):
        raise ConfigurationError(f"{name} must be a number of seconds, got {value!r}")
    if not math.isfinite(value) or value != int(value) or value < minimum:
        raise ConfigurationError(
            f"{name} must be a whole number of seconds >= {minimum:g} (the simulation steps 1 s), "
            f"got {value!r}"
        )


@dataclass(frozen=True)
class Timings:
    """Signal timings in seconds; the defaults are the paper's (FHWA-based) values."""

    min_green_s: int = 10
    yellow_s: int = 4
    all_red_s: int = 1
    max_green_s: int = 60
    """Recommended maximum green (10 s minimum + 50 s max-out). The agent may exceed it (unless
    ``max_out``); the paper's reward discounts discharges beyond it by ``C**counter``."""
    decision_s: int = 3
    """Duration of a *keep* step."""
    max_out: bool = False
    """End every green at its first decision at or after ``max_green_s``, as a field controller's
    max-out does: a *keep* is then taken as a change (and the action mask allows change only).
    Off by default: the paper's agent may hold a green as long as it likes."""

    def __post_init__(self) -> None:
        if not isinstance(self.max_out, bool | np.bool_):
            raise ConfigurationError(f"max_out must be True or False, got {self.max_out!r}")
        _whole_seconds("min_green_s", self.min_green_s, 1)
        _whole_seconds("yellow_s", self.yellow_s, 1)
        _whole_seconds("all_red_s", self.all_red_s, 0)
        _whole_seconds("decision_s", self.decision_s, 1)
        _whole_seconds("max_green_s", self.max_green_s, 1)
        for name in ("min_green_s", "yellow_s", "all_red_s", "decision_s", "max_green_s"):
            object.__setattr__(self, name, int(getattr(self, name)))  # times stay whole seconds
        if self.max_green_s < self.min_green_s:
            raise ConfigurationError(
                f"max_green_s ({self.max_green_s}) must be >= min_green_s ({self.min_green_s})"
            )

    def for_agent(self, decision_s: int | None, max_out: bool) -> Timings:
        """These timings with an agent's own keep step (``None``: this one) and max-out, as a
        controller or a trained policy asks for them."""
        keep_s = self.decision_s if decision_s is None else decision_s
        return replace(self, decision_s=keep_s, max_out=max_out)

    @property
    def change_s(self) -> int:
        """Duration of a *change* step: yellow + all-red + minimum green (15 s by default)."""
        return self.yellow_s + self.all_red_s + self.min_green_s


GREEN_STATES = "Ggs"
"""SUMO's link states that let vehicles pass: ``G`` protected (priority), ``g`` permissive (yielding),
``s`` stop then go (a right turn on red, say: the vehicle stops at the line, then yields)."""


@dataclass(frozen=True)
class Phase:
    """A signal phase: a name (``"2+6"``), the movements that get green together, and the direction
    group its movements belong to (``"WE"``), used to report queues and greens by direction.

    ``green`` movements are protected (SUMO's ``G``); ``permissive`` ones are green but yield to every
    conflicting movement SUMO's junction gives the right of way (``g``: a left turn across oncoming
    traffic, say). Instead of movements, ``state`` may give the phase as a SUMO link-state string over
    the signal's links (``"GGgrr..."``), as a network's own program does."""

    name: str
    green: tuple[Movement, ...] = ()
    group: str = ""
    permissive: tuple[Movement, ...] = ()
    state: str = ""
    green_s: float | None = None
    """The phase's green time in a fixed-time plan (the network's own program's), which ``pretimed``
    runs; ``None``: the timings' max green."""

    def __post_init__(self) -> None:
        if self.green_s is not None and (
            isinstance(self.green_s, bool) or not isinstance(self.green_s, int | float) or self.green_s <= 0
        ):
            raise ConfigurationError(
                f"phase {self.name!r}: green_s must be seconds > 0 or None, got {self.green_s!r}"
            )
        if self.state:
            if self.green or self.permissive:
                raise ConfigurationError(
                    f"phase {self.name!r} gives a state and movements: give one or the other"
                )
            odd = sorted(set(self.state) - set(GREEN_STATES + "r"))
            if odd:
                raise ConfigurationError(
                    f"phase {self.name!r} has link states {odd} in {self.state!r}; a green phase shows "
                    "only G (protected), g (permissive), s (stop, then yield) and r"
                )
            if not set(self.state) & set(GREEN_STATES):
                raise ConfigurationError(f"phase {self.name!r} has no green movement")
            return
        if not self.green and not self.permissive:
            raise ConfigurationError(f"phase {self.name!r} has no green movement")
        both = sorted(set(self.green) & set(self.permissive))
        if both:
            raise ConfigurationError(f"phase {self.name!r} lists {both} as protected and as permissive")

    def link_states(self, links: Sequence[Movement | None]) -> str:
        """The phase's SUMO link-state string for a signal whose link ``i`` serves ``links[i]``."""
        if self.state:
            if len(self.state) != len(links):
                raise ConfigurationError(
                    f"phase {self.name!r} has {len(self.state)} link states; the signal has "
                    f"{len(links)} links"
                )
            return self.state
        green, permissive = set(self.green), set(self.permissive)
        return "".join("G" if m in green else "g" if m in permissive else "r" for m in links)


@dataclass(frozen=True)
class SignalPlan:
    """The phases of one signal. A change (the keep / change action) moves to the next phase of
    ``cycle``, the phase indices a cycle runs through in order (default: every phase); from a phase
    outside it (one a phase choice reached), to the cycle's phase that shares the most green
    movements with it (on a tie, the first in the cycle)."""

    tls_id: str
    phases: tuple[Phase, ...]
    cycle: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if len(self.phases) < 2:
            raise ConfigurationError(
                f"signal {self.tls_id!r} needs at least two phases, got {len(self.phases)}"
            )
        names = [p.name for p in self.phases]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"signal {self.tls_id!r} has duplicate phase names: {names}")
        if self.cycle:
            cycle = list(self.cycle)
            valid = all(isinstance(k, int) and 0 <= k < len(self.phases) for k in cycle)
            if not valid or len(set(cycle)) != len(cycle) or len(cycle) < 2 or cycle[0] != 0:
                raise ConfigurationError(
                    f"signal {self.tls_id!r}: cycle must list two or more distinct phase indices "
                    f"(0 to {len(self.phases) - 1}) starting with 0, got {self.cycle}"
                )

    @property
    def phase_cycle(self) -> tuple[int, ...]:
        """The phase indices a cycle runs through (``cycle``, or every phase)."""
        return self.cycle or tuple(range(len(self.phases)))

    @property
    def groups(self) -> tuple[str, ...]:
        """The direction group of each phase (its name when it has none)."""
        return tuple(p.group or p.name for p in self.phases)

    @classmethod
    def from_program(cls, tls_id: str, green_phases: Sequence[ProgramPhase]) -> SignalPlan:
        """The plan of a network's own program: its green phases (see
        `signal_marl.network.program_green_states`), each named by its index there and keeping
        its duration as ``green_s``."""
        if len(green_phases) < 2:
            raise ConfigurationError(
                f"signal {tls_id!r}: its program has {len(green_phases)} green phase(s) "
                f"{[p.state for p in green_phases]}; an agent needs at least two to choose between "
                "(leave the signal to its own program: pass signals= without it)"
            )
        return cls(
            tls_id, tuple(Phase(str(p.index), state=p.state, green_s=p.duration_s) for p in green_phases)
        )


PROGRAMS = ("agent", "sumo-actuated")
"""Who drives the signals: the agents (through `SignalController`) or SUMO's own actuated
program (followed by `SumoProgramFollower`, an outside reference)."""
SUMO_ACTUATED_PROGRAM_ID = "signal_marl_actuated"
MAX_HEADWAY_S = 3.5
"""The paper's maximum allowable headway for actuated extension."""


class SignalWriter(Protocol):
    """What a controller needs from the simulation."""

    def set_signal_state(self, tls_id: str, state: str) -> None:
        """Show ``state`` (one character per link) at signal ``tls_id``."""

    def set_signal_program(self, tls_id: str, program_id: str) -> None:
        """Switch signal ``tls_id`` to SUMO's program ``program_id``."""

    def signal_phase_index(self, tls_id: str) -> int:
        """The index of the phase that signal ``tls_id``'s SUMO program shows now."""


class SignalController:
    """Runs one signal's phase plan and writes its signal state; pure bookkeeping apart from ``writer``.

    ``links`` gives, per SUMO link index of the signal, the movement it serves (``None`` for an index
    no connection uses).
    """

    can_change = True
    """Whether the agent's *change* action has any effect."""

    def __init__(self, plan: SignalPlan, timings: Timings, links: Sequence[Movement | None]) -> None:
        self.plan = plan
        self.timings = timings
        self.links = tuple(links)
        known = {m for m in links if m is not None}
        for phase in plan.phases:
            missing = [m for m in (*phase.green, *phase.permissive) if m not in known]
            if missing:
                raise ConfigurationError(
                    f"phase {phase.name!r} of signal {plan.tls_id!r} names movements the network "
                    f"does not have: {missing}; the node's movements are {sorted(known)}"
                )
        self._green_states = [phase.link_states(self.links) for phase in plan.phases]
        never = sorted(
            {m for i, m in enumerate(self.links)
             if m is not None and all(s[i] not in GREEN_STATES for s in self._green_states)}
        )  # fmt: skip
        if never:
            raise ConfigurationError(
                f"signal {plan.tls_id!r}'s plan never gives green to {never}: their vehicles would wait "
                "for good; add them to a phase"
            )
        self._transitions: dict[tuple[int, int], tuple[str, str]] = {}
        self._next_phase = self._changes(plan.phase_cycle)
        self.reset(0)

    def _changes(self, cycle: Sequence[int]) -> list[int]:
        """Per phase, the phase a change moves to (see `SignalPlan`)."""
        following = []
        for k, state in enumerate(self._green_states):
            if k in cycle:
                following.append(cycle[(cycle.index(k) + 1) % len(cycle)])
                continue
            shared = [_shared_greens(state, self._green_states[c]) for c in cycle]
            following.append(cycle[shared.index(max(shared))])
        return following

    @property
    def num_phases(self) -> int:
        """The number of green phases of the plan."""
        return len(self.plan.phases)

    @property
    def green_states(self) -> tuple[str, ...]:
        """Each phase's SUMO link-state string."""
        return tuple(self._green_states)

    def transition_states(self, current: int, following: int) -> tuple[str, str]:
        """The yellow and the all-red states shown between two phases' greens: a link green in both
        keeps its current state; a link that loses its green shows yellow, then red."""
        key = (current, following)
        if key not in self._transitions:
            now, then = self._green_states[current], self._green_states[following]
            kept = [
                a if a in GREEN_STATES and b in GREEN_STATES else None for a, b in zip(now, then, strict=True)
            ]
            yellow = "".join(k or ("y" if a in GREEN_STATES else "r") for k, a in zip(kept, now, strict=True))
            red = "".join(k or "r" for k in kept)
            self._transitions[key] = (yellow, red)
        return self._transitions[key]

    def reset(self, time_s: int) -> None:
        """Start phase 0's green at ``time_s``; the first decision follows its minimum green."""
        self.phase = 0
        self.green_start_s = time_s
        self.next_decision_s = time_s + self.timings.min_green_s
        self.counter = 0
        self.greens: list[tuple[int, int, int]] = []
        """Completed greens as ``(phase, start_s, end_s)``."""
        self._pending: list[tuple[int, str]] = [(time_s, self._green_states[0])]

    def is_due(self, time_s: int) -> bool:
        """Whether the agent decides at ``time_s``."""
        return time_s >= self.next_decision_s

    def in_transition(self, time_s: int) -> bool:
        """Whether ``time_s`` falls in a yellow or all-red interval."""
        return time_s < self.green_start_s

    def elapsed_green_s(self, time_s: int) -> int:
        """Seconds the current green has been shown (0 during yellow / all-red)."""
        return max(0, time_s - self.green_start_s)

    def must_change(self, time_s: int) -> bool:
        """Whether a decision at ``time_s`` can only be a change (the green has maxed out, ``max_out``)."""
        t = self.timings
        return t.max_out and self.can_change and self.elapsed_green_s(time_s) >= t.max_green_s

    def action_mask(self, time_s: int, due: bool, choose_phase: bool) -> np.ndarray:
        """What the agent may choose at ``time_s``: keep and change (or, ``choose_phase``, each phase);
        an agent that is not ``due`` may only keep, and one whose green has maxed out may not keep it."""
        keep_allowed = not (due and self.must_change(time_s))
        change_allowed = due and self.can_change
        if not choose_phase:
            return np.array([int(keep_allowed), int(change_allowed)], dtype=np.int8)
        mask = np.full(self.num_phases, int(change_allowed), dtype=np.int8)
        mask[self.phase] = int(keep_allowed)
        return mask

    def status(self, time_s: int) -> np.ndarray:
        """The signal at ``time_s``, ``float32``: its phase one-hot (the phase shown or being changed
        to), the seconds of green served (0 in yellow / all-red), 1 in yellow / all-red (else 0) and
        the seconds to its next decision (0 when due)."""
        phase = np.zeros(self.num_phases, dtype=np.float32)
        phase[self.phase] = 1.0
        timers = (
            self.elapsed_green_s(time_s),
            self.in_transition(time_s),
            max(0, self.next_decision_s - time_s),
        )
        return np.concatenate([phase, np.array(timers, dtype=np.float32)])

    def decide(self, time_s: int, action: int) -> None:
        """Apply a keep (0) or change (1) decision taken at ``time_s``; the agent must be due. A keep
        past a maxed-out green (`must_change`) is taken as a change."""
        self.choose(time_s, self._next_phase[self.phase] if action == CHANGE else self.phase)

    def choose(self, time_s: int, phase: int) -> None:
        """Apply the choice of the next green phase at ``time_s`` (the current one: keep it for the keep
        step); the agent must be due. Keeping a maxed-out green (`must_change`) is taken as a
        change to the next phase."""
        assert self.is_due(time_s), "a decision for an agent that is not due"
        t = self.timings
        if phase == self.phase and self.must_change(time_s):
            phase = self._next_phase[phase]
        if phase == self.phase:
            self.next_decision_s = time_s + t.decision_s
            return
        current = self.phase
        self.greens.append((current, self.green_start_s, time_s))
        self.phase = phase
        yellow, red = self.transition_states(current, phase)
        self.green_start_s = time_s + t.yellow_s + t.all_red_s
        self.counter = 0
        self._pending = [(time_s, yellow)]
        if t.all_red_s:
            self._pending.append((time_s + t.yellow_s, red))
        self._pending.append((self.green_start_s, self._green_states[phase]))
        self.next_decision_s = self.green_start_s + t.min_green_s

    def mark_decision(self, time_s: int) -> int:
        """Update and return the counter of decisions taken beyond the recommended max green."""
        if self.elapsed_green_s(time_s) > self.timings.max_green_s:
            self.counter += 1
        return self.counter

    def apply(self, time_s: int, writer: SignalWriter) -> None:
        """Write every state change due by ``time_s``; call once per simulated second."""
        while self._pending and self._pending[0][0] <= time_s:
            writer.set_signal_state(self.plan.tls_id, self._pending.pop(0)[1])


def green_log(controllers: Mapping[str, SignalController]) -> list[dict[str, Any]]:
    """Every completed green of the controllers (by agent): agent, phase index, phase group, start and
    end (s), in the order they ended."""
    log = []
    for agent, controller in controllers.items():
        for phase, start, end in controller.greens:
            group = controller.plan.phases[phase].group
            log.append({"agent": agent, "phase": phase, "group": group, "start_s": start, "end_s": end})
    return sorted(log, key=lambda g: (g["end_s"], g["agent"]))


def _shared_greens(state: str, other: str) -> int:
    """How many links two link-state strings both give green."""
    return sum(a in GREEN_STATES and b in GREEN_STATES for a, b in zip(state, other, strict=True))


def unsafe_greens(topology: SignalTopology, state: str) -> tuple[int, int, str] | None:
    """The first pair of links that a SUMO link-state string gives green unsafely, with the reason, or
    ``None``. Two conflicting movements (SUMO's foes) may be green together only where one yields by
    SUMO's junction logic: a permissive ``g`` one that its response matrix makes yield to the other, or
    a ``s`` one, which stops and yields to every foe. Two protected (``G``) foes are never green
    together, except two lanes of one road merging into one lane beyond the junction (a lane drop,
    which SUMO's merging resolves like any other merge)."""
    by_index = {link.index: link for link in topology.links}
    for a, b in sorted(topology.conflicts):
        sa, sb = state[a], state[b]
        if sa not in GREEN_STATES or sb not in GREEN_STATES:
            continue
        if sa == sb == "G":
            la, lb = by_index[a], by_index[b]
            if la.in_edge == lb.in_edge and la.out_lane == lb.out_lane:
                continue
            return a, b, "gives protected green (G) to conflicting movements"
        if any(s == "s" or (s == "g" and (x, y) in topology.yields) for s, x, y in ((sa, a, b), (sb, b, a))):
            continue
        return a, b, "gives green to conflicting movements, and the permissive one does not yield"
    return None


def check_plan_safety(controller: SignalController, topology: SignalTopology) -> None:
    """Refuse a plan any of whose phases gives green unsafely (see `unsafe_greens`)."""
    plan, links = controller.plan, controller.links
    for phase, state in zip(plan.phases, controller.green_states, strict=True):
        unsafe = unsafe_greens(topology, state)
        if unsafe is not None:
            a, b, problem = unsafe
            raise ConfigurationError(
                f"phase {phase.name!r} of signal {plan.tls_id!r} {problem}: link {a} {links[a]} "
                f"({state[a]}) and link {b} {links[b]} ({state[b]}); make one of them permissive (g) "
                "where it yields by the junction's right of way, or serve them in different phases"
            )


class SumoProgramFollower(SignalController):
    """Lets SUMO's own actuated program drive the signal and follows it second by second.

    It installs the program (see `actuated_program_xml`) at the first ``apply`` and tracks the
    phase, green start and completed greens from SUMO's phase index, so observations, rewards and
    records stay comparable. Agents' actions have no effect: every decision is taken as keep.
    """

    can_change = False

    def reset(self, time_s: int) -> None:
        """Start following SUMO's program at ``time_s``."""
        super().reset(time_s)
        self._pending = []
        self._installed = False
        self._in_green = True

    def choose(self, time_s: int, phase: int) -> None:
        """Nothing to choose: SUMO's program decides."""
        assert self.is_due(time_s), "a decision for an agent that is not due"
        self.next_decision_s = time_s + self.timings.decision_s

    def apply(self, time_s: int, writer: SignalWriter) -> None:
        """Hand the signal to SUMO's actuated program (once); follow the phase it shows, for the records."""
        if not self._installed:
            writer.set_signal_program(self.plan.tls_id, SUMO_ACTUATED_PROGRAM_ID)
            self._installed = True
        # SUMO switches its program at the start of a step: before the step from ``time_s``, the phase
        # index is the one shown during the last second, so a switch seen now took place then
        position, stage = divmod(writer.signal_phase_index(self.plan.tls_id), _stages(self.timings))
        cycle = self.plan.phase_cycle  # the program runs the plan's cycle
        switched_s = time_s - 1
        if stage == 0 and not self._in_green:  # a new green started
            self.phase, self.green_start_s, self.counter = cycle[position], switched_s, 0
            self._in_green = True
        elif stage != 0 and self._in_green:  # the green ended: yellow
            self.greens.append((self.phase, self.green_start_s, switched_s))
            self.phase = cycle[(position + 1) % len(cycle)]
            self.green_start_s = switched_s + self.timings.yellow_s + self.timings.all_red_s
            self._in_green = False


def _stages(timings: Timings) -> int:
    """SUMO phases per plan phase in `actuated_program_xml`: green, yellow and (if any) all-red."""
    return 3 if timings.all_red_s else 2


def actuated_program_xml(
    plan: SignalPlan, timings: Timings, links: Sequence[Movement], *, detector_gap_s: float, max_gap_s: float
) -> str:
    """A SUMO ``actuated`` tlLogic for ``plan``: per phase of its cycle green (min/max green), yellow,
    all-red.

    SUMO places its own loops ``detector_gap_s`` upstream of the stop bar (at the lane speed), but no
    further than its ``passing-time`` bound allows, ``(minDur / passing-time + 0.5) * 7.5`` m (43.2 m
    for a 10 s min green and SUMO's default), and extends a green while vehicles pass them less than
    ``max_gap_s`` apart.
    """
    controller = SignalController(plan, timings, links)
    lines = [
        f'    <tlLogic id="{plan.tls_id}" type="actuated" programID="{SUMO_ACTUATED_PROGRAM_ID}" offset="0">',
        f'        <param key="detector-gap" value="{detector_gap_s:g}"/>',
        f'        <param key="max-gap" value="{max_gap_s:g}"/>',
    ]
    cycle = plan.phase_cycle
    for position, i in enumerate(cycle):
        yellow, red = controller.transition_states(i, cycle[(position + 1) % len(cycle)])
        lines += [
            f'        <phase duration="{timings.min_green_s}" minDur="{timings.min_green_s}" '
            f'maxDur="{timings.max_green_s}" state="{controller.green_states[i]}"/>',
            f'        <phase duration="{timings.yellow_s}" state="{yellow}"/>',
        ]
        if timings.all_red_s:
            lines.append(f'        <phase duration="{timings.all_red_s}" state="{red}"/>')
    lines.append("    </tlLogic>")
    return "\n".join(lines)


def write_actuated_programs(
    folder: Path, controllers: Sequence[SignalController], *, detector_gap_s: float, max_gap_s: float
) -> Path:
    """Write (once, named by its content) the SUMO additional file of an actuated program per signal."""
    programs = [
        actuated_program_xml(c.plan, c.timings, c.links, detector_gap_s=detector_gap_s, max_gap_s=max_gap_s)
        for c in controllers
    ]
    text = "<additional>\n" + "\n".join(programs) + "\n</additional>\n"
    return write_by_content(folder, "actuated", ".add.xml", text)
