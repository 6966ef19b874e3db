"""Detector diagnostics as field controllers run them on each detector channel: max presence, no
activity and erratic counts, judged every second on what the detector reports (faults included:
`signal_marl.faults`), never on ground truth.

A detector's flags (bits of one number per detector, 0 when it looks healthy):

- `MAX_PRESENCE` (1): it has shown a vehicle without a break for ``max_presence_s``;
- `NO_ACTIVITY` (2): it has counted no vehicle (a loop: no passage; a lane-area detector: its
  vehicle count has not risen) for ``no_activity_s``, counted from the episode's start;
- `ERRATIC` (4): it counted more than ``erratic_per_min`` vehicles over the last 60 s (a
  lane-area detector: the rises of its vehicle count).

A loop stuck on raises max presence and no activity; stuck off, no activity; chatter, erratic counts
once its rate and the traffic pass the threshold. A red approach whose queue holds a detector for
``max_presence_s`` raises max presence too, as it does in the field.
"""

from __future__ import annotations

import numbers
from collections import deque
from dataclasses import dataclass

import numpy as np

from signal_marl.errors import ConfigurationError

MAX_PRESENCE = 1
"""The flag of a detector showing a vehicle for too long."""
NO_ACTIVITY = 2
"""The flag of a detector counting nobody for too long."""
ERRATIC = 4
"""The flag of a detector counting too many vehicles a minute."""
ERRATIC_WINDOW_S = 60
"""The window over which erratic counts are counted."""


@dataclass(frozen=True)
class DetectorDiagnostics:
    """The thresholds of the detector diagnostics (the ``diagnostics`` override); see
    `signal_marl.diagnostics`."""

    max_presence_s: float = 180.0
    """Continuous presence that flags a detector (longer than the reds the scenarios serve)."""
    no_activity_s: float = 600.0
    """Time without a vehicle counted that flags a detector."""
    erratic_per_min: float = 40.0
    """Vehicles counted over a minute that flag a detector (a lane discharges at most about 32)."""

    def __post_init__(self) -> None:
        for name in ("max_presence_s", "no_activity_s", "erratic_per_min"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Real) or isinstance(value, bool | np.bool_) or not value > 0:
                raise ConfigurationError(f"{name} must be a positive number, got {value!r}")


class DiagnosticsMonitor:
    """Runs the diagnostics on ``size`` detectors, numbered from 0, fed every second."""

    def __init__(self, settings: DetectorDiagnostics, size: int) -> None:
        self.settings = settings
        self.size = size
        self.reset()

    def reset(self) -> None:
        """Forget every detector's history (a new episode starts at 0 s)."""
        n = self.size
        self._occupied_since: list[int | None] = [None] * n
        self._last_count_s = [0] * n
        self._counts: list[deque[tuple[int, int]]] = [deque() for _ in range(n)]
        self._window_total = [0] * n
        self._last_vehicles = [0] * n

    def loop(self, j: int, occupied: bool, passages: int, now: int) -> None:
        """Detector ``j`` (a loop) at second ``now``: whether a vehicle is on it, and its passages."""
        since = self._occupied_since
        if not occupied:
            since[j] = None
        elif since[j] is None:
            since[j] = now
        counts = self._counts[j]
        if passages:
            self._last_count_s[j] = now
            counts.append((now, passages))
            self._window_total[j] += passages
        while counts and counts[0][0] <= now - ERRATIC_WINDOW_S:
            self._window_total[j] -= counts.popleft()[1]

    def area(self, j: int, vehicles: int, now: int) -> None:
        """Detector ``j`` (a lane-area detector) at second ``now``: the vehicles it reads."""
        rise = max(0, vehicles - self._last_vehicles[j])
        self._last_vehicles[j] = vehicles
        self.loop(j, vehicles > 0, rise, now)

    def flags(self, j: int, now: int) -> int:
        """Detector ``j``'s flags at ``now``: `MAX_PRESENCE`, `NO_ACTIVITY`, `ERRATIC`."""
        settings, since = self.settings, self._occupied_since[j]
        flags = MAX_PRESENCE if since is not None and now - since >= settings.max_presence_s else 0
        if now - self._last_count_s[j] >= settings.no_activity_s:
            flags |= NO_ACTIVITY
        if self._window_total[j] > settings.erratic_per_min * ERRATIC_WINDOW_S / 60:
            flags |= ERRATIC
        return flags
