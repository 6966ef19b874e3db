"""The one module that talks to SUMO: start with a seed, advance one second, close; and, for the
clairvoyant planner, read and edit the libsumo simulation that runs in this process.

Two backends share one interface. ``libsumo`` runs SUMO inside this process and is the fast default,
but SUMO allows only one such simulation per process (a second ``libsumo.start`` silently replaces the
first), so a second live libsumo simulation is refused here. ``traci`` runs SUMO as a child process over
a socket: several per process, several times slower.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import itertools
import os
import stat
import subprocess
import sys
import tempfile
import warnings
import weakref
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from signal_marl.errors import ConfigurationError, SimulationError

BACKENDS = ("libsumo", "traci")

_libsumo_owner: weakref.ref[Simulation] | None = None
"""The live libsumo simulation, held weakly: one dropped without close() does not block the next."""
_traci_labels = itertools.count()
GUI_DELAY_MS = 100
"""sumo-gui's pause after each simulated second (its Delay box changes it while it runs)."""


def sumo_binary(name: str = "sumo") -> str:
    """Path of a SUMO executable (``sumo``, ``netconvert``) from the eclipse-sumo wheel."""
    import sumo

    return os.path.join(sumo.SUMO_HOME, "bin", name)


class Simulation:
    """One SUMO run. ``api`` exposes SUMO's domains (``api.lane``, ``api.inductionloop``, ...)."""

    def __init__(self, backend: str = "libsumo", gui: bool = False) -> None:
        if backend not in BACKENDS:
            raise ConfigurationError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = "traci" if gui else backend  # sumo-gui is a program of its own: traci drives it
        self.gui = gui
        self.api: Any = None
        self.time_s = 0
        self._error_log: Path | None = None
        self._process: subprocess.Popen | None = None

    @property
    def running(self) -> bool:
        """Whether a simulation is running."""
        return self.api is not None

    def start(
        self,
        net_file: Path,
        route_files: Path | Sequence[Path],
        additional_files: Sequence[Path],
        seed: int,
        output_dir: Path | None = None,
        max_insertion_delay_s: int | None = None,
        temporary_dir: Path | None = None,
        begin_s: int = 0,
        extra_args: Sequence[str] = (),
    ) -> None:
        """Start SUMO at ``begin_s`` with a 1 s step; closes this object's previous run first.
        ``time_s`` counts the seconds simulated since ``begin_s``; ``extra_args`` are further SUMO
        options (a scenario's own).

        With ``output_dir``, SUMO writes ``tripinfo.xml`` (every vehicle, finished or not) and
        ``statistics.xml`` there when the run is closed. With ``max_insertion_delay_s``, vehicles that
        could not enter the network for that long are dropped (SUMO's ``--max-depart-delay``).
        """
        global _libsumo_owner
        self.close()
        routes = [route_files] if isinstance(route_files, str | os.PathLike) else list(route_files)
        defaults = {"--time-to-teleport": "-1", "--no-step-log": "true", "--no-warnings": "true",
                    "--duration-log.disable": "true"}  # fmt: skip
        given = set(extra_args[::2])
        args = [
            "-n", str(net_file), "-r", ",".join(map(str, routes)), "-a", ",".join(map(str, additional_files)),
            "--seed", str(int(seed)), "--begin", str(int(begin_s)), "--step-length", "1",
            *(arg for name, value in defaults.items() if name not in given for arg in (name, value)),
            *extra_args,
        ]  # fmt: skip
        if max_insertion_delay_s is not None:
            args += ["--max-depart-delay", str(int(max_insertion_delay_s))]
        # Collision checks change no vehicle's motion here (warnings are off); they only feed the
        # statistics output's collision count, and cost several per cent of a congested step.
        args += ["--collision.action", "warn" if output_dir is not None else "none"]
        if output_dir is not None:
            output_dir = Path(output_dir)
            output_dir.mkdir(parents=True, exist_ok=True)
            args += [
                "--tripinfo-output", str(output_dir / "tripinfo.xml"),
                "--tripinfo-output.write-unfinished", "true",
                "--statistic-output", str(output_dir / "statistics.xml"),
            ]  # fmt: skip
        fd, log = tempfile.mkstemp(prefix="signal_marl-sumo-", suffix=".log", dir=temporary_dir)
        os.close(fd)
        self._error_log = Path(log)
        self._owner_pid = os.getpid()
        # removed by close(), or when this object is garbage-collected or the interpreter exits unclosed
        self._remove_error_log = weakref.finalize(self, self._error_log.unlink, missing_ok=True)
        args += ["--error-log", log]
        if self.gui:  # started at once, closed at the run's end, one simulated second per GUI_DELAY_MS
            args += ["--start", "--quit-on-end", "--delay", str(GUI_DELAY_MS), "--window-size", "1200,800"]
        if self.backend == "libsumo":
            if _live_libsumo_owner() is not None:
                raise SimulationError(
                    "a libsumo simulation is already running in this process (libsumo allows one per "
                    "process and would silently replace it): close() the other environment first, run "
                    "it in another process, or pass backend='traci'"
                )
            self.api = self._start_libsumo(args, temporary_dir)
            _libsumo_owner = weakref.ref(self)
        else:
            self.api = self._start_traci(args)
        self.time_s = 0

    def _start_libsumo(self, args: list[str], temporary_dir: Path | None) -> Any:
        import libsumo

        # After a first libsumo run in this process SUMO no longer writes its --error-log, and a start
        # failure raises "Process Error" alone: its own words go to standard error, caught here.
        with tempfile.TemporaryFile(dir=temporary_dir) as printed:
            try:
                with _stderr_to(printed):
                    libsumo.start([sumo_binary(), *args])
            except Exception as exc:  # libsumo raises TraCIException / FatalTraCIError
                _close_quietly(libsumo)
                printed.seek(0)
                message = self._explain(exc, printed.read().decode(errors="replace"))
                raise SimulationError(f"SUMO failed to start: {message}") from exc
            printed.seek(0)
            if sys.stderr is not None:  # what SUMO said still shows
                sys.stderr.write(printed.read().decode(errors="replace"))
        return libsumo

    def _start_traci(self, args: list[str]) -> Any:
        import sumolib
        import traci

        port = sumolib.miscutils.getFreeSocketPort()
        process = subprocess.Popen(
            [sumo_binary("sumo-gui" if self.gui else "sumo"), *args, "--remote-port", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self._process = process
        label = f"signal_marl-{os.getpid()}-{next(_traci_labels)}"
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # traci prints its connection retries
                traci.connect(port=port, proc=process, waitBetweenRetries=0.05, numRetries=400, label=label)
        except Exception as exc:
            process.kill()
            process.wait()
            raise SimulationError(f"SUMO failed to start: {self._explain(exc)}") from exc
        return traci.getConnection(label)

    def _explain(self, exc: BaseException, printed: str = "") -> str:
        """SUMO's own error log if it wrote one, else what it ``printed`` to standard error, else the
        exception's text."""
        if self._process is not None:  # let a dying SUMO finish writing its log
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(timeout=5)
        logged = self._error_log.read_text().strip() if self._error_log and self._error_log.exists() else ""
        return logged or printed.strip() or _message(exc)

    def step(self) -> int:
        """Advance one simulated second and return the new time."""
        self.api.simulationStep()
        self.time_s += 1
        return self.time_s

    @contextlib.contextmanager
    def guard(self) -> Iterator[None]:
        """Turn SUMO's errors inside the block into `SimulationError` (and end the run)."""
        try:
            yield
        except self._sumo_errors() as exc:
            message = self._explain(exc)
            self.close()
            raise SimulationError(f"SUMO failed at t={self.time_s} s: {message}") from exc

    def _sumo_errors(self) -> tuple[type[BaseException], ...]:
        if self.backend == "libsumo":
            import libsumo

            return (libsumo.TraCIException, libsumo.FatalTraCIError)
        from traci import exceptions

        return (exceptions.TraCIException, exceptions.FatalTraCIError)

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

    def lane_vehicles(self, lane: str) -> dict[str, float]:
        """Ground truth: the vehicles on ``lane`` now, with their position along it (m)."""
        return {
            vid: self.api.vehicle.getLanePosition(vid) for vid in self.api.lane.getLastStepVehicleIDs(lane)
        }

    def remove_vehicles(self, vehicle_ids: Sequence[str]) -> None:
        """Take vehicles out of the network (as vehicles vanish from a probe: parked, turned off)."""
        for vid in vehicle_ids:
            self.api.vehicle.remove(vid)

    def pending_vehicle_delays(self) -> dict[str, float]:
        """Vehicles still waiting to be inserted, with the time they have waited (s)."""
        vehicle = self.api.vehicle
        return {vid: vehicle.getDepartDelay(vid) for vid in self.api.simulation.getPendingVehicles()}

    # -- read-only views of the run (for drawing it: signal_marl.rendering) -----------------------
    def lane_shapes(self) -> dict[str, tuple[tuple[tuple[float, float], ...], float]]:
        """Every lane (junctions' internal lanes too) as SUMO lays it out: centre line and width (m)."""
        lane = self.api.lane
        return {lid: (tuple(map(tuple, lane.getShape(lid))), lane.getWidth(lid)) for lid in lane.getIDList()}

    def net_bounds(self) -> tuple[float, float, float, float]:
        """The network's bounding box (m): ``(x_min, y_min, x_max, y_max)``."""
        (x0, y0), (x1, y1) = self.api.simulation.getNetBoundary()
        return x0, y0, x1, y1

    def signal_link_lanes(self) -> dict[str, tuple[tuple[str, str] | None, ...]]:
        """Per traffic light, the (incoming, outgoing) lane of each of its link indices (``None``: an
        unused index)."""
        tls = self.api.trafficlight
        return {
            t: tuple((links[0][0], links[0][1]) if links else None for links in tls.getControlledLinks(t))
            for t in tls.getIDList()
        }

    def signal_states(self) -> dict[str, str]:
        """Per traffic light, the link-state string it shows now (``"GrGr"``: one letter per link)."""
        tls = self.api.trafficlight
        return {t: tls.getRedYellowGreenState(t) for t in tls.getIDList()}

    def detector_spans(self) -> list[tuple[str, str, float, float]]:
        """Every detector as ``(id, lane, start, end)`` (m along the lane; an induction loop's start is
        its end)."""
        loops, areas = self.api.inductionloop, self.api.lanearea
        spans = [
            (d, loops.getLaneID(d), loops.getPosition(d), loops.getPosition(d)) for d in loops.getIDList()
        ]
        for d in areas.getIDList():
            start = areas.getPosition(d)
            spans.append((d, areas.getLaneID(d), start, start + areas.getLength(d)))
        return spans

    def vehicle_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every vehicle in the network: its front's position ``(n, 2)`` (m), heading ``(n,)`` (degrees
        clockwise from north) and speed ``(n,)`` (m/s), in SUMO's order."""
        vehicle = self.api.vehicle
        ids = vehicle.getIDList()
        xy = np.array([vehicle.getPosition(v) for v in ids], dtype=float).reshape(-1, 2)
        heading = np.array([vehicle.getAngle(v) for v in ids], dtype=float)
        return xy, heading, np.array([vehicle.getSpeed(v) for v in ids], dtype=float)

    def vehicles_on_edges(self, edges: Sequence[str]) -> list[tuple[str, str, float]]:
        """The vehicles on each of ``edges`` (junction lanes excluded), as ``(vehicle, edge, position
        along it in m)``."""
        edge, vehicle = self.api.edge, self.api.vehicle
        return [(v, e, vehicle.getLanePosition(v)) for e in edges for v in edge.getLastStepVehicleIDs(e)]

    def close(self) -> None:
        """End the run; safe to call when nothing is running."""
        global _libsumo_owner
        if self.api is None:
            return
        api, self.api = self.api, None
        if _libsumo_owner is not None and _libsumo_owner() is self:
            _libsumo_owner = None
        _close_quietly(api)
        if self._error_log is not None:
            if os.getpid() == self._owner_pid:  # a forked copy (fork_in_process) leaves it alone
                self._remove_error_log()
            self._error_log = None
        if self._process is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(timeout=5)
            self._process = None


def _close_quietly(api: Any) -> None:
    try:
        api.close()
    except Exception:  # noqa: BLE001 - SUMO may already be gone; closing must never fail.
        pass


@contextlib.contextmanager
def _stderr_to(file: Any) -> Iterator[None]:
    """Point this process's standard error (file descriptor 2, where SUMO inside libsumo writes) at
    ``file`` for the block."""
    if sys.stderr is not None:
        sys.stderr.flush()
    saved = os.dup(2)
    try:
        os.dup2(file.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _message(exc: BaseException) -> str:
    text = str(exc).strip()
    return text or type(exc).__name__


# The libsumo simulation that runs in this process, forked, read and edited without its Simulation
# object: for the clairvoyant planner (signal_marl.experimental.planning), which forks the process
# (fork_in_process) and edits each copy.

_OPEN_FILES = "/proc/self/fd"


def can_fork() -> bool:
    """Whether `fork_in_process` works on this system (Linux: ``os.fork`` and ``/proc``)."""
    return hasattr(os, "fork") and os.path.isdir(_OPEN_FILES)


def fork_in_process() -> int:
    """Fork this process, and with it the libsumo simulation it runs: ``0`` in the child, the child's
    pid in the parent, as `os.fork`. The child continues an identical copy of the simulation
    (the same vehicles, the same random numbers) that it may step and edit without touching the
    parent's: every open regular file gets a description of its own in the child, so that it neither
    moves the parent's read offsets (SUMO reads its route file as the simulation goes) nor writes
    into the parent's output files (those go to ``os.devnull``), and closing its copy leaves the
    parent's files alone. The child must end with `os._exit`, never unwinding into the
    parent's episode. Raises `SimulationError` unless a libsumo simulation runs here, and
    `ConfigurationError` where the system cannot fork (`can_fork`)."""
    require_in_process()
    if not can_fork():
        raise ConfigurationError("forking the simulation needs os.fork and /proc: Linux")
    with warnings.catch_warnings():  # (libsumo's and torch's threads are not used by the child)
        warnings.filterwarnings("ignore", "This process .* is multi-threaded", DeprecationWarning)
        pid = os.fork()
    if pid == 0:
        try:
            _detach_open_files()
        except BaseException:  # noqa: BLE001 - the child ends at once; the parent sees it fail
            os._exit(1)
    return pid


def _detach_open_files() -> None:
    """In a forked child: give every open regular file a description of its own (read-only ones at
    the same offset, the others on ``os.devnull``)."""
    for name in os.listdir(_OPEN_FILES):
        fd = int(name)
        if fd <= 2:
            continue
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                continue
            flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        except OSError:
            continue  # the listing's own descriptor, closed meanwhile
        if flags & os.O_ACCMODE == os.O_RDONLY:
            own = os.open(os.readlink(f"{_OPEN_FILES}/{fd}"), os.O_RDONLY)
            os.lseek(own, os.lseek(fd, 0, os.SEEK_CUR), os.SEEK_SET)
        else:
            own = os.open(os.devnull, os.O_WRONLY)
        os.dup2(own, fd)
        os.close(own)


def _live_libsumo_owner() -> Simulation | None:
    return _libsumo_owner() if _libsumo_owner is not None else None


def _in_process() -> Any:
    """The libsumo API of the simulation this process runs (`SimulationError` if none runs)."""
    owner = _live_libsumo_owner()
    if owner is None or not owner.running:
        raise SimulationError("no libsumo simulation runs in this process")
    return owner.api


def require_in_process() -> None:
    """Raise `SimulationError` unless a libsumo simulation runs in this process."""
    _in_process()


def signal_links(tls_id: str) -> list[tuple[str, str, str]]:
    """The (incoming lane, outgoing lane, internal lane) of each link a traffic light controls."""
    return [tuple(link) for links in _in_process().trafficlight.getControlledLinks(tls_id) for link in links]


def lane_length(lane: str) -> float:
    """A lane's length (m)."""
    return _in_process().lane.getLength(lane)


def vehicles_within(start_m: Mapping[str, float], lanes: frozenset[str]) -> frozenset[str]:
    """The vehicles on one of ``lanes``, or on a lane of ``start_m`` at or past its position there."""
    vehicle = _in_process().vehicle

    def within(v: str) -> bool:
        lane = vehicle.getLaneID(v)
        return lane in lanes or (lane in start_m and vehicle.getLanePosition(v) >= start_m[lane])

    return frozenset(filter(within, vehicle.getIDList()))


def remove_vehicles_except(known: frozenset[str]) -> None:
    """Remove every vehicle, inserted or waiting to be, that is not in ``known``."""
    api = _in_process()
    for v in (*api.vehicle.getIDList(), *api.simulation.getPendingVehicles()):
        if v not in known:
            api.vehicle.remove(v)


def pending_vehicle_count() -> int:
    """Vehicles waiting to be inserted."""
    return len(_in_process().simulation.getPendingVehicles())


class TimeLossMeter:
    """The time vehicles lose from its start on, as SUMO counts it for each trip (``timeLoss``: slowed
    as well as stopped, braking and pulling away), read after every step through one context
    subscription on the signal's junction. A vehicle that leaves the network within a step (a change
    is one 15 s step) keeps its loss as last read: the loss of its last seconds, pulling away on its
    exit lane, is not counted (about 5% of all the time lost under actuated control).

    ``known``: count only these vehicles (a sighted rollout removes the others)."""

    _EVERYWHERE_M = 1e7

    def __init__(self, tls_id: str, known: frozenset[str] | None = None) -> None:
        self._api = api = _in_process()
        [self.junction, *others] = api.trafficlight.getControlledJunctions(tls_id)
        if others:
            raise ConfigurationError(
                f"signal {tls_id} controls several junctions: {[self.junction, *others]}"
            )
        self.known = known
        api.junction.subscribeContext(
            self.junction, api.CMD_GET_VEHICLE_VARIABLE, self._EVERYWHERE_M, (api.VAR_TIMELOSS,)
        )
        self.start_s = self._read()
        """Each vehicle's time loss at the start."""
        self.last_s = dict(self.start_s)
        """Each vehicle's time loss when last read (at its last step, for those that left)."""

    def _read(self) -> dict[str, float]:
        states = self._api.junction.getContextSubscriptionResults(self.junction)
        known, time_loss = self.known, self._api.VAR_TIMELOSS
        return {v: state[time_loss] for v, state in states.items() if known is None or v in known}

    def update(self) -> None:
        """Read the step just simulated."""
        self.last_s.update(self._read())

    def total_s(self) -> float:
        """Vehicle-seconds lost since the start."""
        start = self.start_s
        return sum(loss - start.get(v, 0.0) for v, loss in self.last_s.items())
