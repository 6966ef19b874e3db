"""The training's command line: ``--out DIR``, ``--resume``, ``--restart`` and one flag per field of
`DQNConfig` (``--episodes 20 --compile False --hidden 64 64``), parsed
by `tyro` from the dataclass itself, its field documentation as the help.

The defaults are those of ``--preset`` (``default`` unless given), or with ``--resume`` the run's own
configuration: a resumed run keeps it, and any other value given (but ``--episodes``) is refused.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import shlex
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from signal_marl.errors import ConfigurationError, SimulationError, UnknownScenarioError
from signal_marl.training.config import PRESETS, DQNConfig, make_config
from signal_marl.training.resume import CHECKPOINT, check_resume
from signal_marl.training.run import train


@dataclass(frozen=True)
class TrainCommand:
    """Train the paper's DQN agent (Tan et al. 2019) on a signal_marl scenario with TorchRL.

    Writes OUT/checkpoint.pt (every few episodes and on Ctrl-C or SIGTERM, keeping the one before
    as checkpoint.prev.pt), OUT/replay.pt (the replay buffer, beside each checkpoint),
    OUT/best.pt (when validating), OUT/training.csv and OUT/training_curve.png."""

    config: Annotated[DQNConfig, tyro.conf.OmitArgPrefixes, tyro.conf.FlagConversionOff]
    out: Path = Path("runs/dqn")
    """The run's folder."""
    resume: bool = False
    """Continue the run in --out from its checkpoint (its own configuration; --episodes may change)."""
    restart: bool = False
    """Remove the run in --out (its checkpoints, replay buffer, log and curve) and start over."""


def parse_command(argv: Sequence[str] | None = None, prog: str | None = None) -> TrainCommand:
    """The command of ``argv`` (default: ``sys.argv[1:]``); a bad value, an unknown flag or a
    resume that would change the run's configuration ends the program with its message (exit 2)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--set" in argv:
        _exit(prog, ConfigurationError(
            f"--set is gone: every setting has a flag of its own; use {shlex.join(_as_flags(argv))} "
            "(--help lists them)"
        ))  # fmt: skip
    known = argparse.ArgumentParser(add_help=False)
    known.add_argument("--out", type=Path, default=TrainCommand.out)
    known.add_argument("--resume", action="store_true")
    known.add_argument("--preset", default="default", choices=sorted(PRESETS))
    early, _ = known.parse_known_args([word for word in argv if word not in ("-h", "--help")])
    try:
        resumed = early.resume and (early.out / CHECKPOINT).exists()
        default = check_resume(early.out, {}) if resumed else make_config(early.preset)
        command = tyro.cli(TrainCommand, args=argv, prog=prog, default=TrainCommand(config=default),
                           use_underscores=True)  # fmt: skip
        if resumed:
            given = {
                field.name: getattr(command.config, field.name) for field in dataclasses.fields(DQNConfig)
            }
            check_resume(
                early.out, {key: value for key, value in given.items() if value != getattr(default, key)}
            )
    except (ValueError, UnknownScenarioError) as error:  # and ConfigurationError
        _exit(prog, error)
    return command


def _as_flags(argv: list[str]) -> list[str]:
    """``argv`` with the ``--set KEY=VALUE`` items of before (JSON values) spelled as flags."""
    start = argv.index("--set")
    end = next((i for i in range(start + 1, len(argv)) if argv[i].startswith("--")), len(argv))
    flags = []
    for item in argv[start + 1 : end]:
        key, _, text = item.partition("=")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        values = value if isinstance(value, list) else [value]
        flags += [f"--{key}", *("None" if v is None else str(v) for v in values)]
    return argv[:start] + flags + argv[end:]


@contextlib.contextmanager
def exit_on_error(prog: str | None = None) -> Iterator[None]:
    """Inside the block, a bad setting, an occupied folder, an unknown scenario or a dead collector
    worker ends the program with its message and exit status 2, not a traceback; a Ctrl-C (the
    checkpoint saved) with exit status 130."""
    try:
        yield
    except (ConfigurationError, UnknownScenarioError, SimulationError) as error:
        _exit(prog, error)
    except KeyboardInterrupt:
        raise SystemExit(130) from None


def _exit(prog: str | None, error: Exception) -> None:
    print(
        f"{prog or Path(sys.argv[0]).name}: error: {error.args[0] if error.args else error}", file=sys.stderr
    )
    raise SystemExit(2)


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Train as the command line ``argv`` says (see `TrainCommand`); print the checkpoint to
    evaluate. Exit status 0, 2 for bad input, 130 or 143 when stopped (the checkpoint saved)."""
    command = parse_command(argv, prog)
    with exit_on_error(prog):
        path = train(command.config, command.out, resume=command.resume, restart=command.restart)
    print(f"checkpoint: {path}")
    return 0
