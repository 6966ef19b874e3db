"""``recipes/dqn.py``: a short recipe over the package's public API, which trains as
:func:`signal_marl.training.train` does, run as a user runs it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from signal_marl import training
from tests.conftest import rows, tiny_config

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "dqn.py"


def test_the_recipe_is_short_and_uses_the_public_api_alone():
    source = RECIPE.read_text()
    assert len(source.splitlines()) <= 300
    tree = ast.parse(source)
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imported |= {
        alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names
    }
    assert {name for name in imported if name.startswith("signal_marl")} == {"signal_marl"}
    used = {node.attr for node in ast.walk(tree)
            if isinstance(node, ast.Attribute) and getattr(node.value, "id", None) == "training"}  # fmt: skip
    assert used and used <= set(training.__all__), used - set(training.__all__)
    for block in ("configuration", "environment", "model", "exploration", "buffer", "loss", "optimiser",
                  "logger", "collector", "loop"):  # fmt: skip
        assert f"# -- {block}" in source, block


def test_the_recipe_trains_a_couple_of_episodes_as_train_does(tmp_path):
    out = tmp_path / "recipe"
    flags = ["--episodes", "2", "--replay_start", "200", "--frames_per_batch", "64", "--collector_workers",
             "0", "--checkpoint_every", "1", "--eps_steps", "500", "--compile", "False"]  # fmt: skip
    command = [sys.executable, str(RECIPE), "--out", str(out), *flags]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().endswith(f"checkpoint: {out / 'checkpoint.pt'}")
    saved = training.load_checkpoint(out / "checkpoint.pt")["counters"]
    assert saved["episodes"] == 2 and saved["updates"] > 0
    assert (out / "training_curve.png").stat().st_size > 10_000
    # the same parts as the package's train(), in the same order: the same seed, the same run
    config = tiny_config(validate_every=0)
    training.train(config, tmp_path / "package", progress=False)
    recipe_log, package_log = rows(out / "training.csv"), rows(tmp_path / "package" / "training.csv")
    for key in ("frames", "updates", "return", "loss"):
        assert [r[key] for r in recipe_log] == [r[key] for r in package_log], key
