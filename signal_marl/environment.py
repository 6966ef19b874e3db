"""The PettingZoo environment: every signalised node of a scenario is an agent.

This is the one module that wires the stages together (network -> simulation -> detectors ->
observation / reward -> signal controller); see :class:`SignalParallelEnv` for the full spec.
"""

from __future__ import annotations

import itertools
import math
import numbers
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from signal_marl.demand import TRAIN, DemandSchedule, demand_names, load_volumes, resolve_demand, routes_xml
from signal_marl.detectors import SENSOR_MODES, DetectorLayout, LaneReadings, SensorBank, write_detector_file
from signal_marl.errors import ActionError, ConfigurationError, EnvStateError, SimulationError, closest_hint
from signal_marl.network import (
    build_network,
    imported_folder,
    lane_counts,
    networks_root,
    read_net,
    signal_topologies,
)
from signal_marl.observation import (
    OBSERVATIONS,
    LayoutEntry,
    build_observation,
    observation_layout,
    observation_space,
    reads_cells,
    reads_presence,
)
from signal_marl.registry import Scenario, spec
from signal_marl.rendering import RENDER_FPS, RENDER_MODES, SumoView, check_render_mode
from signal_marl.rewards import TERM_KEYS, PaperWeights, RewardInputs, get_reward, reward_names, reward_terms
from signal_marl.signals import (
    MAX_HEADWAY_S,
    PROGRAMS,
    SignalController,
    SumoProgramFollower,
    Timings,
    check_plan_safety,
    write_actuated_programs,
)
from signal_marl.simulation import BACKENDS, Simulation
from signal_marl.sumo_files import ROUTE_FILES_DEMAND, edge_volumes_veh_h

NETWORKS = ("full", "training")
ACTIONS = ("keep-change", "phase")


def _check_whole_or_none(name: str, value: object, minimum: int) -> None:
    if value is not None and (
        isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum
    ):
        raise ConfigurationError(f"{name} must be a whole number >= {minimum} or None, got {value!r}")


@dataclass(frozen=True)
class EnvConfig:
    """Overrides accepted by :func:`parallel_env` and :func:`env` (``None`` = the scenario's own)."""

    demand: str | None = None
    """``"train"`` (each direction U(135, 2400) veh/h, drawn per episode from the seed),
    ``"train-hours"`` (an hour of the volume table drawn per episode, each direction scaled by
    U(0.75, 1.25)), a period
    (``"morning"``, ``"midday"``, ``"evening"``) or one hour of the volume table (``"1700"``);
    ``"routes"`` for a scenario built from SUMO files (its route files over its time window).
    ``None``: the scenario's default (``"train"``, or ``"routes"``)."""
    duration_s: int | None = None
    """End every episode after this many simulated seconds (``None``: the demand's whole length, one
    hour per volume-table hour or the SUMO files' window), for short runs and API checks."""
    reward: str = "paper"
    observation: str = "paper"
    """``"paper"`` (the paper's state), ``"extended"`` (also presence and vehicles in the zone per
    lane), ``"timed"`` (also the advance loop's gap and the oldest wait per lane) or ``"radar"``
    (``extended`` and the vehicles on six zones between the loops per lane); see
    :mod:`signal_marl.observation`."""
    sensors: str = "detector"
    """``"detector"`` (induction loops and lane-area detectors) or ``"oracle"`` (ground truth)."""
    backend: str = "libsumo"
    network: str = "full"
    """``"full"`` (the scenario's network) or ``"training"`` (its cheaper training network, with
    approaches trimmed beyond the detectors; the full one if the scenario defines none)."""
    timings: Timings | None = None
    layout: DetectorLayout | None = None
    weights: PaperWeights = field(default_factory=PaperWeights)
    action: str = "keep-change"
    """``"keep-change"`` (the paper's ``Discrete(2)``: keep the phase, or change to the next one) or
    ``"phase"`` (``Discrete(p)``: the next green phase; the current one keeps it)."""
    program: str = "agent"
    """``"agent"``: the agents drive the signals; ``"sumo-actuated"``: SUMO's own actuated program
    does (min / max green from ``timings``; its loops 43.2 m upstream, 3.5 s max gap) and the agents
    only observe (their action mask allows keep only)."""
    output_dir: Path | None = None
    """If set, SUMO writes ``tripinfo.xml`` and ``statistics.xml`` there when the run closes."""
    temporary_dir: Path | None = None
    """Where the run's temporary files go (each episode's routes, SUMO's log; removed on close):
    ``None``, the system's temporary folder. A process that may be killed outright can be pointed at a
    folder its parent removes."""
    train_range_veh_h: tuple[float, float] | None = None
    """Range of the training sampler's uniform volume draw (``None``: the scenario's, U(135, 2400))."""
    max_insertion_delay_s: int | None = None
    """Drop vehicles that wait this long to enter the network (it is full to its edge). ``None`` keeps
    them all, as evaluation must; training may set it, since such vehicles are beyond every sensor
    and simulating their insertion attempts is costly under heavy demand."""
    presence_detector: bool = True
    """Declare the 55 m stop-bar presence detectors. Without them infos carry no ``presence_veh``
    (which the actuated controllers and the ``extended`` observation read) and SUMO's step is a few
    per cent cheaper; nothing else changes (detectors never move a vehicle)."""
    measure: bool = False
    """Also read the true queue of every incoming lane each second (for evaluation, slower): infos then
    carry ``true_queue_veh``, the per-lane mean over the step just taken, and
    :attr:`SignalParallelEnv.queue_log` holds every second's."""
    render_mode: str | None = None
    """``None``; ``"rgb_array"``: ``render()`` returns the run now as an ``(H, W, 3)`` uint8 frame
    (:mod:`signal_marl.rendering`; no display needed); ``"human"``: sumo-gui shows the run in a
    window, driven over traci whatever the ``backend`` (needs a display)."""

    def __post_init__(self) -> None:
        if self.demand is not None and not isinstance(self.demand, str):
            raise ConfigurationError(f"demand must be a string or None, got {self.demand!r}")
        _check_whole_or_none("duration_s", self.duration_s, 1)
        if self.reward not in reward_names():
            raise ConfigurationError(f"unknown reward {self.reward!r}; valid: {reward_names()}")
        if self.observation not in OBSERVATIONS:
            raise ConfigurationError(f"observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if self.sensors not in SENSOR_MODES:
            raise ConfigurationError(f"sensors must be one of {SENSOR_MODES}, got {self.sensors!r}")
        if self.backend not in BACKENDS:
            raise ConfigurationError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.network not in NETWORKS:
            raise ConfigurationError(f"network must be one of {NETWORKS}, got {self.network!r}")
        if self.train_range_veh_h is not None:
            try:
                low, high = (float(v) for v in self.train_range_veh_h)
            except (TypeError, ValueError):
                raise ConfigurationError(
                    f"train_range_veh_h must be (low, high) in veh/h, got {self.train_range_veh_h!r}"
                ) from None
            if not 0 <= low <= high or not math.isfinite(high):
                raise ConfigurationError(
                    f"train_range_veh_h must satisfy 0 <= low <= high, got {(low, high)}"
                )
            if self.demand not in (None, TRAIN):
                raise ConfigurationError(
                    f"train_range_veh_h sets the range of the {TRAIN!r} demand's draws; demand "
                    f"{self.demand!r} draws none: leave it out, or use demand={TRAIN!r}"
                )
        for name in ("presence_detector", "measure"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigurationError(f"{name} must be True or False, got {getattr(self, name)!r}")
        for name in ("output_dir", "temporary_dir"):
            folder = getattr(self, name)
            if folder is not None and not isinstance(folder, str | os.PathLike):
                raise ConfigurationError(f"{name} must be a folder path or None, got {folder!r}")
        if self.temporary_dir is not None and not Path(self.temporary_dir).is_dir():
            raise ConfigurationError(
                f"temporary_dir {self.temporary_dir} is not a folder: create it first, or leave it out "
                "for the system's temporary folder"
            )
        _check_whole_or_none("max_insertion_delay_s", self.max_insertion_delay_s, 0)
        check_render_mode(self.render_mode)
        if reads_presence(self.observation) and not self.presence_detector:
            raise ConfigurationError(
                f"the {self.observation} observation reads the presence detector: it needs "
                "presence_detector=True"
            )
        if self.program not in PROGRAMS:
            raise ConfigurationError(f"program must be one of {PROGRAMS}, got {self.program!r}")
        if self.action not in ACTIONS:
            raise ConfigurationError(f"action must be one of {ACTIONS}, got {self.action!r}")
        if not isinstance(self.weights, PaperWeights):
            raise ConfigurationError(f"weights must be a PaperWeights, got {self.weights!r}")
        for name, kind in (("timings", Timings), ("layout", DetectorLayout)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise ConfigurationError(f"{name} must be a {kind.__name__}, got {value!r}")

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any]) -> EnvConfig:
        valid = [f.name for f in fields(cls)]
        for name in overrides:
            if name not in valid:
                hint = closest_hint(name, valid)
                raise ConfigurationError(f"unknown override {name!r}.{hint} Valid overrides: {valid}")
        return cls(**overrides)


class SignalParallelEnv(ParallelEnv):
    """Adaptive signal control over SUMO, one agent per signalised node (PettingZoo ``ParallelEnv``).

    **Agents.** The traffic-light ids of the scenario, sorted (``["C"]`` for ``douglas-70th-v0``).

    **Action.** ``Discrete(2)``: 0 keeps the current phase for ``decision_s`` (3 s); 1 changes to the
    next phase of the plan: yellow (4 s), all-red (1 s), then the next phase's minimum green (10 s), so
    the agent's next decision comes 15 s later.

    **Timing of decisions.** The environment advances to the next second at which any agent is due.
    Agents that are not due (mid-transition or mid-keep) get ``infos[a]["action_mask"] == [1, 0]``,
    ``infos[a]["due"] == 0``, a reward of 0 and their observation from their last decision; whatever
    action they are sent is taken as *keep* (no effect). With ``Timings(max_out=True)`` a due agent
    whose green has run ``max_green_s`` gets ``[0, 1]``: a keep is taken as a change. A due agent's
    reward covers its whole interval since its own previous decision. With one agent every step is
    exactly 3 s or 15 s (the last one may be cut short by the episode's end).

    **Observation.** A ``Box`` per agent, see :mod:`signal_marl.observation`: per incoming lane the
    mean advance -> stop-bar travel time (s) and queue (veh), then the one-hot phase and the elapsed
    green (s); ``observation="extended"`` adds per lane the vehicles on the presence detector and
    between the loops, ``"timed"`` also the seconds since the advance loop last counted a vehicle and
    since the oldest vehicle between the loops passed it, ``"radar"`` (after ``"extended"``'s) the
    vehicles on each of six 23 m zones from the stop bar to the advance loop. Readings come from detectors
    (``sensors="detector"``) or ground truth (``"oracle"``).

    **Reward.** ``reward="paper"`` (default): the paper's multi-goal reward; ``"queue"``,
    ``"wait-change"``, ``"pressure"``, ``"paper-time-weighted"``, ``"halting-time"``, ``"time-loss"``
    or any name added by :func:`signal_marl.register_reward`. The paper's terms are in every info:
    ``queue_veh``, ``delay_ratio``, ``discharged_veh``, ``stuck_veh``, ``penalty``; with ``time_s``,
    ``due``, ``phase``, ``elapsed_green_s``, ``counter``, ``action_mask``, ``in_zone_veh`` (per lane,
    the vehicles between the loops now, at every step whether the agent is due or not) and (unless
    ``presence_detector=False``) ``presence_veh``. Keys are fixed from ``reset`` on.

    **Episode end.** The demand's duration (one hour per volume-table hour); all agents are then
    truncated. At that last step every agent gets fresh readings and the reward of its interval
    since its own previous decision, with ``due == 0`` (no decision follows). No termination
    otherwise. SUMO stays open (for :meth:`pending_vehicles`) until
    ``reset`` or ``close``.

    **Start.** ``reset`` starts SUMO, shows phase 0's green and runs its minimum green, so the first
    observation is at t = 10 s with every agent due.

    **Arguments.** See :class:`EnvConfig`. **Version history.** v0: initial release.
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
        if files is not None:
            self._net_file = files.net_file
            self._volumes = None
            if self._demand != ROUTE_FILES_DEMAND:
                raise ConfigurationError(
                    f"unknown demand {self._demand!r}; {scenario.id} runs its own route files: "
                    f"valid: {[ROUTE_FILES_DEMAND]}"
                )
            if config.train_range_veh_h is not None:
                raise ConfigurationError(f"train_range_veh_h: {scenario.id} has no training sampler")
            derived = imported_folder(files.net_file)
        else:
            source_dir = networks_root() / scenario.network
            sources = scenario.sources
            if config.network == "training" and scenario.training_sources is not None:
                sources = scenario.training_sources
            self._net_file = build_network(source_dir, sources)
            derived = self._net_file.parent
            self._volumes = load_volumes(source_dir / scenario.volumes, [r.name for r in scenario.routes])
            for period, hours in scenario.periods.items():
                missing_hours = [h for h in hours if h not in self._volumes.rates]
                if missing_hours:
                    raise ConfigurationError(
                        f"period {period!r} of {scenario.id} names hours {missing_hours} missing from "
                        f"{scenario.volumes}"
                    )
            valid_demand = demand_names(self._volumes, scenario.periods)
            if self._demand not in valid_demand:
                raise ConfigurationError(f"unknown demand {self._demand!r}; valid: {valid_demand}")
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
        self._sensors = SensorBank(self._topologies, layout, config.sensors, config.presence_detector, cells)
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
        self._downstream = self._signalised_exit_lanes()
        self.possible_agents = sorted(self._controllers)
        self._observation_spaces = {
            a: observation_space(len(t.in_lanes), self._controllers[t.tls_id].num_phases, config.observation)
            for a, t in zip([p.tls_id for p in scenario.plans], self._topologies, strict=True)
        }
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
        self._file_volumes: list[dict] | None = None
        self._net = net if files is not None else None  # parsed once: it routes a scenario's trips
        self._trip_routes: dict[tuple[str, ...], list[str]] = {}  # by stops: trips share their ends
        self.sumo_seed: int | None = None
        """The seed SUMO was started with at the last reset (drawn from the env's seed)."""

    # -- spaces ---------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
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
    def time_s(self) -> int:
        """Current simulated time."""
        return self._sim.time_s

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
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
        self._sensors.reset(self._sim)
        self._queue_log = []
        for controller in self._controllers.values():
            controller.reset(0)
        self._previous: dict[str, LaneReadings | None] = dict.fromkeys(self.possible_agents)
        self._end_s = min(demand_s, self.config.duration_s or demand_s)
        self.agents = list(self.possible_agents)
        self._advance_to(self._next_decision_s())
        observations, _, infos = self._observe()
        self._last_obs = {a: o.copy() for a, o in observations.items()}  # kept apart from the caller's
        self._ready = True
        return observations, infos

    def step(self, actions: dict[str, Any]):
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
        done = self._sim.time_s >= self._end_s
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, done)
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``, the run now as an ``(H, W, 3)`` uint8 frame (the same
        shape every call); ``None`` otherwise (``"human"``: sumo-gui shows every second itself)."""
        self._require_simulation()
        return self.view.frame() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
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
            blocks: list[dict] = []
            for block in self.schedule.blocks:
                counts: dict = {}
                for route in self.scenario.routes:
                    for key in (*route.edges, *itertools.pairwise(route.edges)):
                        counts[key] = counts.get(key, 0.0) + block[route.name]
                blocks.append(counts)
        else:
            if self._file_volumes is None:
                self._file_volumes = edge_volumes_veh_h(
                    files.route_files, files.begin_s, files.end_s, self._trip_route
                )
            blocks = self._file_volumes
        result = {}
        for plan, topology in zip(self.scenario.plans, self._topologies, strict=True):
            lanes = self._sensor_lanes(plan.tls_id)
            edge_of = {link.in_lane: link.in_edge for link in topology.links}
            serving: dict[tuple[str, str], set[str]] = {}
            for link in topology.links:
                serving.setdefault((link.in_edge, link.out_edge), set()).add(link.in_lane)
            moves_of = {edge: [m for m in serving if m[0] == edge] for edge in edge_of.values()}
            volumes = np.zeros((len(blocks), len(lanes)))
            for h, block in enumerate(blocks):
                for i, lane in enumerate(lanes):
                    edge = edge_of[lane]
                    moves = moves_of[edge]
                    routed = sum(block.get(m, 0.0) for m in moves)
                    rest = max(0.0, block.get(edge, 0.0) - routed) / self._lane_counts.get(edge, 1)
                    volumes[h, i] = rest + sum(
                        block.get(m, 0.0) / len(serving[m]) for m in moves if lane in serving[m]
                    )
            result[plan.tls_id] = volumes
        return result

    def _trip_route(self, stops: Sequence[str]) -> list[str]:
        """The fastest route through a trip's edges, as SUMO routes a trip without one (free flow)."""
        key = tuple(stops)
        if key not in self._trip_routes:
            edges = [stops[0]]
            for start, end in itertools.pairwise(stops):
                try:
                    path, _ = self._net.getFastestPath(self._net.getEdge(start), self._net.getEdge(end))
                except KeyError:
                    path = None
                edges += [edge.getID() for edge in path[1:]] if path else [end]
            self._trip_routes[key] = edges
        return self._trip_routes[key]

    # -- measurement (ground truth for evaluation; agents never see it) ---------------------------
    def pending_vehicles(self) -> dict[str, float]:
        """Vehicles demanded but not yet inserted, with how long each has waited to enter (s)."""
        self._require_simulation()
        return self._sim.pending_vehicle_delays()

    @property
    def green_log(self) -> list[dict[str, Any]]:
        """Every completed green of the episode: agent, phase index, phase group, start and end (s)."""
        log = []
        for agent in self.possible_agents:
            controller = self._controllers[agent]
            for phase, start, end in controller.greens:
                group = controller.plan.phases[phase].group
                log.append({"agent": agent, "phase": phase, "group": group, "start_s": start, "end_s": end})
        return sorted(log, key=lambda g: (g["end_s"], g["agent"]))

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
        unknown = sorted(set(actions) - set(self.agents), key=str)
        missing = sorted(set(self.agents) - set(actions))
        if unknown or missing:
            raise ActionError(
                f"actions must have exactly the live agents {self.agents}; "
                f"unknown: {unknown}, missing: {missing}"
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

    def _signalised_exit_lanes(self) -> dict[str, list[str]]:
        """Per agent, its exit lanes that are incoming lanes of some signal (for ``pressure``)."""
        incoming = {lane for t in self._topologies for lane in t.in_lanes}
        return {t.tls_id: [lane for lane in t.out_lanes if lane in incoming] for t in self._topologies}

    def _observe(self):
        now = self._sim.time_s
        final = now >= self._end_s
        taken: dict[str, LaneReadings] = {}
        for agent in self.agents:
            if final or self._controllers[agent].is_due(now):
                taken[agent] = self._sensors.take(agent, now)
        observations, rewards, infos = {}, {}, {}
        for agent in self.agents:
            controller = self._controllers[agent]
            info = {"time_s": float(now), "due": 0.0, "phase": float(controller.phase),
                    "elapsed_green_s": float(controller.elapsed_green_s(now)),
                    "counter": float(controller.counter), **dict.fromkeys(TERM_KEYS, 0.0),
                    "in_zone_veh": self._sensors.current_in_zone(agent).astype(np.float32),
                    **self._truth(agent)}  # fmt: skip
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
            info["action_mask"] = self._action_mask(controller, bool(info["due"]), now)
            rewards[agent] = reward
            infos[agent] = info
        return observations, rewards, infos

    def _action_mask(self, controller: SignalController, due: bool, now: int) -> np.ndarray:
        """What the agent may choose: keep and change, or the phases; an agent that is not due may only
        keep, and one whose green has maxed out may not keep it."""
        keep_allowed = not (due and controller.must_change(now))
        change_allowed = due and controller.can_change
        if not self._choose_phase:
            return np.array([int(keep_allowed), int(change_allowed)], dtype=np.int8)
        mask = np.full(controller.num_phases, int(change_allowed), dtype=np.int8)
        mask[controller.phase] = int(keep_allowed)
        return mask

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
    """The PettingZoo ``ParallelEnv`` of a registered scenario, of the ``.sumocfg`` at a path, or of a
    :class:`~signal_marl.registry.Scenario`, with :class:`EnvConfig` overrides."""
    scenario = spec(scenario_id)
    return SignalParallelEnv(scenario, EnvConfig.from_overrides(overrides))


def env(scenario_id: str | os.PathLike | Scenario, **overrides: Any):
    """The AEC form of :func:`parallel_env` (agents act in turn; the step runs once all have acted)."""
    return parallel_to_aec(parallel_env(scenario_id, **overrides))
