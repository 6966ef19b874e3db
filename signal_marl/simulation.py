"""The one module that talks to SUMO: start with a seed, advance one second, close.

Two backends share one interface. ``libsumo`` runs SUMO inside this process and is the fast default,
but SUMO allows only one such simulation per process (a second ``libsumo.start`` silently replaces the
first), so a second live libsumo simulation is refused here. ``traci`` runs SUMO as a child process over
a socket: several per process, several times slower.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from signal_marl.errors import ConfigurationError, SimulationError

BACKENDS = ("libsumo", "traci")

_libsumo_owner: Simulation | None = None
_traci_labels = itertools.count()


def sumo_binary(name: str = "sumo") -> str:
    """Path of a SUMO executable (``sumo``, ``netconvert``) from the eclipse-sumo wheel."""
    import sumo

    return os.path.join(sumo.SUMO_HOME, "bin", name)


class Simulation:
    """One SUMO run. ``api`` exposes SUMO's domains (``api.lane``, ``api.inductionloop``, ...)."""

    def __init__(self, backend: str = "libsumo") -> None:
        if backend not in BACKENDS:
            raise ConfigurationError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.api: Any = None
        self.time_s = 0

    @property
    def running(self) -> bool:
        return self.api is not None

    def start(
        self,
        net_file: Path,
        route_file: Path,
        additional_files: Sequence[Path],
        seed: int,
        output_dir: Path | None = None,
    ) -> None:
        """Start SUMO at time 0 with a 1 s step; closes this object's previous run first.

        With ``output_dir``, SUMO writes ``tripinfo.xml`` (every vehicle, finished or not) and
        ``statistics.xml`` there when the run is closed.
        """
        global _libsumo_owner
        self.close()
        args = [
            "-n", str(net_file), "-r", str(route_file), "-a", ",".join(map(str, additional_files)),
            "--seed", str(int(seed)), "--begin", "0", "--step-length", "1",
            "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
            "--duration-log.disable", "true", "--collision.action", "warn",
        ]  # fmt: skip
        if output_dir is not None:
            output_dir = Path(output_dir)
            output_dir.mkdir(parents=True, exist_ok=True)
            args += [
                "--tripinfo-output", str(output_dir / "tripinfo.xml"),
                "--tripinfo-output.write-unfinished", "true",
                "--statistic-output", str(output_dir / "statistics.xml"),
            ]  # fmt: skip
        if self.backend == "libsumo":
            if _libsumo_owner is not None:
                raise SimulationError(
                    "a libsumo simulation is already running in this process (libsumo allows one per "
                    "process and would silently replace it): close() the other environment first, run "
                    "it in another process, or pass backend='traci'"
                )
            import libsumo

            try:
                libsumo.start([sumo_binary(), *args])
            except Exception as exc:  # libsumo raises TraCIException / FatalTraCIError
                _close_quietly(libsumo)
                raise SimulationError(f"SUMO failed to start: {_message(exc)}") from exc
            self.api = libsumo
            _libsumo_owner = self
        else:
            import traci

            label = f"signal_marl-{os.getpid()}-{next(_traci_labels)}"
            try:
                traci.start([sumo_binary(), *args], label=label, stdout=open(os.devnull, "w"))
            except Exception as exc:
                raise SimulationError(f"SUMO failed to start: {_message(exc)}") from exc
            self.api = traci.getConnection(label)
        self.time_s = 0

    def step(self) -> int:
        """Advance one simulated second and return the new time."""
        try:
            self.api.simulationStep()
        except Exception as exc:
            self.close()
            raise SimulationError(f"SUMO failed at t={self.time_s} s: {_message(exc)}") from exc
        self.time_s += 1
        return self.time_s

    def set_signal_state(self, tls_id: str, state: str) -> None:
        """Show a link-state string at a traffic light (used only by the signal controller)."""
        self.api.trafficlight.setRedYellowGreenState(tls_id, state)

    def set_signal_program(self, tls_id: str, program_id: str) -> None:
        """Hand a traffic light to one of SUMO's loaded programs (used only by the signal controller)."""
        self.api.trafficlight.setProgram(tls_id, program_id)

    def signal_phase_index(self, tls_id: str) -> int:
        """Index of the phase SUMO's program shows now."""
        return self.api.trafficlight.getPhase(tls_id)

    def lane_halting(self, lanes: Sequence[str]) -> list[int]:
        """Ground truth: vehicles slower than 0.1 m/s on each lane (SUMO's halting count)."""
        return [self.api.lane.getLastStepHaltingNumber(lane) for lane in lanes]

    def pending_vehicle_delays(self) -> dict[str, float]:
        """Vehicles still waiting to be inserted, with the time they have waited (s)."""
        vehicle = self.api.vehicle
        return {vid: vehicle.getDepartDelay(vid) for vid in self.api.simulation.getPendingVehicles()}

    def close(self) -> None:
        """End the run; safe to call when nothing is running."""
        global _libsumo_owner
        if self.api is None:
            return
        api, self.api = self.api, None
        if _libsumo_owner is self:
            _libsumo_owner = None
        _close_quietly(api)


def _close_quietly(api: Any) -> None:
    try:
        api.close()
    except Exception:  # noqa: BLE001 - SUMO may already be gone; closing must never fail.
        pass


def _message(exc: BaseException) -> str:
    text = str(exc).strip()
    return text or type(exc).__name__
