"""The versions of the software that sets a run's numbers, for reports and checkpoints."""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import platform
from pathlib import Path

SOFTWARE = ("signal_marl", "eclipse-sumo", "libsumo", "pettingzoo", "torch", "torchrl", "tensordict", "numpy")
"""The distributions whose versions are recorded."""


def software_versions() -> dict[str, str]:
    """The installed version of each of `SOFTWARE` (``"not installed"`` for one that is not),
    the digest of the package's source (`source_digest`), Python's, and the platform with the
    processors this process may use."""
    versions = {}
    for name in SOFTWARE:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return versions | {
        "signal_marl source": source_digest(),
        "python": platform.python_version(),
        "platform": f"{platform.system()} {platform.machine()}, {usable} processors",
    }


@functools.cache
def source_digest() -> str:
    """The first 12 hex digits of a SHA-256 over the package's Python files and the network sources
    beside it: two runs of one version number whose code or networks differ get different digests."""
    from signal_marl.network import networks_root

    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for root in (package, networks_root()):
        for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".xml", ".csv")):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]
