"""The scenario registry, in Gymnasium's manner: versioned ids, ``register``, ``spec``, ``pprint_registry``.

A `Scenario` bundles everything that defines a problem: network sources, signal plans,
detector layout, timings and demand. Bump the ``-vN`` suffix whenever any of it changes the dynamics.
"""

from __future__ import annotations

import importlib
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import MappingProxyType
from typing import Any

from gymnasium.envs import registration as gymnasium_registration

from signal_marl.demand import Route, load_volumes
from signal_marl.detectors import DetectorLayout
from signal_marl.errors import (
    ConfigurationError,
    DemandError,
    NetworkBuildError,
    UnknownScenarioError,
    closest_hint,
)
from signal_marl.signals import SignalPlan, Timings
from signal_marl.sumo_files import ROUTE_FILES_DEMAND, SumoFiles

_ID = re.compile(r"^[a-z0-9][a-z0-9-]*-v\d+$")

PAPER_PERIODS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"morning": ("0700", "0800"), "midday": ("1100", "1200"), "evening": ("1500", "1600", "1700")}
)


@dataclass(frozen=True)
class Scenario:
    """A registered scenario: a network with its signal plans, detectors, timings and demand.

    A built-in scenario names a folder of ``networks/`` (``network``) holding plain XML ``sources``
    and an hourly volume table over named ``routes``. One built from SUMO files (``files``, see
    `from_sumo`) simulates a ready ``.net.xml`` with its own route files over its own time
    window, its one demand `ROUTE_FILES_DEMAND`."""

    id: str
    description: str
    network: str = ""
    sources: tuple[str, ...] = ()
    plans: tuple[SignalPlan, ...] = ()
    routes: tuple[Route, ...] = ()
    volumes: str = "volumes.csv"
    periods: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: PAPER_PERIODS)
    timings: Timings = field(default_factory=Timings)
    layout: DetectorLayout = field(default_factory=DetectorLayout)
    train_range_veh_h: tuple[float, float] = (135.0, 2400.0)
    training_sources: tuple[str, ...] | None = None
    """Sources of a cheaper network for training (``network="training"``): the same signals, lanes
    and detectors with shorter approaches, so SUMO simulates fewer vehicles the sensors cannot see.
    ``None``: training uses ``sources``."""
    files: SumoFiles | None = None
    """The SUMO files of a scenario built from them (`from_sumo`); ``None`` for a built-in one."""

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not (_ID.fullmatch(self.id) or self.files is not None):
            raise ConfigurationError(
                f"scenario id {self.id!r} must be lower-case words joined by '-' ending in a "
                "version, like 'douglas-70th-v0'"
            )
        ids = [plan.tls_id for plan in self.plans]
        if not ids or len(set(ids)) != len(ids):
            raise ConfigurationError(f"scenario {self.id!r} needs distinct signal plans, got {ids}")
        if self.files is not None:
            object.__setattr__(self, "periods", MappingProxyType({ROUTE_FILES_DEMAND: ()}))
            return
        if not self.network or not self.sources or not self.routes:
            raise ConfigurationError(
                f"scenario {self.id!r} needs a network folder, its sources and routes, or SUMO files "
                "(Scenario.from_sumo)"
            )
        if self.periods is PAPER_PERIODS:  # the default: the paper's periods the volume table can run
            object.__setattr__(self, "periods", self._periods_of_the_table())
        for name, hours in self.periods.items():
            if not hours or any(not isinstance(h, str) for h in hours):
                raise ConfigurationError(f"period {name!r} of {self.id!r} must list hours like '0700'")
        low, high = self.train_range_veh_h
        if not 0 <= low <= high:
            raise ConfigurationError(f"train_range_veh_h must satisfy 0 <= low <= high, got {(low, high)}")

    def _periods_of_the_table(self) -> Mapping[str, tuple[str, ...]]:
        """The paper's periods whose hours the volume table has; with none of them, one period
        ``"day"`` of every hour the table has (and the paper's, if the table cannot be read yet)."""
        from signal_marl.network import networks_root  # where the scenario's folder lies

        try:
            table = load_volumes(networks_root() / self.network / self.volumes, [r.name for r in self.routes])
        except (DemandError, NetworkBuildError):  # the environment reports a table it cannot read
            return PAPER_PERIODS
        hours = tuple(table.rates)
        kept = {name: h for name, h in PAPER_PERIODS.items() if set(h) <= set(hours)}
        if len(kept) == len(PAPER_PERIODS):
            return PAPER_PERIODS
        return MappingProxyType(kept or {"day": hours})

    def __getstate__(self) -> dict[str, Any]:  # a mapping proxy does not pickle; a worker process needs it
        return {**self.__dict__, "periods": dict(self.periods)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, MappingProxyType(value) if name == "periods" else value)

    @property
    def default_demand(self) -> str:
        """The demand an environment runs when none is given: the training sampler of a built-in
        scenario, the route files of one built from SUMO files."""
        return ROUTE_FILES_DEMAND if self.files is not None else "train"

    @classmethod
    def from_sumo(cls, sumocfg: str | Path | None = None, **kwargs: Any) -> Scenario:
        """A scenario from SUMO files: a ``.sumocfg``, or ``net_file=`` and ``route_files=``; see
        `signal_marl.imported.scenario_from_sumo` for every argument. Register it to use it by id."""
        from signal_marl.imported import scenario_from_sumo  # reads the network: a later stage

        return scenario_from_sumo(sumocfg, **kwargs)


_REGISTRY: dict[str, Scenario] = {}


@dataclass(frozen=True)
class ScenarioFamily:
    """Ids of one pattern, each built when first asked for (``grid-10x10-v0``); see
    `register_family`."""

    pattern: re.Pattern[str]
    make: Callable[[re.Match[str]], Scenario]
    template: str
    description: str


_FAMILIES: list[ScenarioFamily] = []

_FROM_FILES: dict[tuple[str, int, int], Scenario] = {}
"""Scenarios built from a ``.sumocfg`` path by `spec`, by path, size and modification time."""


def register(scenario: Scenario, replace: bool = False) -> None:
    """Add a scenario; an id can be registered once, unless ``replace`` (a notebook's second run)."""
    if not isinstance(scenario, Scenario):
        raise ConfigurationError(f"register() takes a Scenario, got {scenario!r}")
    if not _ID.fullmatch(scenario.id):
        raise ConfigurationError(
            f"scenario id {scenario.id!r} must be lower-case words joined by '-' ending in a "
            "version, like 'my-junction-v0'"
        )
    if scenario.id in _REGISTRY and not replace:
        raise ConfigurationError(
            f"scenario {scenario.id!r} is already registered (register(..., replace=True) replaces it)"
        )
    _REGISTRY[scenario.id] = scenario
    _register_with_gymnasium(f"{GYMNASIUM_NAMESPACE}/{scenario.id}", {"scenario": scenario.id})


def register_family(
    pattern: str, make: Callable[[re.Match[str]], Scenario], template: str, description: str
) -> None:
    """Register ids of one pattern (a regular expression matched whole, such as
    ``grid-(?P<rows>\\d+)x(?P<columns>\\d+)-v0``): the first time an id matches and no scenario of
    that id is registered, ``make(match)`` builds it and it is registered. ``make`` refuses ids it
    cannot build with a `ConfigurationError`. ``template`` and
    ``description`` are what `pprint_registry` shows."""
    _FAMILIES.append(ScenarioFamily(re.compile(pattern), make, template, description))


def _from_family(scenario_id: str) -> Scenario | None:
    for family in _FAMILIES:
        match = family.pattern.fullmatch(scenario_id)
        if match:
            try:
                scenario = family.make(match)
            except ConfigurationError as exc:
                raise UnknownScenarioError(f"no scenario {scenario_id!r}: {exc}") from None
            register(scenario)
            return scenario
    return None


def unregister(scenario_id: str) -> None:
    """Remove a registered scenario (and its Gymnasium id)."""
    if scenario_id not in _REGISTRY:
        raise UnknownScenarioError(f"no scenario {scenario_id!r} is registered")
    del _REGISTRY[scenario_id]
    gymnasium_registration.registry.pop(f"{GYMNASIUM_NAMESPACE}/{scenario_id}", None)


GYMNASIUM_NAMESPACE = "signal_marl"
"""The Gymnasium namespace of the scenarios: ``gymnasium.make("signal_marl/douglas-70th-v0")``."""

GYMNASIUM_ANY_SCENARIO_ID = f"{GYMNASIUM_NAMESPACE}/Scenario-v0"
"""The Gymnasium id that takes the scenario as an argument (``scenario=``: an id, a ``.sumocfg`` path
or a `Scenario`); every registered scenario also has an id of its own."""


def _register_with_gymnasium(gymnasium_id: str, kwargs: dict[str, Any]) -> None:
    """Register `SignalGymEnv` with Gymnasium (by its path: nothing is
    imported or built until ``gymnasium.make``); a scenario registered again replaces its id."""
    gymnasium_registration.registry.pop(gymnasium_id, None)  # without Gymnasium's "overriding" warning
    gymnasium_registration.register(
        gymnasium_id, entry_point="signal_marl.gym_env:SignalGymEnv", kwargs=kwargs
    )


_register_with_gymnasium(GYMNASIUM_ANY_SCENARIO_ID, {})


def is_sumo_config(name: object) -> bool:
    """Whether ``name`` is a path to a ``.sumocfg`` (which `spec` accepts beside ids)."""
    return isinstance(name, str | os.PathLike) and str(name).endswith(".sumocfg")


def registered_ids() -> list[str]:
    """The ids of every registered scenario, sorted."""
    return sorted(_REGISTRY)


def spec(scenario_id: str | os.PathLike | Scenario) -> Scenario:
    """The scenario registered as ``scenario_id``, or the one a ``.sumocfg`` at that path describes
    (`Scenario.from_sumo`, built once per file version); a `Scenario` is returned as it is.
    An id not yet registered is looked for in the installed packages' ``signal_marl.scenarios`` entry
    points (`load_scenario_plugins`); an unknown id names the closest one."""
    if isinstance(scenario_id, Scenario):
        return scenario_id
    if is_sumo_config(scenario_id):
        path = Path(scenario_id).expanduser().resolve()
        stat = path.stat() if path.is_file() else None
        key = (str(path), stat.st_size if stat else -1, stat.st_mtime_ns if stat else -1)
        if key not in _FROM_FILES:
            _FROM_FILES[key] = Scenario.from_sumo(path, id=str(scenario_id))
        return _FROM_FILES[key]
    if isinstance(scenario_id, str) and scenario_id not in _REGISTRY:
        load_scenario_plugins()
        if scenario_id not in _REGISTRY and _from_family(scenario_id):
            return _REGISTRY[scenario_id]
    try:
        return _REGISTRY[scenario_id]
    except (KeyError, TypeError):
        pass
    hint = closest_hint(str(scenario_id), registered_ids(), cutoff=0.5)  # a far-off name gets no guess
    families = "".join(f", {family.template}" for family in _FAMILIES)
    raise UnknownScenarioError(
        f"no scenario {scenario_id!r} is registered.{hint} Registered: {registered_ids()}{families} (a "
        f"package's scenarios are registered when it is imported: signal-marl --import MODULE, or its "
        f"{ENTRY_POINT_GROUP!r} entry point)"
    )


ENTRY_POINT_GROUP = "signal_marl.scenarios"
"""The entry-point group through which an installed package registers its scenarios: each entry
point names a module (importing it registers them) or a function (called without arguments)."""

_PLUGINS_LOADED: list[bool] = []


def load_scenario_plugins(modules: Sequence[str] = ()) -> None:
    """Register the scenarios of the installed packages' `ENTRY_POINT_GROUP` entry points (once
    per process) and of ``modules`` (imported by name, as ``signal-marl --import MODULE`` does)."""
    if not _PLUGINS_LOADED:
        _PLUGINS_LOADED.append(True)
        for entry_point in metadata.entry_points(group=ENTRY_POINT_GROUP):
            loaded = entry_point.load()
            if callable(loaded):
                loaded()
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigurationError(f"cannot import {module!r} to register its scenarios: {exc}") from exc


def pprint_registry() -> None:
    """Print every registered scenario with its signals and demand periods, then the families of ids
    built when first asked for."""
    width = max((len(i) for i in [*_REGISTRY, *(f.template for f in _FAMILIES)]), default=0)
    for scenario_id in registered_ids():
        s = _REGISTRY[scenario_id]
        signals = ", ".join(plan.tls_id for plan in s.plans)
        print(f"{scenario_id:<{width}}  {s.description}")
        print(f"{'':<{width}}  signals: {signals}; periods: {', '.join(s.periods)}")
    for family in _FAMILIES:
        print(f"{family.template:<{width}}  {family.description}")
