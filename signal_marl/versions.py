"""The versions of the software that sets a run's numbers, for reports and checkpoints."""

from __future__ import annotations

import importlib.metadata
import os
import platform

SOFTWARE = ("signal_marl", "eclipse-sumo", "libsumo", "pettingzoo", "torch", "torchrl", "tensordict", "numpy")
"""The distributions whose versions are recorded."""


def software_versions() -> dict[str, str]:
    """The installed version of each of :data:`SOFTWARE` (``"not installed"`` for one that is not),
    Python's, and the platform with the processors this process may use."""
    versions = {}
    for name in SOFTWARE:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return versions | {
        "python": platform.python_version(),
        "platform": f"{platform.system()} {platform.machine()}, {usable} processors",
    }
