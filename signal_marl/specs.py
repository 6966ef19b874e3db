"""Controllers' settings as typed specs, and the one place where a controller's name is parsed.

A name such as ``coordinated-80s`` or ``clairvoyant-time-loss-sight-137.9m-at-0-1-2s-over-dqn`` packs a
controller's settings; `parse_controller` turns it into a spec (`BaselineSpec`,
`CoordinatedSpec`, `TrainedSpec` or `ClairvoyantSpec`), whose ``name`` gives the
same name back, so that results files and their labels keep it. Code that builds controllers reads
the spec's fields, never the name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from signal_marl.controllers import LOADED_CONTROLLERS, controller_names
from signal_marl.errors import ConfigurationError, closest_hint

OBJECTIVES = ("stopped-delay", "time-loss")
"""The clairvoyant planner's rollout costs; the first is the default."""
DEFAULT_CHANGE_AFTER_S = (0.0, 3.0, 7.0, 12.0, 20.0)
"""The clairvoyant planner's default change times (seconds after each decision)."""
DEFAULT_HORIZON_S = 75.0
"""The clairvoyant planner's default rollout window (s)."""
CLAIRVOYANT_PATTERN = (
    "clairvoyant[-time-loss][-sight-<metres>m][-end-<seconds>s][-at-<seconds>-<seconds>...s|-base-only]"
    "[-window-<seconds>s][-over-dqn]"
)
"""How a clairvoyant planner's name gives its settings (see `ClairvoyantSpec`)."""
_SECONDS = r"\d+(?:\.\d+)?"
_CLAIRVOYANT = re.compile(
    rf"clairvoyant(?:-(stopped-delay|time-loss))?(?:-sight-({_SECONDS})m)?(?:-end-({_SECONDS})s)?"
    rf"(?:-at-({_SECONDS}(?:-{_SECONDS})*)s|-(base-only))?(?:-window-({_SECONDS})s)?"
)
_COORDINATED = re.compile(r"coordinated-([0-9]+)s")


@dataclass(frozen=True)
class BaselineSpec:
    """A built-in baseline with its default settings, by its registry name (``"actuated"``)."""

    kind: str

    @property
    def name(self) -> str:
        """The controller's name: its kind."""
        return self.kind


@dataclass(frozen=True)
class CoordinatedSpec:
    """Coordinated actuated control on a cycle of ``cycle_s`` seconds (``None``: each hour's own)."""

    cycle_s: int | None = None

    @property
    def name(self) -> str:
        """``coordinated``, or ``coordinated-<cycle_s>s``."""
        return "coordinated" if self.cycle_s is None else f"coordinated-{self.cycle_s}s"


@dataclass(frozen=True)
class TrainedSpec:
    """The policy trained into a checkpoint (given apart: ``--checkpoint``)."""

    @property
    def name(self) -> str:
        """``dqn``."""
        return "dqn"


@dataclass(frozen=True)
class ClairvoyantSpec:
    """The clairvoyant rollout planner's settings (see `signal_marl.experimental.planning`)."""

    objective: str = OBJECTIVES[0]
    """The rollouts' cost, one of `OBJECTIVES`."""
    sight_m: float | None = None
    """How far upstream of the stop bar the rollouts see vehicles (``None``: all, and the future)."""
    end_charge_s: float = 0.0
    """Seconds charged per vehicle halting at a window's end."""
    change_after_s: tuple[float, ...] = DEFAULT_CHANGE_AFTER_S
    """The plans' change times, sorted (empty: the base controller's plan alone)."""
    horizon_s: float = DEFAULT_HORIZON_S
    """The rollout window (s)."""
    over_trained: bool = False
    """Planning over the policy in the checkpoint instead of the paper's actuated control."""

    @property
    def name(self) -> str:
        """``clairvoyant``, with each setting that is not the default
        (``clairvoyant-time-loss-sight-137.9m-at-0-5-10s-over-dqn``)."""
        changes = self.change_after_s
        plans = "" if changes == DEFAULT_CHANGE_AFTER_S else "-base-only" if not changes else (
            f"-at-{'-'.join(f'{a:g}' for a in changes)}s"
        )  # fmt: skip
        return (
            "clairvoyant"
            + (f"-{self.objective}" if self.objective != OBJECTIVES[0] else "")
            + (f"-sight-{self.sight_m:g}m" if self.sight_m is not None else "")
            + (f"-end-{self.end_charge_s:g}s" if self.end_charge_s else "")
            + plans
            + (f"-window-{self.horizon_s:g}s" if self.horizon_s != DEFAULT_HORIZON_S else "")
            + ("-over-dqn" if self.over_trained else "")
        )


ControllerSpec = BaselineSpec | CoordinatedSpec | TrainedSpec | ClairvoyantSpec
"""Any controller's spec."""


def parse_controller(name: str) -> ControllerSpec:
    """The spec a controller's name stands for; an unknown name is refused with the valid ones."""
    if name == "dqn":
        return TrainedSpec()
    if name.startswith("clairvoyant"):
        return _clairvoyant(name)
    if cycle := _COORDINATED.fullmatch(name):
        return CoordinatedSpec(int(cycle[1]))
    if name == "coordinated":
        return CoordinatedSpec()
    if name in controller_names():
        return BaselineSpec(name)
    valid = [*controller_names(), *LOADED_CONTROLLERS]
    raise ConfigurationError(
        f"unknown controller {name!r}; valid: {valid} (and coordinated-<cycle>s, e.g. "
        f"coordinated-80s).{closest_hint(name, valid)}"
    )


def _clairvoyant(name: str) -> ClairvoyantSpec:
    stem, over, base = name.partition("-over-")
    over_trained = bool(over) and base == "dqn"
    planner = stem if over_trained else name
    match = _CLAIRVOYANT.fullmatch(planner)
    if match is None:
        raise ConfigurationError(
            f"unknown clairvoyant planner {planner!r}: use {CLAIRVOYANT_PATTERN}, e.g. "
            "clairvoyant-time-loss-sight-137.9m"
        )
    objective, sight, end, changes, base_only, window = match.groups()
    after = DEFAULT_CHANGE_AFTER_S if changes is None else [float(a) for a in changes.split("-")]
    return ClairvoyantSpec(
        objective=objective or OBJECTIVES[0],
        sight_m=None if sight is None else float(sight),
        end_charge_s=0.0 if end is None else float(end),
        change_after_s=() if base_only else tuple(sorted(set(after))),
        horizon_s=DEFAULT_HORIZON_S if window is None else float(window),
        over_trained=over_trained,
    )
