"""A training run in its folder, and `train`, which builds one from a configuration and runs
its loop: collect, learn, sync the collector's weights, log the episodes that ended, validate and
checkpoint, until it has its episodes or a stop is requested (see `stop`).

``recipes/dqn.py`` composes the same parts, block by block, as a TorchRL recipe does.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from tqdm.auto import tqdm

from signal_marl.results import mean_or_nan
from signal_marl.training.checkpoint import restore_replay, save_checkpoint, save_keeping_previous
from signal_marl.training.collector import check_collector_workers, make_collector
from signal_marl.training.config import DQNConfig
from signal_marl.training.curve import draw_training_curve
from signal_marl.training.environment import EnvShape
from signal_marl.training.learning import Learner, has_compiler, make_gradient, make_loss
from signal_marl.training.logger import EpisodeTracker, TrainingLog
from signal_marl.training.model import make_exploration, make_policy
from signal_marl.training.resume import BEST, CHECKPOINT, CURVE, REPLAY, open_run
from signal_marl.training.stop import StopRequests
from signal_marl.training.validation import validate
from signal_marl.versions import software_versions


def seed_learner(config: DQNConfig) -> None:
    """Seed torch with the run's seed, single-threaded (the paper's tiny network learns fastest so)."""
    torch.manual_seed(config.seed)
    torch.set_num_threads(1)


def build_learner(config: DQNConfig, shape: EnvShape) -> Learner:
    """The `Learner` of ``config``: the shared Q-network, its
    epsilon-greedy exploration, a uniform replay buffer, DQN's loss with hard target updates, fused
    Adam and the (compiled) gradient step. The parts are built in the order ``recipes/dqn.py``
    builds them, so the same seed gives the same weights."""
    policy = make_policy(config, shape)
    exploration = make_exploration(config, shape)
    buffer = ReplayBuffer(storage=LazyTensorStorage(config.buffer_size))
    loss, target_updater = make_loss(policy, config)
    optimiser = torch.optim.Adam(loss.parameters(), lr=config.lr, fused=True)
    gradient = make_gradient(loss, compile=config.compile and has_compiler())
    return Learner(config, policy, exploration, buffer, loss, target_updater, optimiser, gradient)


class TrainingRun:
    """A run in its folder ``out``: its learner, its log and its checkpoints; ``state`` (a checkpoint's)
    continues an earlier run, weights, optimiser, exploration, counters and replay buffer.

    Open it (``with run:``) around the loop; after each collected batch, `sync` and
    `end_episodes`; when the loop ends, `finish`. ``stop`` is polled at the safe points:
    after each batch and each validation."""

    def __init__(
        self,
        config: DQNConfig,
        out: Path,
        shape: EnvShape,
        learner: Learner,
        stop: StopRequests,
        state: dict[str, Any] | None = None,
        progress: bool = True,
    ) -> None:
        self.config, self.out, self.shape, self.learner, self.stop = config, Path(out), shape, learner, stop
        self.out.mkdir(parents=True, exist_ok=True)  # the environment's settings were checked in building it
        if state is not None:
            learner.load_state_dict(state)
            restore_replay(learner.buffer, self.out / REPLAY, config.scenario, self.counters["frames"])
        self.log = TrainingLog(self.out, self.counters["episodes"] if state is not None else None)
        self.tracker = EpisodeTracker(config.reward_scale)
        self.bar = tqdm(total=config.episodes, initial=self.counters["episodes"], unit="episode",
                        disable=not progress)  # fmt: skip
        self.started = time.perf_counter()

    @property
    def counters(self) -> dict[str, Any]:
        """The run's counters (the learner's): frames, episodes, next_episode, updates, best validation."""
        return self.learner.counters

    @property
    def done(self) -> bool:
        """Whether the run has its episodes."""
        return self.counters["episodes"] >= self.config.episodes

    def save(self, path: Path | None = None, **counted: int) -> None:
        """Save the checkpoint (``path``: another file, such as ``best.pt``; ``counted``: counters that
        differ from the run's). The run's own checkpoint and replay buffer keep their previous ones
        (``checkpoint.prev.pt``, ``replay.prev.pt``)."""
        if path is None:  # and the buffer, by its frame count: a resume takes the one that matches
            path = self.out / CHECKPOINT
            buffer = {"frames": self.counters["frames"], "buffer": self.learner.buffer.state_dict()}
            save_keeping_previous(self.out / REPLAY, {"scenario": self.config.scenario, **buffer})
        learned = self.learner.state_dict()
        counters = {**learned.pop("counters"), **counted}
        write = save_keeping_previous if path == self.out / CHECKPOINT else save_checkpoint
        write(path, {
            "scenario": self.config.scenario, "agents": self.shape.agents, "obs_dim": self.shape.obs_dim,
            "num_phases": self.shape.num_phases, "num_actions": self.shape.num_actions,
            "hidden": list(self.config.hidden), "symmetries": self.shape.symmetries,
            "config": dataclasses.asdict(self.config), **learned, "counters": counters,
            "software": software_versions(),
        })  # fmt: skip

    def sync(self, collector: Collector) -> None:
        """Hand the learnt weights to the collector's workers (once every one is found alive)."""
        check_collector_workers(collector)
        collector.update_policy_weights_()

    def end_episodes(self, batch: Any) -> bool:
        """Log the episodes ``batch`` ends, validating and checkpointing as configured; return whether
        the loop should end (the run has its episodes, or a stop was requested)."""
        for stats in self.tracker(batch):
            number = self.counters["episodes"] + 1  # counted once validated and logged: a stop before
            validation, new_best = math.nan, False  # that saves the run without it; the resumed run redoes it
            if self.config.validate_every and number % self.config.validate_every == 0:
                in_process = bool(self.config.collector_workers)  # no simulation runs in this process
                validation = validate(self.save, self.out, self.config, in_process)
                if self.stop.requested:
                    return True
                if validation < self.counters["best_validation_delay_s"]:
                    self.counters["best_validation_delay_s"] = validation
                    self.save(self.out / BEST, episodes=number)
                    new_best = True
            self.log.write({
                "episode": number, "frames": self.counters["frames"], "updates": self.counters["updates"],
                "return": stats["return"], "mean_queue_veh": stats["queue"],
                "mean_delay_ratio": stats["delay"],
                "epsilon": float(self.learner.exploration.eps), "loss": mean_or_nan(self.learner.losses),
                "validation_delay_s": validation, "wall_s": time.perf_counter() - self.started,
            })  # fmt: skip
            self.learner.losses.clear()
            self.counters["episodes"] = number
            self.bar.update(1)
            if new_best or number % self.config.checkpoint_every == 0:
                self.save()  # with each new best.pt too: a resume after a hard kill never goes behind it
        return self.done or self.stop.requested

    def finish(self) -> Path:
        """Save the last checkpoint and draw the training curve; return the checkpoint to evaluate
        (``best.pt`` when validating, else the last). A stopped run saves, says how to continue and
        ends as its stop signal does (`raise_stop`)."""
        self.close()
        if self.stop.requested or self.counters["episodes"] % self.config.checkpoint_every:
            self.save()  # else the last episode's periodic save holds this
        if self.stop.requested:
            print(f"\ninterrupted: checkpoint saved to {self.out / CHECKPOINT}; continue with --resume",
                  file=sys.stderr)  # fmt: skip
            self.stop.raise_stop()
        draw_training_curve(self.config, self.out)
        return finished_checkpoint(self.out)

    def close(self) -> None:
        """Close the log and the progress bar (`finish` does)."""
        self.bar.close()
        self.log.close()

    def __enter__(self) -> TrainingRun:
        return self

    def __exit__(self, kind: type | None, error: BaseException | None, trace: object) -> None:
        """An error after a stop was requested (a collector worker the same stop ended) still saves:
        the learner is whole, since nothing is stopped but at the safe points. A second stop (which
        ends the run where it lands) keeps the last checkpoint saved."""
        if isinstance(error, Exception) and self.stop.requested and not self.stop.forced:
            self.finish()  # raises the stop in place of the error
        if isinstance(error, KeyboardInterrupt):
            self.close()
            print(f"\nstopped at once: the last checkpoint saved is kept ({self.out / CHECKPOINT})",
                  file=sys.stderr)  # fmt: skip


def finished_checkpoint(out: Path) -> Path:
    """The checkpoint a finished run in ``out`` is evaluated with: ``best.pt`` when it validated."""
    return out / BEST if (out / BEST).exists() else out / CHECKPOINT


def train(
    config: DQNConfig, out: Path, resume: bool = False, progress: bool = True, restart: bool = False
) -> Path:
    """Train ``config`` into the folder ``out``; return the checkpoint to evaluate (``best.pt`` when
    validating, else the last).

    A folder that holds a run already is refused unless ``resume`` (continue it, with its own
    configuration but ``config.episodes``; one that has them all is returned as it is) or ``restart``
    (remove its files and start over). SIGINT and SIGTERM save the checkpoint at the next safe point,
    then end the call as the signal does (``KeyboardInterrupt``, ``SystemExit(143)``)."""
    out = Path(out)
    with StopRequests() as stop:
        path = _train(config, out, resume, restart, progress, stop)
    if stop.requested:  # after the last safe point (the curve was being drawn): all is saved
        stop.raise_stop()
    return path


def _train(
    config: DQNConfig, out: Path, resume: bool, restart: bool, progress: bool, stop: StopRequests
) -> Path:
    config, state = open_run(config, out, resume, restart)
    if state is not None and state["counters"]["episodes"] >= config.episodes:  # finished: kept as it is
        if not (out / CURVE).exists():  # the stop came while it was drawn
            draw_training_curve(config, out)
        return finished_checkpoint(out)
    seed_learner(config)
    shape = EnvShape.probe(config)
    learner = build_learner(config, shape)
    run = TrainingRun(config, out, shape, learner, stop, state, progress)
    explore = TensorDictSequential(learner.policy, learner.exploration)
    with run, make_collector(config, explore, run.counters["next_episode"]) as collector:
        for batch in collector:
            batch = learner.observe(batch)
            learner.learn()
            run.sync(collector)
            if run.end_episodes(batch):
                break
    return run.finish()
