"""The environment's configuration: `EnvConfig`, the overrides every environment accepts, each
checked when it is made (a bad value is refused with what was given and what is valid), and
`scenario_network`, which checks them against a scenario and gives its network."""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.demand import TRAIN, VolumeTable, check_demand, load_volumes
from signal_marl.detectors import SENSOR_MODES, DetectorLayout
from signal_marl.diagnostics import DetectorDiagnostics
from signal_marl.errors import ConfigurationError, closest_hint
from signal_marl.faults import DetectorFault, check_faults
from signal_marl.network import build_network, imported_folder, networks_root
from signal_marl.observation import OBSERVATIONS, reads_presence
from signal_marl.registry import Scenario
from signal_marl.rendering import check_render_mode
from signal_marl.rewards import PaperWeights, reward_names
from signal_marl.signals import PROGRAMS, Timings
from signal_marl.simulation import BACKENDS
from signal_marl.sumo_files import ROUTE_FILES_DEMAND

NETWORKS = ("full", "training")
ACTIONS = ("keep-change", "phase")


def _check_whole_or_none(name: str, value: object, minimum: int) -> None:
    if value is not None and (
        isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum
    ):
        raise ConfigurationError(f"{name} must be a whole number >= {minimum} or None, got {value!r}")


@dataclass(frozen=True)
class EnvConfig:
    """The overrides `parallel_env`, `env` and ``gymnasium.make``
    accept as keyword arguments (``None`` = the scenario's own); each is checked here, an unknown name
    is refused with the closest valid one."""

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
    """``"paper"`` (Tan et al.'s multi-goal reward, weighted by ``weights``), ``"queue"``,
    ``"wait-change"``, ``"pressure"``, ``"paper-time-weighted"``, ``"halting-time"``, ``"time-loss"``
    (see `signal_marl.rewards`), or a name added by `register_reward`."""
    observation: str = "paper"
    """``"paper"`` (the paper's state), ``"extended"`` (also presence and vehicles in the zone per
    lane), ``"timed"`` (also the advance loop's gap and the oldest wait per lane) or ``"radar"``
    (``extended`` and the vehicles on six zones between the loops per lane); see
    `signal_marl.observation`."""
    sensors: str = "detector"
    """``"detector"`` (induction loops and lane-area detectors) or ``"oracle"`` (ground truth)."""
    backend: str = "libsumo"
    """``"libsumo"`` (SUMO in this process: fast, one live simulation per process) or ``"traci"`` (SUMO
    as a child process over a socket: several per process, several times slower)."""
    network: str = "full"
    """``"full"`` (the scenario's network) or ``"training"`` (its cheaper training network, with
    approaches trimmed beyond the detectors; the full one if the scenario defines none)."""
    timings: Timings | None = None
    """Minimum green, yellow, all-red, decision step and maximum green (``None``: the scenario's,
    by default the paper's 10 / 4 / 1 / 3 / 60 s)."""
    layout: DetectorLayout | None = None
    """Where the detectors lie (``None``: the scenario's, by default the paper's 137.9 m advance loop
    and 55 m presence detector)."""
    weights: PaperWeights = field(default_factory=PaperWeights)
    """The ``paper`` reward's weights and penalty base (the paper's -1, -0.5, 2, -1 and 0.9)."""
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
    due_agents_only: bool = False
    """Leave the agents that are not due out of each step's five dicts and out of ``agents`` (which
    then lists the agents to act next; an action sent for another agent is ignored), as TorchRL's
    ``PettingZooWrapper(use_mask=True, done_on_any=False)`` reads it; the last step still holds every
    agent, truncated. ``False``: every agent at every step, the ones not due flagged by
    ``infos[a]["due"] == 0``. For the parallel API only (PettingZoo's ``parallel_api_test`` has no
    room for an agent that sits a step out)."""
    measure: bool = False
    """Also read the true queue of every incoming lane each second (for evaluation, slower): infos then
    carry ``true_queue_veh``, the per-lane mean over the step just taken, and
    `queue_log` holds every second's."""
    render_mode: str | None = None
    """``None``; ``"rgb_array"``: ``render()`` returns the run now as an ``(H, W, 3)`` uint8 frame
    (`signal_marl.rendering`; no display needed); ``"human"``: sumo-gui shows the run in a
    window, driven over traci whatever the ``backend`` (needs a display)."""
    faults: tuple[DetectorFault, ...] = ()
    """Detector faults (`DetectorFault`, a tuple or list), applied to the
    detectors' readings before anything reads them (observations, rewards, infos); ground truth
    (``true_queue_veh``, trip outputs) is untouched. Each fault's ``probability`` is drawn at every
    reset from the seed. For ``sensors="detector"`` only."""
    diagnostics: DetectorDiagnostics | None = None
    """Run detector diagnostics (max presence, no activity, erratic counts) with these thresholds:
    infos then carry, per lane, ``advance_diagnostic``, ``stopbar_diagnostic``, ``queue_diagnostic``
    and ``presence_diagnostic`` (with the presence detector), each detector's flags now
    (`signal_marl.diagnostics`; 0: healthy); the ``actuated`` baseline places a recall on the
    lanes whose presence detector is flagged. ``None``: no diagnostics. For ``sensors="detector"``."""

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
        object.__setattr__(self, "faults", check_faults(self.faults))
        for name in ("faults", "diagnostics"):
            if getattr(self, name) and self.sensors == "oracle":
                raise ConfigurationError(
                    f"{name} act on detectors, and sensors='oracle' reads ground truth: use "
                    "sensors='detector'"
                )
        for name in ("presence_detector", "due_agents_only", "measure"):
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
        for name, kind in (
            ("timings", Timings),
            ("layout", DetectorLayout),
            ("diagnostics", DetectorDiagnostics),
        ):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise ConfigurationError(f"{name} must be a {kind.__name__}, got {value!r}")

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any]) -> EnvConfig:
        """The configuration of keyword overrides; an unknown name is refused with the closest one."""
        valid = [f.name for f in fields(cls)]
        for name in overrides:
            if name not in valid:
                hint = closest_hint(name, valid)
                raise ConfigurationError(f"unknown override {name!r}.{hint} Valid overrides: {valid}")
        return cls(**overrides)


def scenario_network(scenario: Scenario, config: EnvConfig) -> tuple[Path, VolumeTable | None, Path]:
    """Check ``config``'s demand against ``scenario`` and give what the environment simulates: the
    ``.net.xml`` (built from the scenario's sources on first use, the training network's with
    ``network="training"``), the volume table (``None`` for a scenario of SUMO files, which runs its
    own route files) and the folder for the files derived from the network (detectors, programs)."""
    demand = config.demand or scenario.default_demand
    files = scenario.files
    if files is not None:
        if demand != ROUTE_FILES_DEMAND:
            raise ConfigurationError(
                f"unknown demand {demand!r}; {scenario.id} runs its own route files: "
                f"valid: {[ROUTE_FILES_DEMAND]}"
            )
        if config.train_range_veh_h is not None:
            raise ConfigurationError(f"train_range_veh_h: {scenario.id} has no training sampler")
        return files.net_file, None, imported_folder(files.net_file)
    source_dir = networks_root() / scenario.network
    sources = scenario.sources
    if config.network == "training" and scenario.training_sources is not None:
        sources = scenario.training_sources
    net_file = build_network(source_dir, sources)
    volumes = load_volumes(source_dir / scenario.volumes, [r.name for r in scenario.routes])
    check_demand(demand, volumes, scenario.periods, f"{scenario.id}'s {scenario.volumes}")
    return net_file, volumes, net_file.parent
