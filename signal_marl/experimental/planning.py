"""A clairvoyant rollout planner: how low a keep / change controller's delay goes when it knows the
future. A reference bound to measure controllers against, not a baseline: no field controller can
see what it sees.

At every second where its signal may either keep or change, `ClairvoyantController` forks
the whole process once per candidate plan, through the simulation's own
`fork_in_process`. Each child continues the identical simulation (the same
future arrivals, the same random numbers) for ``horizon_s`` under its plan, adds up its cost over
that window, sends it to the parent through a pipe and exits. The parent takes the first action of
the cheapest plan (the base's on a tie). The plans: the base controller's actions (by default the
paper's fully actuated control, or a trained policy: ``-over-dqn``); change now; keep, and change at
the first decision ``change_after_s`` seconds on, then follow the base controller.

The cost (``objective``):

- ``"stopped-delay"``: the halting vehicles on the signal's incoming lanes, from the true queues of
  ``measure=True`` infos (which `run_one` turns on), over the window:
  vehicle-seconds of stopped delay. A step that crosses the window's end (a change's yellow,
  all-red and min green are one 15 s step) counts its mean queue for the part inside the window.
- ``"time-loss"``: the evaluation's own measure, read from SUMO: the time every vehicle loses in the
  window (slowed as well as stopped, in braking and in pulling away), plus the seconds vehicles wait
  to enter the network.

With ``end_charge_s``, each vehicle still halting on the incoming lanes when the window ends (the mean
queue of the step that ends it) adds that many seconds to the window's cost: the delay it has yet to
suffer, which a window that ends on a long red queue would otherwise leave out. With ``sight_m`` it
rarely applies: no vehicle arrives in such a rollout, so its windows have mostly emptied by their end.

By default it sees every future arrival and every vehicle beyond the loops. With ``sight_m``, each
rollout keeps only the vehicles on the signal's incoming lanes within ``sight_m`` of the stop bar
(and those past it) at the fork, and removes every later arrival at each of its steps: a planner
that knows exactly what loops reaching that far upstream could see, and nothing of the future.

It obeys min green, yellow and all-red like every controller; its greens max out when its base's do
(a trained policy's may; the paper's actuated control times its own max-out). In the
episode's last half minute, where a window would run past the end, the base controller decides
alone.

One signal only; needs Linux (``os.fork`` and ``/proc``) and the in-process libsumo backend (the
default; ``time-loss`` and ``sight_m`` read and edit that simulation). A child that fails ends at
once, without unwinding into the episode, and the run fails with a
`SimulationError`. Slow: with the default six plans, about 3.4 min of wall
time per simulated hour on two cores.
"""

from __future__ import annotations

import contextlib
import functools
import os
import select
import signal
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from signal_marl.controllers import ActuatedController, Controller, ControllerContext
from signal_marl.errors import ConfigurationError, SimulationError
from signal_marl.signals import CHANGE, KEEP
from signal_marl.simulation import (
    TimeLossMeter,
    can_fork,
    fork_in_process,
    lane_length,
    pending_vehicle_count,
    remove_vehicles_except,
    require_in_process,
    signal_links,
    vehicles_within,
)
from signal_marl.specs import DEFAULT_CHANGE_AFTER_S, DEFAULT_HORIZON_S, OBJECTIVES, ClairvoyantSpec

if TYPE_CHECKING:
    from signal_marl.registry import Scenario

_COST = struct.Struct("d")


@dataclass
class _Rollout:
    """A child's plan and the cost it has added up since the fork."""

    change_after_s: float | None  # None: the base controller's actions from the start
    start_s: float
    end_s: float
    pipe: int
    known: frozenset[str] | None = None
    """With a limited sight: the vehicles the rollout keeps (every other one is removed)."""
    meter: TimeLossMeter | None = None
    """The ``time-loss`` objective's (``None``: stopped delay)."""
    end_charge_s: float = 0.0
    """Seconds charged per vehicle halting at the window's end."""
    last_s: float = field(init=False)  # the end of the last step counted
    cost_veh_s: float = 0.0
    changed: bool = False

    def __post_init__(self) -> None:
        self.last_s = self.start_s

    def action(self, info: Mapping, base_action: int) -> int:
        now = float(info["time_s"])
        if self.changed or self.change_after_s is None:
            return base_action
        if info["due"] and info["action_mask"][CHANGE] and now - self.start_s >= self.change_after_s:
            self.changed = True
            return CHANGE
        return KEEP

    def add_step(self, info: Mapping) -> bool:
        """Add the step just simulated (within the window); whether the window is over."""
        now = float(info["time_s"])
        if self.known is not None:
            remove_vehicles_except(self.known)  # the arrivals of the step just simulated
        seconds = min(now, self.end_s) - self.last_s
        if self.meter is None:
            self.cost_veh_s += float(np.sum(info["true_queue_veh"])) * seconds
        else:
            self.meter.update()
            self.cost_veh_s += pending_vehicle_count() * seconds
        self.last_s = now
        if now < self.end_s:
            return False
        self.cost_veh_s += self.end_charge_s * float(np.sum(info["true_queue_veh"]))
        return True

    def cost(self) -> float:
        """The window's cost (call when it is over)."""
        return self.cost_veh_s + (self.meter.total_s() if self.meter is not None else 0.0)


class ClairvoyantController:
    """Forked rollouts of every plan at every free decision (see the module docstring)."""

    decision_s = 1
    program = "agent"

    def __init__(
        self,
        horizon_s: float = DEFAULT_HORIZON_S,
        change_after_s: Sequence[float] = DEFAULT_CHANGE_AFTER_S,
        base: Controller | None = None,
        rollout_timeout_s: float = 300.0,
        objective: str = "stopped-delay",
        sight_m: float | None = None,
        end_charge_s: float = 0.0,
    ) -> None:
        """``base`` must decide from its observations and infos alone (as the built-in controllers
        do), so that it acts the same in the parent and in every child; ``rollout_timeout_s`` bounds
        the wait for one child (a rollout that hangs fails the run instead); ``objective``,
        ``sight_m`` and ``end_charge_s`` as in the module docstring. The planner reads its base's
        observation and maxes out its greens when its base does."""
        after = tuple(change_after_s)
        if not horizon_s > 0:
            raise ConfigurationError(f"horizon_s must be > 0, got {horizon_s}")
        if not all(isinstance(a, (int, float)) and 0 <= a < horizon_s for a in after):
            raise ConfigurationError(f"change_after_s must be seconds in [0, horizon_s), got {list(after)}")
        if not rollout_timeout_s > 0:
            raise ConfigurationError(f"rollout_timeout_s must be > 0, got {rollout_timeout_s}")
        if objective not in OBJECTIVES:
            raise ConfigurationError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        if sight_m is not None and (
            isinstance(sight_m, bool) or not (isinstance(sight_m, int | float) and sight_m > 0)
        ):
            raise ConfigurationError(
                f"sight_m must be a distance > 0 in metres (or None: all), got {sight_m!r}"
            )
        if isinstance(end_charge_s, bool) or not (
            isinstance(end_charge_s, int | float) and end_charge_s >= 0
        ):
            raise ConfigurationError(f"end_charge_s must be seconds >= 0, got {end_charge_s!r}")
        self.objective, self.sight_m = objective, None if sight_m is None else float(sight_m)
        self.end_charge_s = float(end_charge_s)
        changes = tuple(sorted({float(a) for a in after}))
        self.horizon_s = float(horizon_s)
        self.rollout_timeout_s = float(rollout_timeout_s)
        self.base = base if base is not None else ActuatedController()
        if self.base.decision_s != self.decision_s or self.base.program != "agent":
            raise ConfigurationError(
                f"the base controller must decide every second through the agent; got {self.base.name!r}"
            )
        self.spec = ClairvoyantSpec(objective, self.sight_m, self.end_charge_s, changes, self.horizon_s)
        """The settings (without the base)."""
        self.name = self.spec.name + (f"-over-{self.base.name}" if self.base.name != "actuated" else "")
        """The spec's name, with the base when not the default
        (``clairvoyant-time-loss-sight-137.9m-at-0-5-10s-over-dqn``), so that variants can share one
        evaluation."""
        self.observation, self.max_out = self.base.observation, self.base.max_out
        self.plans: tuple[float | None, ...] = (None, *changes)
        """``None``: the base controller's actions; a number: keep, change that many seconds on. On a
        tie the earlier plan wins (the base first)."""
        self._rollout: _Rollout | None = None

    @classmethod
    def from_spec(cls, spec: ClairvoyantSpec, base: Controller | None = None) -> ClairvoyantController:
        """The planner of ``spec``, over ``base`` (default: the paper's actuated control; a spec
        ``over_trained`` needs the trained policy as ``base``)."""
        return cls(
            horizon_s=spec.horizon_s, change_after_s=spec.change_after_s, base=base,
            objective=spec.objective, sight_m=spec.sight_m, end_charge_s=spec.end_charge_s,
        )  # fmt: skip

    @staticmethod
    def refuse_unsupported(signals: int) -> None:
        """Raise `ConfigurationError` where the planner cannot run: on a scenario of ``signals``
        signals other than one, or on a system where it cannot fork the simulation (not Linux)."""
        if signals != 1:
            raise ConfigurationError(
                f"the clairvoyant planner controls one signal; this scenario has {signals}"
            )
        if not can_fork():
            raise ConfigurationError("the clairvoyant planner forks the simulation: it needs Linux")

    def check_scenario(self, scenario: Scenario) -> None:
        """Refuse, before any run, a scenario of several signals (or a system that cannot fork)."""
        self.refuse_unsupported(len(scenario.plans))

    def reset(self, context: ControllerContext) -> None:
        """Refuse a run the planner cannot make, and start a new episode."""
        self.refuse_unsupported(len(context.agents))
        if context.backend != "libsumo":
            raise ConfigurationError(
                "the clairvoyant planner forks the simulation in-process: run it on the libsumo backend, "
                f"not {context.backend!r}"
            )
        if context.duration_s is None:
            raise ConfigurationError("the clairvoyant planner needs the episode's duration_s in its context")
        self.context = context
        if self.objective == "time-loss" or self.sight_m is not None:
            self._require_sumo()  # fail here, not in every rollout
        self._in_sight = self._sight_lanes(context.agents[0]) if self.sight_m is not None else None
        self.base.reset(context)
        timings = context.timings
        self._longest_step_s = max(
            timings.yellow_s + timings.all_red_s + timings.min_green_s, self.decision_s
        )
        self._rollout = None
        self.plans_made = 0

    def act(self, observations, infos):
        """Where the signal may keep or change, roll every plan out and take the best one's first action."""
        if self._rollout is not None:  # a child: follow the plan until the window is over
            return _in_child(lambda: self._rollout_step(observations, infos))
        base_actions = self._base_actions(observations, infos)  # every step, so its timers stay current
        [(agent, info)] = infos.items()
        mask = info["action_mask"]
        if not (info["due"] and mask[KEEP] and mask[CHANGE]):
            return {agent: CHANGE if info["due"] and mask[CHANGE] and not mask[KEEP] else KEEP}
        if "true_queue_veh" not in info:
            raise ConfigurationError("the clairvoyant planner reads true queues: run it with measure=True")
        # Each window ends before the episode's last step, so that no child reaches the episode's end;
        # in the episode's last seconds (a horizon shorter than a change) the base controller decides.
        now = float(info["time_s"])
        horizon_s = min(self.horizon_s, self.context.duration_s - now - self._longest_step_s - 1)
        if horizon_s < self._longest_step_s:
            return {agent: base_actions[agent]}
        costs = self._fork_rollouts(now, now + horizon_s)
        if self._rollout is not None:  # this is a child, just forked
            return {agent: self._rollout.action(info, base_actions[agent])}
        self.plans_made += 1
        best = self.plans[int(np.argmin(costs))]
        return {agent: CHANGE if best == 0 else base_actions[agent] if best is None else KEEP}

    def _base_actions(self, observations, infos) -> dict[str, int]:
        """The base controller's actions as keep / change: its choice of another phase is a change."""
        actions = self.base.act(observations, infos)
        if getattr(self.base, "action", "keep-change") == "phase":
            return {a: int(action != int(infos[a]["phase"])) for a, action in actions.items()}
        return actions

    def _require_sumo(self) -> None:
        try:
            require_in_process()
        except SimulationError as exc:
            raise ConfigurationError(
                "the clairvoyant planner's time-loss objective and sight_m read the simulation "
                f"in-process: run it on the libsumo backend ({exc})"
            ) from None

    def _sight_lanes(self, tls_id: str) -> tuple[dict[str, float], frozenset[str]]:
        """Per incoming lane, the position from which a vehicle is in sight; the lanes past the stop bar."""
        links = signal_links(tls_id)
        start = {}
        for lane in dict.fromkeys(incoming for incoming, _, _ in links):
            length = lane_length(lane)
            if self.sight_m > length:
                raise ConfigurationError(
                    f"sight_m ({self.sight_m:g}) reaches beyond incoming lane {lane} of signal {tls_id} "
                    f"({length:.1f} m long)"
                )
            start[lane] = length - self.sight_m
        return start, frozenset(lane for _, out, via in links for lane in (out, via))

    def _rollout_step(self, observations, infos) -> dict[str, int]:
        base_actions = self._base_actions(observations, infos)
        [(agent, info)] = infos.items()
        if self._rollout.add_step(info):
            os.write(self._rollout.pipe, _COST.pack(self._rollout.cost()))
            os._exit(0)  # never return into the episode: its end would close the parent's files
        return {agent: self._rollout.action(info, base_actions[agent])}

    def _fork_rollouts(self, start_s: float, end_s: float) -> list[float]:
        children: list[tuple[int, int]] = []
        try:
            for plan in self.plans:
                read, write = os.pipe()
                pid = fork_in_process()
                if pid == 0:
                    _in_child(
                        functools.partial(self._become_child, plan, start_s, end_s, read, write, children)
                    )
                    return []
                os.close(write)
                children.append((pid, read))
            costs = [self._cost_of(read, start_s) for _, read in children]
        except BaseException:
            for pid, read in children:  # no child outlives a failed plan
                _end_child(pid, read, kill=True)
            raise
        for pid, read in children:
            _end_child(pid, read, kill=False)
        return costs

    def _become_child(self, plan, start_s, end_s, read, write, siblings) -> None:
        for number in (signal.SIGINT, signal.SIGTERM):  # end a child at once, without clean-up
            signal.signal(number, signal.SIG_DFL)
        os.close(read)
        for _, other in siblings:
            os.close(other)
        known = None
        if self._in_sight is not None:
            known = vehicles_within(*self._in_sight)
            remove_vehicles_except(known)
        meter = TimeLossMeter(self.context.agents[0], known) if self.objective == "time-loss" else None
        self._rollout = _Rollout(plan, start_s, end_s, write, known, meter, self.end_charge_s)

    def _cost_of(self, read: int, start_s: float) -> float:
        # the child writes its cost in one write of 8 bytes (at most PIPE_BUF: atomic), or none
        ready, _, _ = select.select([read], [], [], self.rollout_timeout_s)
        data = os.read(read, _COST.size) if ready else b""
        if len(data) != _COST.size:
            raise SimulationError(
                f"a rollout of the clairvoyant planner from {start_s:g} s failed or took longer than "
                f"{self.rollout_timeout_s:g} s"
            )
        return _COST.unpack(data)[0]


def _in_child(step):
    """Run ``step`` in a forked child; any error ends the child (exit status 1, no clean-up), so that it
    never unwinds into the episode that the parent still runs."""
    try:
        return step()
    except BaseException:  # noqa: BLE001 - the parent reports the failed rollout
        os._exit(1)


def _end_child(pid: int, read: int, kill: bool) -> None:
    """Close a child's pipe and reap it (``kill``: end it first, if it still runs)."""
    os.close(read)
    if kill:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
