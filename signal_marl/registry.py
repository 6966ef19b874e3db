"""The scenario registry, in Gymnasium's manner: versioned ids, ``register``, ``spec``, ``pprint_registry``.

A :class:`Scenario` bundles everything that defines a problem: network sources, signal plans,
detector layout, timings and demand. Bump the ``-vN`` suffix whenever any of it changes the dynamics.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from signal_marl.demand import Route
from signal_marl.detectors import DetectorLayout
from signal_marl.errors import ConfigurationError, UnknownScenarioError, closest_hint
from signal_marl.signals import SignalPlan, Timings

_ID = re.compile(r"^[a-z0-9][a-z0-9-]*-v\d+$")

PAPER_PERIODS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"morning": ("0700", "0800"), "midday": ("1100", "1200"), "evening": ("1500", "1600", "1700")}
)


@dataclass(frozen=True)
class Scenario:
    """A registered scenario; ``network`` is a folder of ``networks/`` holding the sources."""

    id: str
    description: str
    network: str
    sources: tuple[str, ...]
    plans: tuple[SignalPlan, ...]
    routes: tuple[Route, ...]
    volumes: str = "volumes.csv"
    periods: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: PAPER_PERIODS)
    timings: Timings = field(default_factory=Timings)
    layout: DetectorLayout = field(default_factory=DetectorLayout)
    train_range_veh_h: tuple[float, float] = (135.0, 2400.0)
    training_sources: tuple[str, ...] | None = None
    """Sources of a cheaper network for training (``network="training"``): the same signals, lanes
    and detectors with shorter approaches, so SUMO simulates fewer vehicles the sensors cannot see.
    ``None``: training uses ``sources``."""

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not _ID.fullmatch(self.id):
            raise ConfigurationError(
                f"scenario id {self.id!r} must be lower-case words joined by '-' ending in a "
                "version, like 'douglas-70th-v0'"
            )
        ids = [plan.tls_id for plan in self.plans]
        if not ids or len(set(ids)) != len(ids):
            raise ConfigurationError(f"scenario {self.id!r} needs distinct signal plans, got {ids}")
        for name, hours in self.periods.items():
            if not hours or any(not isinstance(h, str) for h in hours):
                raise ConfigurationError(f"period {name!r} of {self.id!r} must list hours like '0700'")
        low, high = self.train_range_veh_h
        if not 0 <= low <= high:
            raise ConfigurationError(f"train_range_veh_h must satisfy 0 <= low <= high, got {(low, high)}")


_REGISTRY: dict[str, Scenario] = {}


def register(scenario: Scenario) -> None:
    """Add a scenario; an id can be registered once."""
    if not isinstance(scenario, Scenario):
        raise ConfigurationError(f"register() takes a Scenario, got {scenario!r}")
    if scenario.id in _REGISTRY:
        raise ConfigurationError(f"scenario {scenario.id!r} is already registered")
    _REGISTRY[scenario.id] = scenario


def registered_ids() -> list[str]:
    return sorted(_REGISTRY)


def spec(scenario_id: str) -> Scenario:
    """The scenario registered as ``scenario_id``; an unknown id names the closest one."""
    try:
        return _REGISTRY[scenario_id]
    except KeyError:
        pass
    hint = closest_hint(scenario_id, registered_ids(), cutoff=0.0)
    raise UnknownScenarioError(
        f"no scenario {scenario_id!r} is registered.{hint} Registered: {registered_ids()}"
    )


def pprint_registry() -> None:
    """Print every registered scenario with its signals and demand periods."""
    width = max((len(i) for i in _REGISTRY), default=0)
    for scenario_id in registered_ids():
        s = _REGISTRY[scenario_id]
        signals = ", ".join(plan.tls_id for plan in s.plans)
        print(f"{scenario_id:<{width}}  {s.description}")
        print(f"{'':<{width}}  signals: {signals}; periods: {', '.join(s.periods)}")
