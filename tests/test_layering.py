"""The architecture's rule that only the simulation module imports libsumo or traci (DESIGN.md,
section 2)."""

from __future__ import annotations

import ast
from pathlib import Path

import signal_marl

SUMO_APIS = {"libsumo", "traci"}


def _imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module.split(".")[0])
    return names


def test_only_the_simulation_module_imports_libsumo_or_traci():
    package = Path(signal_marl.__file__).parent
    modules = sorted(package.rglob("*.py"))
    assert len(modules) > 15
    simulation = package / "simulation.py"
    offenders = {m.name: _imported_modules(m) & SUMO_APIS for m in modules if m != simulation}
    assert {name: apis for name, apis in offenders.items() if apis} == {}
    assert _imported_modules(simulation) >= SUMO_APIS
