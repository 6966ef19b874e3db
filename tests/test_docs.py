"""The documentation covers the package: every module in the API reference, every public name with a
docstring that renders, and the README's links pointing at files that exist."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

import signal_marl

ROOT = Path(__file__).resolve().parent.parent


def _modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages(signal_marl.__path__, "signal_marl."))


def _public_names(module) -> list[tuple[str, object]]:
    """Classes and functions a module defines (not imports), and their own public methods."""
    found = []
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            found.append((f"{module.__name__}.{name}", obj))
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                function = member.__func__ if isinstance(member, classmethod | staticmethod) else member
                if inspect.isfunction(function) or isinstance(member, property):
                    found.append((f"{module.__name__}.{name}.{attr}", member))
    return found


def test_every_module_is_in_the_api_reference():
    rendered = set()
    for page in (ROOT / "docs").rglob("*.md"):
        rendered |= set(re.findall(r"^::: (signal_marl[\w.]*)", page.read_text(), flags=re.M))
    missing = [name for name in _modules() if name not in rendered and name.rsplit(".", 1)[-1] != "__main__"]
    assert missing == []


@pytest.mark.parametrize("module_name", _modules())
def test_every_public_name_has_a_docstring(module_name):
    module = importlib.import_module(module_name)
    assert inspect.getdoc(module), f"{module_name} has no module docstring"
    undocumented = [name for name, obj in _public_names(module) if not (obj.__doc__ or "").strip()]
    assert undocumented == []


def test_docstrings_use_markdown_not_sphinx_roles():
    roles = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj):`")
    offenders = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted((ROOT / "signal_marl").rglob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if roles.search(line)
    ]
    assert offenders == []


def test_the_readme_is_short_and_its_links_resolve():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), target
