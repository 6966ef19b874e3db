"""Seeing a run: frames of the network drawn from SUMO's own geometry, and the checks of a render mode.

``render_mode="rgb_array"`` draws each frame with numpy over a background that matplotlib's Agg
canvas draws once (no display needed): the lanes as SUMO lays them out, the detectors (advance
loops, stop-bar presence zones, stop-bar and discharge loops), the vehicles (blue moving, purple
halted, never drawn thinner than `MIN_VEHICLE_PX`) and, at each stop line, one signal head
per link in the colour the signal shows now (green ``G``, dark green permissive ``g``, yellow,
red), with the simulated time since the start in the top left corner. ``render_mode="human"`` runs
sumo-gui instead, which shows every second itself.

Everything is read through `Simulation`'s read-only methods; nothing
here changes the simulation.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from signal_marl.errors import ConfigurationError, EnvStateError
from signal_marl.simulation import Simulation

RENDER_MODES = ("human", "rgb_array")
"""The render modes besides ``None`` (no rendering), as PettingZoo's ``metadata["render_modes"]``."""
RENDER_FPS = 10
"""Frames per second of a recorded video, one frame per simulated second: ten times real time."""
FRAME_PX = 1024
"""The longer side of a frame (px); the other follows the network's shape (a multiple of 16)."""
REGION_MARGIN_M = 50.0
"""A frame shows the signals and detectors with this much road around them (m)."""
MIN_LANE_PX = 4.0
"""A lane is drawn at least this wide (px)."""
MIN_VEHICLE_PX = (5.0, 3.0)
"""A vehicle is drawn at least this long and wide (px), so that it shows on a large network."""
VEHICLE_SIZE_M = (5.0, 1.8)
"""Length and width a vehicle is drawn at (m), SUMO's default passenger car."""
HALTING_SPEED_M_S = 0.1
"""A vehicle slower than this is drawn as halted (SUMO's halting threshold)."""

DETECTOR_KINDS = {
    "adv_": "advance loop",
    "pres_": "stop-bar presence zone",
    "sb_": "stop-bar loop",
    "dis_": "discharge loop",
}
"""The detectors drawn, by the prefix of their id (as `write_detector_file`
names them); the queue zones and radar cells, which span the approach, are not drawn."""

BACKGROUND = (245, 245, 240)
"""The frames' colours (RGB, 0-255): the ground, ..."""
LANE = (150, 150, 150)
JUNCTION_LANE = (175, 175, 175)
MOVING = (25, 85, 200)
"""... a vehicle moving, ..."""
HALTED = (125, 30, 150)
"""... a halted one (slower than `HALTING_SPEED_M_S`), ..."""
LOOP = (0, 140, 170)
"""... an induction loop, ..."""
ZONE = (160, 215, 205)
"""... a lane-area detector's zone, ..."""
TEXT = (30, 30, 30)
"""... and the clock's text."""
SIGNAL_COLOURS = {
    "G": (0, 200, 0), "g": (0, 110, 0), "y": (250, 200, 0), "Y": (250, 200, 0), "r": (220, 0, 0),
    "R": (220, 0, 0), "u": (255, 130, 0), "s": (150, 0, 150), "o": (130, 70, 0), "O": (0, 230, 230),
}  # fmt: skip
"""RGB of each letter of SUMO's link-state string, as sumo-gui shows it."""
_UNKNOWN_SIGNAL = (120, 120, 120)
_SAMPLE_PX = 0.7
"""Rectangles are drawn by sampling them this densely (px): no pixel they cover is missed at any angle."""


def check_render_mode(mode: object) -> None:
    """Refuse a render mode PettingZoo's convention does not name, and ``"human"`` without a display."""
    if mode is not None and mode not in RENDER_MODES:
        raise ConfigurationError(
            f"unknown render_mode {mode!r}; valid: None (no rendering), 'rgb_array' (env.render() returns "
            "each frame as an array, no display needed) or 'human' (sumo-gui shows the run in a window)"
        )
    if mode == "human" and not display_available():
        raise ConfigurationError(
            "render_mode='human' opens sumo-gui in a window, but this session has no display (DISPLAY is "
            "not set): use render_mode='rgb_array' for frames as arrays, or record a video with "
            "'signal-marl run --video out.mp4'; or run under a virtual display (xvfb-run python ...)"
        )


def display_available() -> bool:
    """Whether a window can open: on Linux and other X11 systems only with ``DISPLAY`` set."""
    return sys.platform in ("win32", "darwin") or bool(os.environ.get("DISPLAY"))


@dataclass(frozen=True)
class Detector:
    """A detector as drawn: its id, kind (`DETECTOR_KINDS`), lane and stretch along it (m)."""

    id: str
    kind: str
    lane: str
    start_m: float
    end_m: float


@dataclass(frozen=True)
class NetworkGeometry:
    """The network as SUMO lays it out (m): lane centre lines and widths, the bounding box, each
    traffic light's links, and the detectors drawn."""

    lanes: dict[str, tuple[np.ndarray, float]]
    bounds: tuple[float, float, float, float]
    signal_links: dict[str, tuple[tuple[str, str] | None, ...]]
    """Per traffic light, the (incoming, outgoing) lane of each link index (``None``: unused)."""
    detectors: tuple[Detector, ...]

    @classmethod
    def read(cls, simulation: Simulation) -> NetworkGeometry:
        """Read the geometry of a running simulation."""
        lanes = {lane: (np.array(shape, dtype=float), width) for lane, (shape, width) in
                 simulation.lane_shapes().items()}  # fmt: skip
        detectors = tuple(
            Detector(d, kind, lane, start, end)
            for d, lane, start, end in sorted(simulation.detector_spans())
            for prefix, kind in DETECTOR_KINDS.items()
            if d.startswith(prefix)
        )
        return cls(lanes, simulation.net_bounds(), simulation.signal_link_lanes(), detectors)

    def region(self, margin_m: float = REGION_MARGIN_M) -> tuple[float, float, float, float]:
        """What a frame shows (m): the box around the signals' stop lines and the detectors, ``margin_m``
        wider on every side, within the network's bounds (the whole network if it has neither)."""
        points = [
            self.stop_line(link[0])[0] for links in self.signal_links.values() for link in links if link
        ]
        points += [self.point_along(d.lane, d.start_m)[0] for d in self.detectors]
        x0, y0, x1, y1 = self.bounds
        if not points:
            return x0, y0, x1, y1
        low, high = np.min(points, axis=0) - margin_m, np.max(points, axis=0) + margin_m
        return max(x0, low[0]), max(y0, low[1]), min(x1, high[0]), min(y1, high[1])

    def stop_line(self, lane: str) -> tuple[np.ndarray, np.ndarray]:
        """The end of ``lane`` (m) and its direction of travel there (a unit vector)."""
        shape = self.lanes[lane][0]
        return shape[-1], _unit(shape[-1] - shape[-2])

    def point_along(self, lane: str, position_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The point ``position_m`` along ``lane`` (clamped to it) and the direction of travel there."""
        shape = self.lanes[lane][0]
        lengths = np.hypot(*np.diff(shape, axis=0).T)
        ends = np.cumsum(lengths)
        k = min(int(np.searchsorted(ends, position_m)), len(lengths) - 1)
        into = np.clip(position_m - (ends[k] - lengths[k]), 0.0, lengths[k])
        direction = _unit(shape[k + 1] - shape[k])
        return shape[k] + direction * into, direction

    def stretch(self, lane: str, start_m: float, end_m: float) -> np.ndarray:
        """The part of ``lane``'s centre line from ``start_m`` to ``end_m`` (m along it), as points."""
        shape = self.lanes[lane][0]
        along = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(shape, axis=0).T))))
        inner = shape[(along > start_m) & (along < end_m)]
        return np.array([self.point_along(lane, start_m)[0], *inner, self.point_along(lane, end_m)[0]])


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = float(np.hypot(*vector))
    return vector / norm if norm > 0 else np.array([1.0, 0.0])


class FramePainter:
    """Draws frames of one network: the still parts once, the vehicles, signal heads and clock each
    frame. Frames are ``(height, width, 3)`` uint8 with the longer side `FRAME_PX`."""

    def __init__(self, geometry: NetworkGeometry, frame_px: int = FRAME_PX) -> None:
        self.geometry = geometry
        x0, y0, x1, y1 = geometry.region()
        self.scale = frame_px / max(x1 - x0, y1 - y0)  # px per m
        self.width = _multiple_of_16((x1 - x0) * self.scale)
        self.height = _multiple_of_16((y1 - y0) * self.scale)
        self._origin = (x0, y0 + self.height / self.scale)  # the top left corner (m)
        self._background = self._draw_background()
        self._head_pixels, self._head_links = self._signal_heads()

    def pixel_of(self, xy: np.ndarray) -> np.ndarray:
        """Row and column (``(..., 2)`` integers) of points ``(..., 2)`` in m."""
        xy = np.asarray(xy, dtype=float)
        col = (xy[..., 0] - self._origin[0]) * self.scale
        row = (self._origin[1] - xy[..., 1]) * self.scale
        return np.floor(np.stack([row, col], axis=-1)).astype(np.int64)

    def lane_px(self, lane: str) -> float:
        """The width a lane is drawn at (px)."""
        return max(self.geometry.lanes[lane][1] * self.scale, MIN_LANE_PX)

    def frame(
        self,
        states: dict[str, str],
        vehicles: tuple[np.ndarray, np.ndarray, np.ndarray],
        time_s: int,
    ) -> np.ndarray:
        """A frame: the signals showing ``states``, the vehicles ``(front xy, heading, speed)`` of
        `vehicle_poses`, the clock at ``time_s``."""
        image = self._background.copy()
        flat = image.reshape(-1, 3)
        xy, heading, speed = vehicles
        if len(xy):
            radians = np.radians(heading)
            forward = np.stack([np.sin(radians), np.cos(radians)], axis=-1)  # (dx, dy) in m
            length_px = max(VEHICLE_SIZE_M[0] * self.scale, MIN_VEHICLE_PX[0])
            width_px = max(VEHICLE_SIZE_M[1] * self.scale, MIN_VEHICLE_PX[1])
            pixels = self._footprints(xy, forward, (-length_px, 0.0), (-width_px / 2, width_px / 2))
            halted = speed < HALTING_SPEED_M_S
            for mine, colour in ((~halted, MOVING), (halted, HALTED)):
                chosen = pixels[mine].ravel()
                flat[chosen[chosen >= 0]] = colour
        if len(self._head_links):
            link_colours = np.array(
                [SIGNAL_COLOURS.get(states.get(tls, "")[i : i + 1], _UNKNOWN_SIGNAL) for tls, i in
                 self._head_links], dtype=np.uint8,
            )  # fmt: skip
            flat[self._head_pixels[:, 0]] = link_colours[self._head_pixels[:, 1]]
        _write_clock(image, time_s)
        return image

    def _footprints(
        self,
        front: np.ndarray,
        forward: np.ndarray,
        along_px: tuple[float, float],
        across_px: tuple[float, float],
    ) -> np.ndarray:
        """The pixels of rectangles ``along_px`` (from ``front``, in the ``forward`` direction) by
        ``across_px`` (to the right of it): flat indices, ``(rectangles, samples)``."""
        u = np.arange(along_px[0], along_px[1], _SAMPLE_PX) + _SAMPLE_PX / 2
        v = np.arange(across_px[0], across_px[1], _SAMPLE_PX) + _SAMPLE_PX / 2
        uu, vv = (a.ravel() for a in np.meshgrid(u, v))
        right = np.stack([forward[:, 1], -forward[:, 0]], axis=-1)
        points = (
            front[:, None, :]
            + (forward[:, None, :] * uu[None, :, None] + right[:, None, :] * vv[None, :, None]) / self.scale
        )
        return self._flat(self.pixel_of(points))

    def _flat(self, pixels: np.ndarray) -> np.ndarray:
        """Flat indices of ``(..., 2)`` pixels; -1 off the frame."""
        inside = (pixels[..., 0] >= 0) & (pixels[..., 0] < self.height) & (pixels[..., 1] >= 0)
        inside &= pixels[..., 1] < self.width
        return np.where(inside, pixels[..., 0] * self.width + pixels[..., 1], -1)

    def _signal_heads(self) -> tuple[np.ndarray, list[tuple[str, int]]]:
        """The heads' pixels, as rows ``(flat index, head)``, and each head's ``(signal, link index)``:
        one bar at each incoming lane's stop line, split across the lane among the lane's links."""
        rows, heads = [], []
        for tls, links_of in sorted(self.geometry.signal_links.items()):
            lanes = [link[0] if link else None for link in links_of]
            for lane in dict.fromkeys(lane for lane in lanes if lane is not None):
                links = [i for i, own in enumerate(lanes) if own == lane]
                end, forward = self.geometry.stop_line(lane)
                width_px = self.lane_px(lane)
                depth_px = max(3.0 * self.scale, 4.0)
                for j, link in enumerate(links):
                    across = (
                        -width_px / 2 + j * width_px / len(links),
                        -width_px / 2 + (j + 1) * width_px / len(links),
                    )
                    pixels = self._footprints(end[None, :], forward[None, :], (-depth_px, 0.0), across)[0]
                    pixels = np.unique(pixels[pixels >= 0])
                    rows.append(np.stack([pixels, np.full(len(pixels), len(heads))], axis=-1))
                    heads.append((tls, link))
        return (np.concatenate(rows) if rows else np.empty((0, 2), dtype=np.int64)), heads

    def head_pixel(self, tls: str, link: int) -> tuple[int, int]:
        """Row and column of a pixel of the signal head of ``tls``'s link index ``link``."""
        head = self._head_links.index((tls, link))
        flat = int(self._head_pixels[self._head_pixels[:, 1] == head][0, 0])
        return divmod(flat, self.width)

    def _draw_background(self) -> np.ndarray:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        dpi = 100
        fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi, facecolor=unit_rgb(BACKGROUND))
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        ax.set_xlim(self._origin[0], self._origin[0] + self.width / self.scale)
        ax.set_ylim(self._origin[1] - self.height / self.scale, self._origin[1])
        points = 72.0 / dpi  # line widths are in points
        draw_network(ax, self.geometry, lambda lane: self.lane_px(lane) * points, points)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def draw_network(
    ax: Any,
    geometry: NetworkGeometry,
    lane_width: Callable[[str], float],
    point_px: float,
    loops: bool = True,
) -> dict[str, Any]:
    """Draw the lanes and detectors of ``geometry`` on matplotlib axes in metres (the induction loops
    only with ``loops``); ``lane_width(lane)`` gives a lane's line width in points, ``point_px`` how
    many points a pixel is. Returns one artist per kind drawn (``"lane"`` and `DETECTOR_KINDS`'
    kinds), for a legend."""
    from matplotlib.collections import LineCollection

    inner = sorted(lane for lane in geometry.lanes if lane.startswith(":"))
    outer = sorted(lane for lane in geometry.lanes if not lane.startswith(":"))
    artists: dict[str, Any] = {}
    for lanes, colour in ((inner, JUNCTION_LANE), (outer, LANE)):
        artists["lane"] = ax.add_collection(
            LineCollection([geometry.lanes[lane][0] for lane in lanes], colors=[unit_rgb(colour)],
                           linewidths=[lane_width(lane) for lane in lanes], capstyle="butt")
        )  # fmt: skip
    for kind in DETECTOR_KINDS.values():
        mine = [d for d in geometry.detectors if d.kind == kind]
        if not mine:
            continue
        if all(d.end_m > d.start_m for d in mine):  # a zone: a band along the lane
            segments = [geometry.stretch(d.lane, d.start_m, d.end_m) for d in mine]
            widths = [0.6 * lane_width(d.lane) for d in mine]
            artists[kind] = ax.add_collection(
                LineCollection(segments, colors=[unit_rgb(ZONE)], linewidths=widths, capstyle="butt")
            )
            continue
        if not loops:
            continue
        segments, widths = [], []
        for d in mine:  # a loop: a bar across the lane
            centre, forward = geometry.point_along(d.lane, d.start_m)
            half = 0.5 * lane_width(d.lane) / point_px / _px_per_m(ax)
            right = np.array([forward[1], -forward[0]])
            segments.append([centre - half * right, centre + half * right])
            widths.append(max(2.0, 1.2 * _px_per_m(ax)) * point_px)
        artists[kind] = ax.add_collection(
            LineCollection(segments, colors=[unit_rgb(LOOP)], linewidths=widths, capstyle="butt")
        )
    return artists


def _px_per_m(ax: Any) -> float:
    """How many pixels a metre is on ``ax`` (its x limits over its width)."""
    x0, x1 = ax.get_xlim()
    return ax.get_window_extent().width / (x1 - x0)


def unit_rgb(colour: tuple[int, int, int]) -> tuple[float, float, float]:
    """A 0-255 RGB colour as matplotlib's 0-1."""
    return tuple(c / 255 for c in colour)


def _multiple_of_16(px: float) -> int:
    """Video encoders want frame sides in multiples of 16."""
    return max(16, 16 * int(np.ceil(px / 16)))


# 3 x 5 digits, one string a row ("#" lit), for the clock in the frame's corner
_GLYPHS = {
    "0": ("###", "#.#", "#.#", "#.#", "###"), "1": (".#.", "##.", ".#.", ".#.", "###"),
    "2": ("###", "..#", "###", "#..", "###"), "3": ("###", "..#", "###", "..#", "###"),
    "4": ("#.#", "#.#", "###", "..#", "..#"), "5": ("###", "#..", "###", "..#", "###"),
    "6": ("###", "#..", "###", "#.#", "###"), "7": ("###", "..#", "..#", "..#", "..#"),
    "8": ("###", "#.#", "###", "#.#", "###"), "9": ("###", "#.#", "###", "..#", "###"),
    ":": ("...", ".#.", "...", ".#.", "..."),
}  # fmt: skip
_GLYPH_PX = 3  # each cell of a glyph is drawn 3 px square
_GLYPH_CELLS = {
    char: np.kron(
        np.array([[c == "#" for c in row] for row in rows]), np.ones((_GLYPH_PX, _GLYPH_PX), dtype=bool)
    )
    for char, rows in _GLYPHS.items()
}


def _write_clock(image: np.ndarray, time_s: int) -> None:
    """Write ``h:mm:ss`` in the top left corner of ``image``."""
    hours, rest = divmod(int(time_s), 3600)
    text = f"{hours}:{rest // 60:02d}:{rest % 60:02d}"
    x = y = 2 * _GLYPH_PX
    for char in text:
        cells = _GLYPH_CELLS[char]
        window = image[y : y + cells.shape[0], x : x + cells.shape[1]]
        window[cells[: window.shape[0], : window.shape[1]]] = TEXT
        x += 4 * _GLYPH_PX


class SumoView:
    """A read-only view of an environment's simulation: frames (`frame`), geometry, signal
    states and vehicles, and ``listeners`` called after every simulated second (a video records each
    one). The geometry is read once, at the first use after the run has started."""

    def __init__(self, simulation: Simulation, frame_px: int = FRAME_PX) -> None:
        self._simulation = simulation
        self._frame_px = frame_px
        self._painter: FramePainter | None = None
        self.listeners: list[Callable[[], None]] = []
        """Called after every simulated second, in order (add one; remove it when done)."""

    def _require_running(self) -> Simulation:
        if not self._simulation.running:
            raise EnvStateError("no simulation is running: call reset() first")
        return self._simulation

    @property
    def painter(self) -> FramePainter:
        """What draws the frames (its geometry, scale and frame size)."""
        if self._painter is None:
            self._painter = FramePainter(NetworkGeometry.read(self._require_running()), self._frame_px)
        return self._painter

    @property
    def geometry(self) -> NetworkGeometry:
        """Lanes, detectors and signals as SUMO lays them out."""
        return self.painter.geometry

    def frame(self) -> np.ndarray:
        """The run now, as an ``(height, width, 3)`` uint8 image (the same shape every frame)."""
        simulation = self._require_running()
        return self.painter.frame(simulation.signal_states(), simulation.vehicle_poses(), simulation.time_s)

    def signal_states(self) -> dict[str, str]:
        """Per traffic light, the link-state string it shows now."""
        return self._require_running().signal_states()

    def vehicle_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every vehicle's front ``(n, 2)`` (m), heading ``(n,)`` (degrees clockwise from north) and
        speed ``(n,)`` (m/s)."""
        return self._require_running().vehicle_poses()

    def vehicles_on_edges(self, edges: Sequence[str]) -> list[tuple[str, str, float]]:
        """``(vehicle, edge, position in m)`` of the vehicles on each of ``edges``."""
        return self._require_running().vehicles_on_edges(edges)

    @property
    def time_s(self) -> int:
        """Seconds simulated since the start."""
        return self._simulation.time_s
