"""The targets a report checks a trained controller's mean delay against, per period.

The project's own are in ``targets.json`` beside this module (`project_targets`): the DQN agent's
mean delay at most 0.85 of SUMO's actuated control's, below the paper's actuated control's, and at most
half the pre-timed control's. A caller may pass others to `reproduce`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from signal_marl.errors import ConfigurationError

PROJECT_TARGETS_FILE = Path(__file__).with_name("targets.json")
"""The project's targets, shipped with the package."""


@dataclass(frozen=True)
class Target:
    """The controller's mean delay against one ``baseline``'s: at most ``ratio_at_most`` times it, or
    (``None``) below it."""

    baseline: str
    ratio_at_most: float | None = None

    def __post_init__(self) -> None:
        if self.ratio_at_most is not None and not (
            isinstance(self.ratio_at_most, int | float) and self.ratio_at_most > 0
        ):
            raise ConfigurationError(
                f"the target against {self.baseline!r} needs a ratio > 0 (or none: below it), "
                f"got {self.ratio_at_most!r}"
            )

    def met(self, delay_s: float, baseline_s: float) -> bool:
        """Whether the controller's ``delay_s`` meets the target against the baseline's ``baseline_s``."""
        return (
            delay_s < baseline_s if self.ratio_at_most is None else delay_s / baseline_s <= self.ratio_at_most
        )


@dataclass(frozen=True)
class Targets:
    """The targets of ``controller``, in the order the report's table gives them."""

    controller: str
    targets: tuple[Target, ...]

    @classmethod
    def from_file(cls, path: Path | str) -> Targets:
        """Targets from a JSON file such as ``targets.json``: ``{"controller": ..., "targets":
        [{"baseline": ..., "ratio_at_most": ...}, ...]}``."""
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            return cls(data["controller"], tuple(Target(**target) for target in data["targets"]))
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ConfigurationError(
                f"{path} is not a file of targets ({type(error).__name__}: {error}): it needs "
                '{"controller": NAME, "targets": [{"baseline": NAME, "ratio_at_most": NUMBER}, ...]}'
            ) from None


def project_targets() -> Targets:
    """The project's targets (`PROJECT_TARGETS_FILE`)."""
    return Targets.from_file(PROJECT_TARGETS_FILE)
