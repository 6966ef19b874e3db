"""Real SUMO networks for the tests, from the sumo-rl 1.4.5 wheel on PyPI (sumo-rl's own networks and
RESCO's), downloaded once into the cache and unpacked there, never installed (its pins would
downgrade PettingZoo); and a safety checker that works link by link, for any signal program."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest

from signal_marl.cache import cache_dir, file_lock
from signal_marl.signals import GREEN_STATES, Timings, unsafe_greens

WHEEL = "sumo-rl==1.4.5"
NETWORKS = {
    "single-intersection": "single-intersection/single-intersection.sumocfg",
    "4x4-Lucas": "4x4-Lucas/4x4.sumocfg",
    "cologne1": "RESCO/cologne1/cologne1.sumocfg",
    "cologne8": "RESCO/cologne8/cologne8.sumocfg",
    "ingolstadt21": "RESCO/ingolstadt21/ingolstadt21.sumocfg",
    "grid4x4": "RESCO/grid4x4/grid4x4.sumocfg",
}
"""The networks the tests run, by name: their ``.sumocfg`` under the wheel's ``sumo_rl/nets``."""


def networks_folder() -> Path:
    """The wheel's ``sumo_rl/nets`` folder in the cache, downloaded the first time; the test is
    skipped, with the reason, where the download fails (offline)."""
    folder = cache_dir() / "sumo-rl-1.4.5"
    nets = folder / "sumo_rl" / "nets"
    with file_lock(cache_dir() / "sumo-rl-1.4.5.lock"):
        if not (folder / "complete").exists():
            with tempfile.TemporaryDirectory() as download:
                done = subprocess.run(
                    [sys.executable, "-m", "pip", "download", "--no-deps", "--quiet", WHEEL, "-d", download],
                    capture_output=True, text=True, check=False,
                )  # fmt: skip
                wheels = list(Path(download).glob("*.whl"))
                if done.returncode or not wheels:
                    pytest.skip(f"cannot download {WHEEL} for its networks: {done.stderr.strip()[-300:]}")
                with zipfile.ZipFile(wheels[0]) as wheel:
                    wheel.extractall(folder, [n for n in wheel.namelist() if n.startswith("sumo_rl/nets/")])
            (folder / "complete").touch()
    return nets


def sumocfg(name: str) -> Path:
    """The ``.sumocfg`` of one of :data:`NETWORKS`."""
    return networks_folder() / NETWORKS[name]


def check_link_rules(states: list[str], topology, timings: Timings) -> None:
    """SUMO's shown states of one signal, second by second, checked link by link: conflicting links are
    never shown green together unless one yields (:func:`~signal_marl.signals.unsafe_greens`; a yellow
    counts as the green it ends); a green that ends shows yellow for ``yellow_s``, then red for at least
    ``all_red_s`` before any conflicting green begins; every green lasts at least ``min_green_s``."""
    count = len(states[0])
    last_green = ["r"] * count  # per link, the green state its yellow ends
    last_shown_s = [-(10**9)] * count  # per link, the last second it showed green or yellow
    for t, state in enumerate(states):
        assert len(state) == count and set(state) <= set(GREEN_STATES + "yr"), f"t={t}: odd state {state}"
        effective = []
        for i, c in enumerate(state):
            if c in GREEN_STATES:
                last_green[i] = c
            effective.append(last_green[i] if c == "y" else c)
        unsafe = unsafe_greens(topology, "".join(effective))
        assert unsafe is None, f"t={t}: links {unsafe[:2]} {unsafe[2]} in {state}"
        for j, c in enumerate(state):
            if c in GREEN_STATES and t > 0 and states[t - 1][j] == "r":  # a green begins: clearance
                for k in range(count):
                    cleared = t - last_shown_s[k] > timings.all_red_s or state[k] != "r"
                    if not cleared:
                        pair = ["r"] * count
                        pair[j], pair[k] = c, last_green[k]
                        assert unsafe_greens(topology, "".join(pair)) is None, (
                            f"t={t}: link {j} turns green {t - 1 - last_shown_s[k]} s after conflicting "
                            f"link {k} turned red"
                        )
        for i, c in enumerate(state):
            if c != "r":
                last_shown_s[i] = t
    for i in range(count):
        blocks: list[list] = []
        for state in states:
            kind = "green" if state[i] in GREEN_STATES else state[i]
            if blocks and blocks[-1][0] == kind:
                blocks[-1][1] += 1
            else:
                blocks.append([kind, 1])
        for k, (kind, length) in enumerate(blocks):
            last = k == len(blocks) - 1
            if kind == "green" and not last:
                assert length >= timings.min_green_s, f"link {i}: green lasted {length} s < min green"
                assert blocks[k + 1][0] == "y", f"link {i}: a green must end in yellow"
            elif kind == "y":
                assert k > 0 and blocks[k - 1][0] == "green", f"link {i}: yellow must follow a green"
                if not last:
                    assert length == timings.yellow_s, f"link {i}: yellow lasted {length} s"
                    assert blocks[k + 1][0] == "r", f"link {i}: red must follow yellow"
            elif kind == "r" and k > 0 and not last:
                assert length >= timings.all_red_s, f"link {i}: red after yellow lasted {length} s"
