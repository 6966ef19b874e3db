"""Rendering (PettingZoo's render modes): frames drawn from SUMO's geometry, signal heads in the colours
the signal shows, determinism, and the bad inputs (unknown mode, ``"human"`` without a display)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import signal_marl
from signal_marl import ConfigurationError
from signal_marl.controllers import make_controller
from signal_marl.errors import EnvStateError
from signal_marl.rendering import HALTED, MOVING, SIGNAL_COLOURS, VEHICLE_SIZE_M
from signal_marl.runner import run_one

pytestmark = pytest.mark.sumo

KEEP, CHANGE = 0, 1
# douglas-70th-v0's signal C: link 0 serves E2C_0, 1 S2C_0, 2 W2C_0, 3 N2C_0 (SUMO's link order);
# phase 0 (2+6) gives the west-east links 0 and 2 green, phase 1 (4+8) the north-south links 1 and 3
WEST_EAST, NORTH_SOUTH = (0, 2), (1, 3)


def _head_colours(env, links) -> list[tuple[int, ...]]:
    frame = env.render()
    painter = env.view.painter
    return [tuple(int(c) for c in frame[painter.head_pixel("C", link)]) for link in links]


def test_metadata_and_the_render_mode_follow_pettingzoo(make_env):
    env = make_env(render_mode=None, duration_s=30)
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    assert env.metadata["render_fps"] == 10
    assert env.render_mode is None
    env.reset(seed=0)
    assert env.render() is None
    assert make_env(render_mode="rgb_array").render_mode == "rgb_array"
    assert signal_marl.env("douglas-70th-v0", render_mode="rgb_array").unwrapped.render_mode == "rgb_array"


def test_frames_have_one_shape_and_dtype_and_show_the_vehicles_where_sumo_has_them(make_env):
    env = make_env(render_mode="rgb_array", demand="1700")
    with pytest.raises(EnvStateError, match="reset"):
        env.render()
    env.reset(seed=3)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape == (1024, 1024, 3)  # the longer side is FRAME_PX; douglas-70th's region is square
    for _ in range(40):
        env.step(dict.fromkeys(env.agents, KEEP))  # the north-south street queues behind its red
    frame = env.render()
    assert frame.shape == first.shape and frame.dtype == np.uint8
    xy, heading, speed = env.view.vehicle_poses()
    assert len(xy) > 20 and (speed < 0.1).any() and (speed > 1).any()
    painter = env.view.painter
    radians = np.radians(heading)
    middle = xy - 0.5 * VEHICLE_SIZE_M[0] * np.stack([np.sin(radians), np.cos(radians)], axis=-1)
    shown = 0
    for (row, col), moving in zip(painter.pixel_of(middle), speed >= 0.1, strict=True):
        if 0 <= row < frame.shape[0] and 0 <= col < frame.shape[1]:
            shown += 1
            assert tuple(frame[row, col]) == (MOVING if moving else HALTED)
    assert shown > 10
    halted_px = np.all(frame == HALTED, axis=-1).sum()
    assert halted_px > 20 * 5 * 3  # many halted vehicles, each at least 5 x 3 px


def test_signal_heads_show_green_yellow_all_red_then_the_other_green_on_a_hand_checked_change(make_env):
    env = make_env(render_mode="rgb_array", duration_s=120)
    env.reset(seed=0)  # t = 10 s: phase 0 (west-east) has run its minimum green
    green, yellow, red = SIGNAL_COLOURS["G"], SIGNAL_COLOURS["y"], SIGNAL_COLOURS["r"]
    assert _head_colours(env, WEST_EAST) == [green, green]
    assert _head_colours(env, NORTH_SOUTH) == [red, red]
    seen = []
    env.view.listeners.append(lambda: seen.append((env.time_s, *_head_colours(env, (0, 1)))))
    env.step({"C": CHANGE})  # yellow 4 s, all-red 1 s, then the north-south minimum green (10 s)
    assert [t for t, *_ in seen] == list(range(11, 26))
    expected = [(yellow, red)] * 4 + [(red, red)] + [(red, green)] * 10  # (link 0 W-E, link 1 N-S)
    assert [tuple(colours) for _, *colours in seen] == expected
    assert env.view.signal_states()["C"] == "rGrG"


def test_frames_are_the_same_for_the_same_seed_and_change_as_the_run_goes(make_env):
    def frames(seed: int) -> list[np.ndarray]:
        env = make_env(render_mode="rgb_array", demand="1700", duration_s=90)
        env.reset(seed=seed)
        out = [env.render()]
        while env.agents:
            env.step({"C": CHANGE if len(out) % 4 == 0 else KEEP})
            out.append(env.render())
        env.close()
        return out

    first, again, other = frames(5), frames(5), frames(6)
    assert len(first) == len(again) > 5
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not np.array_equal(first[-1], first[0])  # vehicles moved, the clock ran
    assert not all(np.array_equal(a, b) for a, b in zip(first, other, strict=False))


def test_drawing_every_second_leaves_the_run_as_it_was():
    controller = make_controller("actuated")
    plain = run_one(controller, "douglas-70th-v0", "1700", 4, duration_s=600)
    frames = []
    drawn = run_one(controller, "douglas-70th-v0", "1700", 4, 600, lambda view: frames.append(view.frame()))
    assert len(frames) == 600
    assert plain.greens == drawn.greens and plain.steps == drawn.steps and plain.vehicles == drawn.vehicles
    assert {k: v for k, v in plain.summary.items() if k != "wall_s"} == {
        k: v for k, v in drawn.summary.items() if k != "wall_s"
    }


@pytest.mark.parametrize("mode", ["rgb", "RGB_ARRAY", "ansi", 1])
def test_an_unknown_render_mode_is_refused_with_the_valid_ones(mode):
    with pytest.raises(ConfigurationError, match=r"unknown render_mode .*'rgb_array'.*'human'"):
        signal_marl.parallel_env("douglas-70th-v0", render_mode=mode)


def test_human_without_a_display_is_refused_and_points_to_rgb_array_and_video(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    for make in (signal_marl.parallel_env, signal_marl.env):
        with pytest.raises(ConfigurationError) as refused:
            make("douglas-70th-v0", render_mode="human")
        message = str(refused.value)
        assert "no display" in message and "render_mode='rgb_array'" in message and "--video" in message


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs xvfb-run (Debian's xvfb) for a display")
def test_human_drives_sumo_gui_and_pettingzoo_s_render_test_passes_under_a_virtual_display():
    script = textwrap.dedent(
        """
        import functools
        from pettingzoo.test import render_test
        import signal_marl
        env = signal_marl.parallel_env("douglas-70th-v0", render_mode="human", duration_s=40)
        env.reset(seed=0)
        assert env.render() is None and env.view._simulation.backend == "traci"
        while env.agents:
            env.step({"C": 1})
        print("ran", env.time_s, env.view.signal_states()["C"])
        env.close()
        render_test(functools.partial(signal_marl.env, "douglas-70th-v0", duration_s=20))
        print("render_test passed")
        """
    )
    done = subprocess.run(
        ["xvfb-run", "-a", sys.executable, "-c", script], capture_output=True, text=True, timeout=180
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[:2] == ["ran", "40"] and "render_test passed" in done.stdout
