"""The PettingZoo environment: every signalised node of a scenario is an agent.

This is the one module that wires the stages together (network -> simulation -> detectors ->
observation / reward -> signal controller); see `SignalParallelEnv` for the full spec.
"""

from __future__ import annotations

import numbers
import os
import tempfile
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from signal_marl.demand import DemandSchedule, resolve_demand, routes_xml
from signal_marl.detector_layout import write_detector_file
from signal_marl.detectors import LaneReadings, SensorBank
from signal_marl.env_config import ACTIONS, NETWORKS, EnvConfig, scenario_network
from signal_marl.errors import ActionError, ConfigurationError, EnvStateError, SimulationError
from signal_marl.faults import DetectorFault
from signal_marl.lane_demand import EdgeCounts, TripRouter, lane_volumes, route_counts
from signal_marl.network import (
    lane_counts,
    read_net,
    signal_topologies,
)
from signal_marl.observation import (
    LayoutEntry,
    build_observation,
    observation_layout,
    observation_space,
    reads_cells,
)
from signal_marl.registry import Scenario, spec
from signal_marl.rendering import RENDER_FPS, RENDER_MODES, SumoView
from signal_marl.rewards import TERM_KEYS, RewardInputs, get_reward, reward_terms
from signal_marl.signals import (
    MAX_HEADWAY_S,
    SignalController,
    SumoProgramFollower,
    check_plan_safety,
    green_log,
    write_actuated_programs,
)
from signal_marl.simulation import Simulation
from signal_marl.sumo_files import ROUTE_FILES_DEMAND, edge_volumes_veh_h

__all__ = ["ACTIONS", "NETWORKS", "EnvConfig", "SignalParallelEnv", "env", "parallel_env"]


class SignalParallelEnv(ParallelEnv):
    """Adaptive signal control over SUMO, one agent per signalised node (PettingZoo ``ParallelEnv``).

    Made by `parallel_env` (`env`: the AEC form; ``gymnasium.make``: one signal, see
    `signal_marl.gym_env`); times are the default `Timings`.

    ```python
    env = signal_marl.parallel_env("douglas-70th-v0", demand="evening")
    observations, infos = env.reset(seed=0)
    observations, rewards, terminations, truncations, infos = env.step({"C": 0})  # keep
    ```

    **Agents.** The scenario's traffic-light ids, sorted (``["C"]`` for ``douglas-70th-v0``).

    **Action.** ``Discrete(2)``: 0 keeps the current green for ``decision_s`` (3 s); 1 changes to the
    plan's next phase: yellow (4 s), all-red (1 s), then its minimum green (10 s), so the next decision
    comes 15 s later. ``action="phase"``: ``Discrete(p)``, the phase to serve next (the current one: a
    keep). The signal controller alone writes signal states: whatever the action, conflicting
    movements never share a green, yellow and all-red are always served and minimum green holds.

    **Decisions.** Each step runs to the next second at which any agent is due. An agent not due
    (mid-keep or mid-change) has ``infos[a]["due"] == 0``, an ``action_mask`` allowing keep only, a
    reward of 0 and its last decision's observation; its action is taken as keep. With
    ``Timings(max_out=True)`` a due agent whose green has run ``max_green_s`` may not keep (a keep is
    a change). With one agent every step is a decision, 3 s or 15 s long (the last may end sooner).
    ``due_agents_only=True`` leaves the agents not due out of the step's dicts and `agents`.

    **Observation.** ``Box(0, inf, float32)`` per agent, of size ``2n + p + 1`` for ``n`` incoming
    lanes and ``p`` phases (11 on the reference intersection); `signal_marl.observation` tables
    every layout, `observation_layout` gives an agent's slices:

    | entries | unit | meaning |
    |---|---|---|
    | ``[0, n)`` | s | per lane, mean advance-loop -> stop-bar travel time over the interval (see below) |
    | ``[n, 2n)`` | veh | per lane, queue: vehicles slower than 5 km/h between the loops |
    | ``[2n, 2n + p)`` | -- | the phase shown or being changed to, one-hot |
    | ``2n + p`` | s | elapsed green of that phase (0 in yellow / all-red) |

    The travel time is over the vehicles that reached the stop bar in the interval and (their time so
    far) those still between the loops; 0 with none. ``observation="extended"``, ``"timed"`` and ``"radar"``
    append presence, loop timers and zone counts. Readings come from detectors (``"detector"``:
    loops 137.9 m upstream and at the stop bar, a 55 m presence detector, lane-area detectors between
    them; see `DetectorLayout`) or ground truth (``sensors="oracle"``).
    `state` is the global state, for centralised critics.

    **Reward.** ``reward="paper"``, Tan et al.'s, over the agent's interval since its own previous
    decision: ``R = w1*sum(L) + w2*sum(D) + w3*sum(F)*C**counter + w4*sum(S)`` over its incoming lanes
    (queue, delay ratio, discharged and stuck vehicles; ``counter``: decisions past the recommended
    60 s maximum green) with `PaperWeights` (-1, -0.5, 2, -1; C = 0.9). Others:
    `signal_marl.rewards`, `signal_marl.register_reward`.

    **Infos** (numeric, keys fixed from ``reset`` on): ``time_s``, ``due``, ``phase``,
    ``elapsed_green_s``, ``counter``, ``action_mask`` (int8), the paper's terms ``queue_veh``,
    ``delay_ratio``, ``discharged_veh``, ``stuck_veh``, ``penalty``; per lane ``in_zone_veh`` (now),
    ``presence_veh`` (at the last decision; not with ``presence_detector=False``), with
    ``measure=True`` ``true_queue_veh`` and, with ``diagnostics``, each detector's flags
    (``advance_diagnostic``, ``stopbar_diagnostic``, ``queue_diagnostic``, ``presence_diagnostic``).

    **Detector faults.** ``faults=(DetectorFault(...), ...)`` makes detectors fail (stuck off or on,
    chatter, count noise, dropped or delayed readings; `signal_marl.faults`) between SUMO and
    every reading above; ground truth (``true_queue_veh``, `pending_vehicles`, SUMO's trip
    outputs) is untouched, and the same seed draws the same faults.

    **Start and end.** ``reset`` starts SUMO, shows phase 0 and serves its minimum green: the first
    observation is at t = 10 s, every agent due. The episode lasts the demand's duration (an hour per
    volume-table hour, the SUMO files' window) or ``duration_s``; then every agent is truncated, with
    fresh readings, its interval's reward and ``due == 0``. Nothing terminates. SUMO stays open (for
    `pending_vehicles`) until ``reset`` or ``close``. The default backend, libsumo, runs one
    simulation per process: close an environment before starting another, or use ``backend="traci"``
    (PettingZoo's ``parallel_seed_test`` runs two side by side: it passes with ``"traci"``).

    **Arguments.** `EnvConfig`. **Version history.** v0: initial release.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "signal_marl_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(self, scenario: Scenario, config: EnvConfig | None = None) -> None:
        self.scenario = scenario
        self.config = config = config or EnvConfig()
        self.render_mode = config.render_mode
        self.timings = config.timings or scenario.timings
        layout = config.layout or scenario.layout
        files = scenario.files
        self._demand = config.demand or scenario.default_demand
        self._net_file, self._volumes, derived = scenario_network(scenario, config)
        net = read_net(self._net_file)
        topology = signal_topologies(net)
        self._lane_counts = lane_counts(net)
        missing = [p.tls_id for p in scenario.plans if p.tls_id not in topology]
        if missing:
            raise ConfigurationError(f"signal plans name traffic lights {missing} absent from the network")
        self._topologies = [topology[p.tls_id] for p in scenario.plans]
        controller_type = SumoProgramFollower if config.program == "sumo-actuated" else SignalController
        self._controllers: dict[str, SignalController] = {}
        for plan, topo in zip(scenario.plans, self._topologies, strict=True):
            links: list[tuple[str, str] | None] = [None] * topo.num_link_indices
            for link in topo.links:
                links[link.index] = links[link.index] or (link.in_edge, link.out_edge)
            controller = controller_type(plan, self.timings, links)
            check_plan_safety(controller, topo)
            self._controllers[plan.tls_id] = controller
        cells = reads_cells(config.observation)  # declared only where read: SUMO updates each one every step
        self._sensors = SensorBank(
            self._topologies, layout, config.sensors, config.presence_detector, cells, config.faults,
            config.diagnostics,
        )  # fmt: skip
        self._detector_file = write_detector_file(
            derived, self._topologies, layout, config.presence_detector, cells
        )
        self._additional_files = [*(files.additional_files if files else ()), self._detector_file]
        if config.program == "sumo-actuated":
            speed = min(s for t in self._topologies for s in t.lane_speed_m_s.values())
            self._additional_files.append(
                write_actuated_programs(
                    derived,
                    list(self._controllers.values()),
                    detector_gap_s=layout.presence_m / speed,
                    max_gap_s=MAX_HEADWAY_S,
                )
            )
        self._reward_fn = get_reward(config.reward)
        incoming = {lane for t in self._topologies for lane in t.in_lanes}  # exits that feed a signal:
        self._downstream = {t.tls_id: [ln for ln in t.out_lanes if ln in incoming] for t in self._topologies}
        self.possible_agents = sorted(self._controllers)
        self._observation_spaces = {
            a: observation_space(len(t.in_lanes), self._controllers[t.tls_id].num_phases, config.observation)
            for a, t in zip([p.tls_id for p in scenario.plans], self._topologies, strict=True)
        }
        sizes = [
            self._observation_spaces[a].shape[0] + self._controllers[a].status(0).size
            for a in self._controllers
        ]
        self.state_space = spaces.Box(low=0.0, high=np.inf, shape=(sum(sizes),), dtype=np.float32)
        """The space of `state`."""
        self._last_obs: dict[str, np.ndarray] = {}  # every agent's observation at the last step
        self._choose_phase = config.action == "phase"
        self._action_spaces = {
            a: spaces.Discrete(self._controllers[a].num_phases if self._choose_phase else 2)
            for a in self.possible_agents
        }
        self._sim = Simulation(config.backend, gui=config.render_mode == "human")
        self.view = SumoView(self._sim)
        """A read-only view of the run: frames, geometry, signal states, listeners every second."""
        self._queue_log: list[list[int]] = []  # with measure=True: every second's true queue per lane
        self._step_start_s = 0
        self._rng: np.random.Generator | None = None
        # the route folder; TemporaryDirectory also removes it if the env is collected or the
        # interpreter exits unclosed
        self._routes: tempfile.TemporaryDirectory | None = None
        self.agents: list[str] = []
        self._ready = self._failed = False
        self.schedule: DemandSchedule | None = None
        self._file_volumes: list[EdgeCounts] | None = None
        self._trip_route = TripRouter(net) if files is not None else None  # routes the files' trips
        self.sumo_seed: int | None = None
        """The seed SUMO was started with at the last reset (drawn from the env's seed)."""

    # -- spaces ---------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation ``Box`` (the same object at every call)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """The agent's ``Discrete`` action space (the same object at every call)."""
        return self._action_spaces[agent]

    @property
    def net_file(self) -> Path:
        """The built ``.net.xml`` this environment simulates."""
        return self._net_file

    @property
    def detector_file(self) -> Path:
        """The SUMO additional file declaring this environment's detectors."""
        return self._detector_file

    @property
    def duration_s(self) -> int:
        """The episode's simulated length (set at ``reset``: the demand's, or ``duration_s``)."""
        if self.schedule is None:
            raise EnvStateError("call reset() first: the episode's length is set at reset")
        return self._end_s

    @property
    def route_file(self) -> Path:
        """The episode's SUMO route file, in a temporary folder that ``close()`` removes (a scenario
        of SUMO files writes none: it simulates ``scenario.files.route_files``)."""
        if self._routes is None:
            raise EnvStateError("call reset() first: the routes are written at reset")
        return Path(self._routes.name) / "routes.rou.xml"

    def observation_layout(self, agent: str) -> list[LayoutEntry]:
        """What each entry of ``agent``'s observation is: its blocks in order, each with its entries'
        slice, unit, and the lanes (per-lane blocks, in observation order) or phases it covers, so a
        learner can pad, group or align heterogeneous agents."""
        if agent not in self._controllers:
            raise ConfigurationError(f"unknown agent {agent!r}; agents: {self.possible_agents}")
        plan = self._controllers[agent].plan
        return observation_layout(
            self._sensor_lanes(agent), [phase.name for phase in plan.phases], self.config.observation
        )

    @property
    def phase_cycle(self) -> dict[str, tuple[int, ...]]:
        """Per agent, the phases a cycle of its plan runs through, in order (``SignalPlan.cycle``)."""
        return {agent: self._controllers[agent].plan.phase_cycle for agent in self.possible_agents}

    @property
    def phase_green_s(self) -> dict[str, tuple[float | None, ...]]:
        """Per agent and phase, its green time in the plan's own fixed-time program (``None``: none)."""
        return {
            agent: tuple(p.green_s for p in self._controllers[agent].plan.phases)
            for agent in self.possible_agents
        }

    @property
    def advance_m(self) -> dict[str, tuple[float, ...]]:
        """Per agent and incoming lane (in observation order), how far upstream of the stop bar its
        advance loop lies: the layout's distance, or less where the road begins closer (the loop is
        then at the road's start)."""
        return {
            agent: tuple(float(d) for d in self._sensors.advance_m[self._sensors.slices[agent]])
            for agent in self.possible_agents
        }

    @property
    def sensor_lanes(self) -> dict[str, list[str]]:
        """Per agent, its incoming lanes in observation order."""
        return {agent: self._sensor_lanes(agent) for agent in self.possible_agents}

    @property
    def phase_lanes(self) -> dict[str, tuple[tuple[int, ...], ...]]:
        """Per agent and phase, the indices (into the agent's lanes) of the lanes that phase serves: those
        with a movement green (protected or permissive) in it."""
        result = {}
        for plan, topology in zip(self.scenario.plans, self._topologies, strict=True):
            lanes = list(topology.in_lanes)
            states = self._controllers[plan.tls_id].green_states
            result[plan.tls_id] = tuple(
                tuple(
                    sorted(
                        {lanes.index(link.in_lane) for link in topology.links if state[link.index] in "Gg"}
                    )
                )
                for state in states
            )
        return result

    @property
    def lane_travel_s(self) -> dict[str, tuple[float, ...]]:
        """Per agent and incoming lane (in observation order), its free-flow travel time: length / speed."""
        result = {}
        for plan, topology in zip(self.scenario.plans, self._topologies, strict=True):
            lanes = self._sensor_lanes(plan.tls_id)
            result[plan.tls_id] = tuple(
                topology.lane_length_m[lane] / topology.lane_speed_m_s[lane] for lane in lanes
            )
        return result

    @property
    def active_faults(self) -> tuple[DetectorFault, ...]:
        """The ``faults`` active in this episode (each drawn at ``reset`` with its ``probability``)."""
        return self._sensors.active_faults

    @property
    def time_s(self) -> int:
        """Current simulated time."""
        return self._sim.time_s

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode: its demand and SUMO's seed are drawn from ``seed`` (the same seed, the
        same run); ``None`` goes on with the environment's generator. ``options`` is not read."""
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
                raise ConfigurationError(f"seed must be a non-negative integer or None, got {seed!r}")
            self._rng = np.random.default_rng(int(seed))
        elif self._rng is None:
            self._rng = np.random.default_rng()
        scenario, files = self.scenario, self.scenario.files
        if files is None:
            self.schedule = resolve_demand(
                self._demand, self._volumes, scenario.periods, [r.name for r in scenario.routes],
                self._rng, self.config.train_range_veh_h or scenario.train_range_veh_h,
            )  # fmt: skip
            demand_s = self.schedule.duration_s
        else:
            self.schedule = DemandSchedule(ROUTE_FILES_DEMAND, ())
            demand_s = files.duration_s
        self.sumo_seed = sumo_seed = int(self._rng.integers(0, 2**31 - 1))
        if self._routes is None:
            self._routes = tempfile.TemporaryDirectory(
                prefix="signal_marl-routes-", dir=self.config.temporary_dir, ignore_cleanup_errors=True
            )
        if files is None:
            route_files = [self.route_file]
            self.route_file.write_text(routes_xml(self.schedule, scenario.routes, self._lane_counts))
        else:
            route_files = list(files.route_files)
        self._ready = self._failed = False
        self._sim.start(
            self._net_file, route_files, self._additional_files, sumo_seed,
            self.config.output_dir, self.config.max_insertion_delay_s, self.config.temporary_dir,
            begin_s=files.begin_s if files else 0, extra_args=files.sumo_args() if files else (),
        )  # fmt: skip
        self._sensors.reset(self._sim, self._rng.spawn(1)[0])  # a stream apart: faults never move traffic
        self._queue_log = []
        for controller in self._controllers.values():
            controller.reset(0)
        self._previous: dict[str, LaneReadings | None] = dict.fromkeys(self.possible_agents)
        self._end_s = min(demand_s, self.config.duration_s or demand_s)
        self._advance_to(self._next_decision_s())
        observations, rewards, infos = self._observe()
        self._last_obs = {a: o.copy() for a, o in observations.items()}  # kept apart from the caller's
        self._ready = True
        observations, _, _, _, infos = self._present(observations, rewards, infos, done=False)
        return observations, infos

    def step(self, actions: dict[str, Any]):
        """Apply the due agents' decisions and run to the next second an agent is due (see the spec)."""
        if self._failed:
            raise EnvStateError("the simulation failed during the last step; call reset() to start again")
        if not self._ready:
            raise EnvStateError("call reset() before step()")
        if not self.agents:
            raise EnvStateError("the episode has ended; call reset() to start a new one")
        decided = self._validate(actions)
        now = self._sim.time_s
        for agent, action in decided.items():
            controller = self._controllers[agent]
            if controller.is_due(now):
                if self._choose_phase:
                    controller.choose(now, action)
                else:
                    controller.decide(now, action)
        try:
            self._advance_to(self._next_decision_s())
        except SimulationError:
            self._failed, self._ready, self.agents = True, False, []
            raise
        observations, rewards, infos = self._observe()
        self._last_obs = {a: o.copy() for a, o in observations.items()}  # kept apart from the caller's
        return self._present(observations, rewards, infos, done=self._sim.time_s >= self._end_s)

    def _present(self, observations: dict, rewards: dict, infos: dict, done: bool) -> tuple[dict, ...]:
        """The step's five dicts (with ``due_agents_only``, the due agents'), ``agents`` who acts next."""
        shown = list(self.possible_agents)
        if self.config.due_agents_only and not done:
            shown = [a for a in shown if infos[a]["due"]]
        self.agents = [] if done else shown
        terminations = dict.fromkeys(shown, False)
        truncations = dict.fromkeys(shown, done)
        observations, rewards, infos = ({a: d[a] for a in shown} for d in (observations, rewards, infos))
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state, for centralised critics and mixers (MAPPO, QMIX): agent by agent, in
        ``possible_agents`` order, the agent's observation at this step (a not-due agent's is its last
        decision's, as ``step`` gives it), then its signal now in ``p + 3`` entries
        (`status`): the phase one-hot, the seconds of
        green served, 1 in yellow / all-red (else 0) and the seconds to its next decision (0 when
        due). ``float32``, in `state_space`; from ``reset`` on (at the end, the last step's)."""
        if not self._last_obs:
            raise EnvStateError("call reset() first: the state is the running episode's")
        now = self._sim.time_s
        parts = []
        for agent in self.possible_agents:
            parts += [self._last_obs[agent], self._controllers[agent].status(now)]
        return np.concatenate(parts)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``, the run now as an ``(H, W, 3)`` uint8 frame (the same
        shape every call); ``None`` otherwise (``"human"``: sumo-gui shows every second itself)."""
        self._require_simulation()
        return self.view.frame() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """End SUMO and remove the episode's temporary files (an environment can be reset again)."""
        self._sim.close()
        self._ready = False
        self.agents = []
        if self._routes is not None:
            self._routes.cleanup()
            self._routes = None

    @property
    def downstream_lanes(self) -> dict[str, tuple[tuple[str, int] | None, ...]]:
        """Per agent and incoming lane, the ``(agent, lane index)`` its exit lane feeds, if signalised."""
        where = {lane: (a, i) for a in self.possible_agents for i, lane in enumerate(self._sensor_lanes(a))}
        exits = self._sensors.exit_lanes
        return {
            a: tuple(where.get(exits[k]) for k in range(len(exits))[self._sensors.slices[a]])
            for a in self.possible_agents
        }

    def lane_volumes_veh_h(self) -> dict[str, np.ndarray]:
        """Per agent, the current episode's demand per hour block and incoming lane (veh/h): each
        movement's volume (from the lane's edge to an edge it turns into) shared by the edge's lanes
        that serve it; what the routes do not say of (a trip's unrouted stretch) shared by all lanes."""
        if self.schedule is None:
            raise EnvStateError("call reset() first: the demand is drawn at reset")
        files = self.scenario.files
        if files is None:
            blocks = route_counts(self.schedule, self.scenario.routes)
        else:
            if self._file_volumes is None:
                self._file_volumes = edge_volumes_veh_h(
                    files.route_files, files.begin_s, files.end_s, self._trip_route
                )
            blocks = self._file_volumes
        return {
            plan.tls_id: lane_volumes(blocks, topology, self._sensor_lanes(plan.tls_id), self._lane_counts)
            for plan, topology in zip(self.scenario.plans, self._topologies, strict=True)
        }

    # -- measurement (ground truth for evaluation; agents never see it) ---------------------------
    def pending_vehicles(self) -> dict[str, float]:
        """Vehicles demanded but not yet inserted, with how long each has waited to enter (s)."""
        self._require_simulation()
        return self._sim.pending_vehicle_delays()

    @property
    def green_log(self) -> list[dict[str, Any]]:
        """Every completed green of the episode: agent, phase index, phase group, start and end (s)."""
        return green_log(self._controllers)

    @property
    def queue_log(self) -> dict[str, np.ndarray]:
        """With ``measure=True``: per agent, the true queue (halting vehicles) on each of its incoming
        lanes at every simulated second since ``reset`` (the minimum green ``reset`` serves too),
        shape ``(seconds, lanes)``."""
        if not self.config.measure:
            raise EnvStateError("the queue log is kept only with measure=True")
        log = np.array(self._queue_log, dtype=np.int32).reshape(-1, len(self._sensors.lanes))
        return {a: log[:, self._sensors.slices[a]] for a in self.possible_agents}

    @property
    def phase_groups(self) -> dict[str, tuple[str, ...]]:
        """Per agent, the direction group of each phase (``("WE", "NS")`` for the reference plan)."""
        return {a: c.plan.groups for a, c in self._controllers.items()}

    def _require_simulation(self) -> None:
        if not self._sim.running:
            raise EnvStateError("no simulation is running: call reset() first")

    # -- internals ------------------------------------------------------------------------------
    def _validate(self, actions: dict[str, Any]) -> dict[str, int]:
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        # with due_agents_only, an action for an agent not due (one TorchRL sends) is taken as keep
        allowed = self.possible_agents if self.config.due_agents_only else self.agents
        unknown = sorted(set(actions) - set(allowed), key=str)
        missing = sorted(set(self.agents) - set(actions))
        if unknown or missing:
            wanted = "every agent due" if self.config.due_agents_only else "exactly the live agents"
            raise ActionError(
                f"actions must have {wanted}: {self.agents}; unknown: {unknown}, missing: {missing}"
            )
        decided = {}
        for agent, action in actions.items():
            value = np.asarray(action)
            valid = self._action_spaces[agent].n
            if value.size != 1 or not np.issubdtype(value.dtype, np.integer) or not 0 <= value.item() < valid:
                meaning = f"a phase, 0 to {valid - 1}" if self._choose_phase else "0 (keep) or 1 (change)"
                raise ActionError(f"action for agent {agent!r} must be {meaning}, got {action!r}")
            decided[agent] = int(value.item())
        return decided

    def _next_decision_s(self) -> int:
        return min(min(c.next_decision_s for c in self._controllers.values()), self._end_s)

    def _advance_to(self, target_s: int) -> None:
        sim, sensors, controllers = self._sim, self._sensors, self._controllers.values()
        measure, lanes, log = self.config.measure, self._sensors.lanes, self._queue_log
        listeners = self.view.listeners
        self._step_start_s = sim.time_s
        with sim.guard():
            while sim.time_s < target_s:
                for controller in controllers:
                    controller.apply(sim.time_s, sim)
                sim.step()
                sensors.sample()
                if measure:
                    log.append(sim.lane_halting(lanes))
                for listener in listeners:
                    listener()

    def _observe(self):
        now = self._sim.time_s
        final = now >= self._end_s
        taken: dict[str, LaneReadings] = {}
        for agent in self.possible_agents:
            if final or self._controllers[agent].is_due(now):
                taken[agent] = self._sensors.take(agent, now)
        observations, rewards, infos = {}, {}, {}
        for agent in self.possible_agents:
            controller = self._controllers[agent]
            info = {"time_s": float(now), "due": 0.0, "phase": float(controller.phase),
                    "elapsed_green_s": float(controller.elapsed_green_s(now)),
                    "counter": float(controller.counter), **dict.fromkeys(TERM_KEYS, 0.0),
                    "in_zone_veh": self._sensors.current_in_zone(agent).astype(np.float32),
                    **self._sensors.diagnostics(agent, now), **self._truth(agent)}  # fmt: skip
            reward = 0.0
            readings = taken.get(agent)
            if readings is None:
                observations[agent] = self._last_obs[agent]  # the environment keeps a copy (see step)
            else:
                counter = controller.mark_decision(now)
                downstream = self._sensors.current_queue(self._downstream[agent])
                inputs = RewardInputs(
                    readings, self._previous[agent], counter, downstream, self.config.weights
                )
                reward = float(self._reward_fn(inputs))
                info.update(reward_terms(inputs))
                info["counter"] = float(counter)
                info["due"] = float(controller.is_due(now) and not final)
                self._previous[agent] = readings
                observations[agent] = build_observation(
                    readings,
                    controller.phase,
                    controller.num_phases,
                    controller.elapsed_green_s(now),
                    self.config.observation,
                )
            info.update(self._presence(agent))  # the readings of its last decision (this one, if due)
            info["action_mask"] = controller.action_mask(now, bool(info["due"]), self._choose_phase)
            rewards[agent] = reward
            infos[agent] = info
        return observations, rewards, infos

    def _presence(self, agent: str) -> dict[str, np.ndarray]:
        """With the presence detector: the vehicles on it per lane at the agent's last decision."""
        if not self.config.presence_detector:
            return {}
        previous = self._previous[agent]
        if previous is None:  # before the first decision's readings (keys are fixed from reset on)
            return {"presence_veh": np.zeros(len(self._sensor_lanes(agent)), dtype=np.float32)}
        return {"presence_veh": previous.presence.astype(np.float32)}

    def _truth(self, agent: str) -> dict[str, np.ndarray]:
        """With ``measure=True``: the true queue per lane, averaged over the step just simulated."""
        if not self.config.measure:
            return {}
        seconds = self._sim.time_s - self._step_start_s  # the step's rows are the log's last ones
        step = np.array(self._queue_log[len(self._queue_log) - seconds :], dtype=np.int64)
        totals = step.reshape(-1, len(self._sensors.lanes))[:, self._sensors.slices[agent]].sum(axis=0)
        return {"true_queue_veh": np.array(totals, dtype=np.float32) / max(seconds, 1)}

    def _sensor_lanes(self, agent: str) -> list[str]:
        return self._sensors.lanes[self._sensors.slices[agent]]


def parallel_env(scenario_id: str | os.PathLike | Scenario, **overrides: Any) -> SignalParallelEnv:
    """The PettingZoo ``ParallelEnv`` of a scenario (its spec: `SignalParallelEnv`).

    Args:
        scenario_id: a registered id (`pprint_registry` lists them), the path of a
            ``.sumocfg``, or a `Scenario`.
        **overrides: `EnvConfig` fields, such as ``demand="evening"`` or ``duration_s=600``.
    """
    scenario = spec(scenario_id)
    return SignalParallelEnv(scenario, EnvConfig.from_overrides(overrides))


def env(scenario_id: str | os.PathLike | Scenario, **overrides: Any):
    """The AEC form of `parallel_env` (agents act in turn; the step runs once all have acted)."""
    if overrides.get("due_agents_only"):
        raise ConfigurationError("due_agents_only is for parallel_env: in the AEC form agents act in turn")
    return parallel_to_aec(parallel_env(scenario_id, **overrides))
