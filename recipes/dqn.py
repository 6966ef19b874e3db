"""Train the paper's DQN agent (Tan et al. 2019) on a signal_marl scenario with TorchRL.

    python recipes/dqn.py --out runs/dqn                 # the default preset, 500 episodes
    python recipes/dqn.py --preset paper --episodes 50   # the paper's exact recipe, shorter
    python recipes/dqn.py --out runs/dqn --resume        # continue from runs/dqn/checkpoint.pt

Reads top to bottom: configuration, model, exploration, buffer, loss, optimiser, logger, collector,
loop. Writes ``OUT/checkpoint.pt`` (every few episodes, atomically, and on Ctrl-C or SIGTERM),
``OUT/replay.pt`` (the replay buffer, beside each checkpoint), ``OUT/training.csv`` and
``OUT/training_curve.png``. A resumed run starts from the checkpoint's weights, optimiser, exploration,
counters and replay buffer, so it learns again at once.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import functools
import io
import json
import math
import shutil
import signal
import sys
import tempfile
import time
import types
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate
from torchrl.weight_update import SharedMemWeightSyncScheme
from tqdm.auto import tqdm

import signal_marl
from signal_marl.cache import atomic_write_text
from signal_marl.demand import TRAIN, TRAIN_HOURS
from signal_marl.dqn import GROUP, build_policy, load_checkpoint, observation_scale, save_checkpoint
from signal_marl.errors import closest_hint
from signal_marl.evaluation import checked_periods, checked_seeds, mean_or_nan
from signal_marl.observation import mirror_symmetries, reads_presence
from signal_marl.sumo_files import ROUTE_FILES_DEMAND
from signal_marl.torchrl_env import training_env
from signal_marl.versions import software_versions


# -- configuration ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class DQNConfig:
    """Every knob of the recipe; the defaults of ``preset="paper"`` are the paper's Table 1."""

    scenario: str = "douglas-70th-v0"
    episodes: int = 500
    hidden: tuple[int, ...] = (32, 16)
    gamma: float = 0.99
    lr: float = 1e-3
    batch_size: int = 16
    eps_start: float = 1.0
    eps_end: float = 0.005
    eps_steps: int = 20_000
    replay_start: int = 15_000
    target_update: int = 2_000
    buffer_size: int = 100_000
    updates_per_frame: float = 1.0
    """Gradient steps per collected frame (fractions accumulate: 1/3 is one step every 3 frames)."""
    compile: bool = True
    """Compile the loss with ``torch.compile`` (see :func:`make_gradient`; same result, faster updates)."""
    double_dqn: bool = False
    dueling: bool = False
    """A dueling head (state value plus the actions' advantages; see :class:`signal_marl.dqn.ScaledMLP`)."""
    mirror: bool = False
    """Average the Q-values over the mirror images of each junction (each phase's two opposing
    approaches swapped or not; see :func:`signal_marl.observation.mirror_symmetries`), so that
    approaches alike are treated alike and each transition teaches every image of itself."""
    n_step: int = 1
    """Decisions summed into each TD target's reward before bootstrapping (1: one-step TD). Windows
    stop at an episode's end and at the end of a collected batch (shorter there, still exact)."""
    time_discount: bool = False
    """Discount by simulated time (gamma per scenario decision step, the paper's 3 s, so gamma**5
    over a 15 s change) instead of once per decision."""
    normalise: bool = False
    reward_scale: float = 1.0
    loss_function: str = "l2"
    frames_per_batch: int = 128
    collector_workers: int = 2
    seed: int = 0
    max_insertion_delay_s: int | None = 120
    demand: str = "train"
    """The training demand sampler: ``"train"`` (the paper's uniform draw per direction) or
    ``"train-hours"`` (an hour of the volume table, each direction scaled by U(0.75, 1.25)). A
    scenario of SUMO files trains on its own routes, each episode with its own seed, whatever this
    says."""
    network: str = "training"
    train_range_veh_h: tuple[float, float] | None = None
    reward: str = "paper"
    observation: str = "paper"
    action: str = "keep-change"
    """``"keep-change"`` (the paper's) or ``"phase"`` (the agent names the next green phase)."""
    decision_s: int | None = None
    """The agent's keep step in seconds (``None``: the scenario's, the paper's 3 s)."""
    max_out: bool = False
    """End every green at the scenario's ``max_green_s`` (60 s), as a field controller's max-out does
    (``Timings.max_out``): the agent's keep is masked there, in training and in evaluation."""
    checkpoint_every: int = 10
    validate_every: int = 0
    """Every so many episodes, evaluate the greedy policy on the real periods and keep the best one as
    ``best.pt`` (0: never; the last one is used)."""
    validation_seeds: tuple[int, ...] = (20000,)
    """The validation's demand seeds (never the run's training seeds; ``signal-marl reproduce``
    evaluates on none of them); the mean delay over them and the periods picks ``best.pt``."""
    validation_periods: tuple[str, ...] = ("all",)
    """The scenario's periods the validation runs (``("all",)``: every one)."""
    preset: str = "paper"

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(DQNConfig)
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not _is_instance(value, hints[field.name]):
                given = {bool: "true or false"}.get(hints[field.name], field.type)
                given += " (a JSON list)" if "tuple" in given else ""
                raise ValueError(f"{field.name} must be {given}, got {value!r}")
            if isinstance(value, list):  # JSON's lists (from --set or a checkpoint) held as tuples
                object.__setattr__(self, field.name, tuple(value))
        for name in ("episodes", "batch_size", "eps_steps", "n_step", "target_update", "buffer_size",
                     "frames_per_batch", "checkpoint_every"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.validate_every < 0:
            raise ValueError(f"validate_every must be >= 0 (0: never), got {self.validate_every}")
        if self.collector_workers < 0:
            raise ValueError(f"collector_workers must be >= 0, got {self.collector_workers}")
        if not self.updates_per_frame > 0:
            raise ValueError(f"updates_per_frame must be > 0, got {self.updates_per_frame}")
        if self.decision_s is not None and self.decision_s < 1:
            raise ValueError(f"decision_s must be a whole number of seconds >= 1, got {self.decision_s}")
        if self.dueling and len(self.hidden) < 2:
            raise ValueError(
                f"dueling needs at least two hidden layers (shared, then the streams), got {self.hidden}"
            )
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        if not (self.hidden and all(width >= 1 for width in self.hidden)):
            raise ValueError(f"hidden must be one or more layer widths >= 1, got {self.hidden}")
        for name in ("lr", "reward_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.eps_end <= self.eps_start <= 1:
            raise ValueError(f"need 0 <= eps_end <= eps_start <= 1, got {self.eps_end} and {self.eps_start}")
        if not 0 <= self.replay_start <= self.buffer_size:
            raise ValueError(
                f"replay_start ({self.replay_start}) must lie in [0, buffer_size ({self.buffer_size})]: "
                "a buffer smaller than it never fills enough to start learning"
            )
        if self.loss_function not in LOSS_FUNCTIONS:
            raise ValueError(f"loss_function must be one of {LOSS_FUNCTIONS}, got {self.loss_function!r}")
        if self.demand not in TRAINING_DEMANDS:
            raise ValueError(
                f"demand must be a training sampler, one of {TRAINING_DEMANDS}, got {self.demand!r} "
                "(the real periods are for validation and evaluation)"
            )
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; valid: {sorted(PRESETS)}")
        if self.action not in ("keep-change", "phase"):
            raise ValueError(f"action must be 'keep-change' or 'phase', got {self.action!r}")
        if self.action == "phase" and self.mirror:
            raise ValueError(
                "mirror symmetry holds for keep / change, not for a phase choice: set mirror=False"
            )
        try:
            checked_periods(self.validation_periods, self.scenario)
        except signal_marl.UnknownScenarioError as error:
            raise ValueError(str(error)) from None
        except signal_marl.ConfigurationError as error:
            raise ValueError(f"validation_periods: {error}") from None
        if not self.validation_seeds:
            raise ValueError("validation_seeds must name one or more seeds, got []; e.g. [20000]")
        try:
            checked_seeds(self.validation_seeds)
        except signal_marl.ConfigurationError as error:
            raise ValueError(f"validation_seeds: {error}") from None
        overlap = validation_overlap(self)
        if overlap:
            raise ValueError(overlap)


LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")
"""What ``DQNLoss`` takes as its ``loss_function``."""
TRAINING_DEMANDS = (TRAIN, TRAIN_HOURS)


def training_demand(config: DQNConfig) -> str:
    """The demand the training runs: ``config.demand``, or a scenario of SUMO files' own routes."""
    return ROUTE_FILES_DEMAND if signal_marl.spec(config.scenario).files is not None else config.demand


def _is_instance(value: object, hint: object) -> bool:
    """Whether ``value`` is of the annotated type ``hint`` (the kinds :class:`DQNConfig` uses; a list
    stands for a tuple, as JSON gives it, and an int for a float, but a bool for neither)."""
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType):
        return any(_is_instance(value, arg) for arg in args)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, tuple | list):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_is_instance(item, args[0]) for item in value)
        return len(value) == len(args) and all(map(_is_instance, value, args))
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


REPLAY_KEYS = [
    (GROUP, "observation"), (GROUP, "action"), (GROUP, "action_mask"), ("next", GROUP, "observation"),
    ("next", GROUP, "action_mask"), ("next", GROUP, "reward"), ("next", GROUP, "done"),
    ("next", GROUP, "terminated"), ("next", GROUP, "steps_to_next_obs"),
]  # fmt: skip
"""What the loss reads of each transition (and so what the replay buffer keeps)."""

PRESETS = {
    # The paper's recipe: plain DQN on its observation, reward and training demand, raw values.
    "paper": {},
    # What beats actuated control (see signal_marl.report.PRESET_NOTE for why each change): the agent
    # also sees the presence detector and the vehicles between the loops, the reward is the stopped
    # delay of the interval, discounted by simulated time, with 1 s keep steps (one gradient step
    # every 3 decisions), greens that max out at 60 s, Double DQN, observations scaled to order one,
    # rewards scaled down, a Huber loss, training demand from the volume table's hours, and the best
    # validated policy kept.
    "default": {
        "observation": "extended",
        "reward": "halting-time",
        "time_discount": True,
        "decision_s": 1,
        "max_out": True,
        "updates_per_frame": 1 / 3,
        "double_dqn": True,
        "normalise": True,
        "reward_scale": 0.01,
        "loss_function": "smooth_l1",
        "demand": "train-hours",
        "validate_every": 25,
    },
}


def make_config(preset: str = "default", **overrides) -> DQNConfig:
    """The configuration of ``preset`` with ``overrides`` (fields of :class:`DQNConfig`; an unknown
    preset is refused by its check)."""
    return DQNConfig(**{**PRESETS.get(preset, {}), "preset": preset, **overrides})


def make_loss(policy: TensorDictSequential, config: DQNConfig) -> tuple[DQNLoss, HardUpdate]:
    """``DQNLoss`` on the agent-level keys (one-step TD target, discounted by
    ``gamma ** steps_to_next_obs``) and its hard target-network updater."""
    loss = DQNLoss(policy, delay_value=True, double_dqn=config.double_dqn, loss_function=config.loss_function,
                   action_space="categorical")  # fmt: skip
    loss.set_keys(
        reward=(GROUP, "reward"), done=(GROUP, "done"), terminated=(GROUP, "terminated"),
        action=(GROUP, "action"), value=(GROUP, "chosen_action_value"), action_value=(GROUP, "action_value"),
    )  # fmt: skip
    loss.make_value_estimator(gamma=config.gamma)
    loss.value_estimator.set_keys(steps_to_next_obs=("next", GROUP, "steps_to_next_obs"))
    return loss, HardUpdate(loss, value_network_update_interval=config.target_update)


def discount_steps(duration_s: torch.Tensor, config: DQNConfig) -> torch.Tensor:
    """Each step's discount exponent (``steps_to_next_obs``): one per decision, or with
    ``time_discount`` the simulated seconds it lasted in the scenario's decision steps (the paper's
    3 s), so that a 15 s change is discounted by ``gamma ** 5``."""
    if not config.time_discount:
        return torch.ones_like(duration_s)
    return duration_s / float(signal_marl.spec(config.scenario).timings.decision_s)


def _mirror_symmetries(phase_lanes: dict, num_lanes: int, observation: str) -> list[list[int]]:
    """The mirror images the shared network averages over: every agent's must be the same."""
    images = {agent: mirror_symmetries(lanes, num_lanes, observation) for agent, lanes in phase_lanes.items()}
    first = next(iter(images.values()))
    if any(other != first for other in images.values()):
        raise signal_marl.ConfigurationError(
            f"mirror needs every signal's phases to serve the same lanes of its observation, got "
            f"{phase_lanes}"
        )
    return first


def refuse_existing_run(out: Path) -> None:
    """Raise :class:`~signal_marl.ConfigurationError` if ``out`` holds a training run: a new run never
    overwrites one."""
    if (out / "checkpoint.pt").exists():
        run_config(out)  # an unreadable one is refused with the way out, not sent to --resume
        raise signal_marl.ConfigurationError(
            f"{out} holds a training run already (checkpoint.pt); continue it with --resume, "
            "or choose another folder"
        )


def run_config(out: Path) -> DQNConfig | None:
    """The configuration of the training run in ``out`` (``None``: there is none; fields its
    checkpoint predates at their defaults)."""
    path = out / "checkpoint.pt"
    if not path.exists():
        return None
    try:
        return checkpoint_config(path)
    except signal_marl.ConfigurationError as exc:
        best = out / "best.pt"
        kept = f"; its best policy so far is in {best} (evaluate it with --checkpoint {best})" if (
            best.exists()) else ""  # fmt: skip
        raise signal_marl.ConfigurationError(
            f"{exc}: the run in {out} cannot be resumed from it{kept}. Start over in another folder, "
            f"or remove {path} and {out / 'replay.pt'} to train into this one again"
        ) from None


def checkpoint_config(path: Path) -> DQNConfig:
    """The configuration the checkpoint at ``path`` was trained with."""
    return _stored_config(load_checkpoint(path), path)


def seeds_used(config: DQNConfig, resume: Path | None = None) -> set[int]:
    """The demand seeds a run of ``config`` trains and validates on until it has ``config.episodes``
    episodes: from the start, or resuming the run in the folder ``resume`` (with its own
    configuration but the episodes). Training episode ``k`` runs seed ``seed * 1000003 + k``; the
    collector workers run at their own pace (one may run ahead of the others), so every index of
    which one could deliver frames counts. When it validates, also its ``validation_seeds``."""
    if resume is None:
        return _seeds_from(config, None)
    state = load_checkpoint(resume / "checkpoint.pt")
    stored = _stored_config(state, resume / "checkpoint.pt")
    return _seeds_from(dataclasses.replace(stored, episodes=config.episodes), state["counters"])


def checkpoint_seeds(path: Path) -> set[int]:
    """:func:`seeds_used` by the training of the checkpoint at ``path``, as far as it had gone."""
    state = load_checkpoint(path)
    counters = state["counters"]
    return _seeds_from(
        dataclasses.replace(_stored_config(state, path), episodes=counters["episodes"]), counters
    )


def _seeds_from(config: DQNConfig, counters: dict[str, typing.Any] | None) -> set[int]:
    """The seeds of the episodes from a checkpoint with ``counters`` until ``config.episodes``: its
    workers start at the first index no batch had reached, worker ``j`` at that plus ``j``, each
    stepping by the number of workers, and deliver frames of at most the episodes still to run and
    the one each has under way."""
    used = set(_training_seeds(config, counters))
    return used | (set(config.validation_seeds) if config.validate_every else set())


def validation_overlap(config: DQNConfig, counters: dict[str, typing.Any] | None = None) -> str:
    """Why the validation seeds of ``config`` would be among its training seeds, from the start or from
    a checkpoint with ``counters`` (``""``: they are not, or it does not validate)."""
    if not config.validate_every:
        return ""
    training = _training_seeds(config, counters)
    among = sorted(seed for seed in set(config.validation_seeds) if seed in training)
    if not among:
        return ""
    return (
        f"validation_seeds {among} lie among the run's training seeds {training.start}-{training.stop - 1} "
        f"(seed {config.seed}, {config.episodes} episodes, {config.collector_workers} collector workers): "
        "choose validation seeds outside them, fewer episodes or another seed"
    )


def _training_seeds(config: DQNConfig, counters: dict[str, typing.Any] | None = None) -> range:
    """The demand seeds of every episode index a run of ``config`` could reach from a checkpoint with
    ``counters`` (``None``: from the start) until it has ``config.episodes`` episodes."""
    counters = counters or {"episodes": 0, "next_episode": 0}
    workers = max(config.collector_workers, 1)
    end = _next_episode(counters, workers) + workers * (max(config.episodes - counters["episodes"], 0) + 1)
    return range(_seed_base(config), _seed_base(config) + end)


def _next_episode(counters: dict[str, typing.Any], workers: int) -> int:
    """The first episode index no collected batch had reached when ``counters`` were saved. A
    checkpoint from before it was kept gives an index no worker could have reached: its workers
    started from the count of finished episodes, each stepping by the number of workers."""
    return counters.get("next_episode", workers * (counters["episodes"] + 1))


def _seed_base(config: DQNConfig) -> int:
    """The demand seed of training episode 0 (episode ``k``'s is this plus ``k``)."""
    return config.seed * 1_000_003


def _stored_config(state: dict[str, typing.Any], path: Path) -> DQNConfig:
    """The configuration the checkpoint ``state`` (read from ``path``) was trained with."""
    stored = state["config"]
    try:
        return DQNConfig(**stored)
    except (TypeError, ValueError) as exc:
        raise signal_marl.ConfigurationError(
            f"the configuration of {path} is not one this recipe runs ({exc})"
        ) from None


def check_resume(out: Path, settings: dict[str, typing.Any]) -> DQNConfig:
    """The configuration of the training run in ``out`` to resume, refusing ``settings`` (fields of
    :class:`DQNConfig`) that differ from it: a resumed run keeps its configuration, only ``episodes``
    may change."""
    run = run_config(out)
    if run is None:
        raise signal_marl.ConfigurationError(f"nothing to resume in {out}: it holds no checkpoint.pt")
    differ = [
        f"{key}={getattr(run, key)!r} (given {value!r})"
        for key, value in settings.items()
        if key != "episodes" and _as_stored(value) != _as_stored(getattr(run, key))
    ]
    if differ:
        raise signal_marl.ConfigurationError(
            f"the run in {out} was trained with {', '.join(differ)}: a resumed run keeps its configuration "
            "(only the episodes may change); drop those settings, or train into another folder"
        )
    return run


def _as_stored(value: object) -> object:
    return list(value) if isinstance(value, tuple) else value


def env_factory(
    config: DQNConfig,
    first_episode: int = 0,
    worker: int = 0,
    workers: int = 1,
    temporary_dir: str | None = None,
) -> functools.partial:
    """A picklable constructor of the training environment of collector worker ``worker`` of
    ``workers``: the run's episodes from ``first_episode`` on, dealt out in turn, so that no two
    workers run the same demand; the worker's temporary files go in ``temporary_dir`` if given."""
    timings = signal_marl.spec(config.scenario).timings.for_agent(config.decision_s, config.max_out)
    return functools.partial(
        training_env, config.scenario, seed=_seed_base(config), first_episode=first_episode + worker,
        episode_stride=workers,
        demand=training_demand(config),
        max_insertion_delay_s=config.max_insertion_delay_s, train_range_veh_h=config.train_range_veh_h,
        reward=config.reward, observation=config.observation, network=config.network, timings=timings,
        action=config.action,
        presence_detector=reads_presence(config.observation),  # SUMO updates every lane-area detector
        temporary_dir=temporary_dir,
    )  # fmt: skip


def train(config: DQNConfig, out: Path, resume: bool = False, progress: bool = True) -> Path:
    """Run the recipe; return the checkpoint to evaluate (``best.pt`` when validating, else the last).
    A folder that holds a run already is refused unless ``resume``; a resumed run that has all its
    episodes is returned as it is."""
    checkpoint_path, best_path, replay_path = out / "checkpoint.pt", out / "best.pt", out / "replay.pt"
    scenario = signal_marl.spec(config.scenario)  # an unknown scenario fails before anything is written
    if not resume:
        refuse_existing_run(out)
    state = load_checkpoint(checkpoint_path, config.scenario) if resume else None
    if state is not None:
        config = dataclasses.replace(_stored_config(state, checkpoint_path), episodes=config.episodes)
        if state["counters"]["episodes"] >= config.episodes:  # finished already: kept as it is
            if not (out / "training_curve.png").exists():  # the stop came while it was drawn
                draw_training_curve(config, out)
            return best_path if best_path.exists() else checkpoint_path
        overlap = validation_overlap(config, state["counters"])  # its workers may have run ahead
        if overlap:
            raise signal_marl.ConfigurationError(overlap)
    torch.manual_seed(config.seed)
    torch.set_num_threads(1)  # the paper's tiny network learns fastest single-threaded
    start = time.perf_counter()

    # -- model: MLP 32-16 ReLU -> 2 Q-values, shared by every agent, greedy over the action mask ----
    probe = env_factory(config)()
    num_lanes = len(probe.core.sensor_lanes[probe.agent_ids[0]])
    num_phases = len(scenario.plans[0].phases)
    obs_dim = probe.observation_spec[GROUP, "observation"].shape[-1]
    action_spec = probe.full_action_spec[GROUP, "action"]
    num_actions = int(action_spec.space.n)
    agents = list(probe.agent_ids)
    symmetries = (
        _mirror_symmetries(probe.core.phase_lanes, num_lanes, config.observation) if config.mirror else None
    )
    probe.close()
    out.mkdir(parents=True, exist_ok=True)  # the environment's settings were checked in building it
    scale = observation_scale(num_lanes, num_phases, config.observation) if config.normalise else None
    policy = build_policy(obs_dim, config.hidden, scale, config.dueling, symmetries, num_actions)

    # -- exploration: epsilon-greedy, 1 -> 0.005 over 20,000 frames --------------------------------
    greedy = EGreedyModule(
        spec=action_spec, eps_init=config.eps_start, eps_end=config.eps_end,
        annealing_num_steps=config.eps_steps, action_key=(GROUP, "action"),
        action_mask_key=(GROUP, "action_mask"),
    )  # fmt: skip
    explore = TensorDictSequential(policy, greedy)

    # -- buffer: uniform replay ------------------------------------------------------------------
    buffer = ReplayBuffer(storage=LazyTensorStorage(config.buffer_size))  # minibatches: see learn()

    # -- loss: DQN (or Double DQN) on the agent-level keys, hard target updates ----------------------
    loss, target_updater = make_loss(policy, config)

    # -- optimiser --------------------------------------------------------------------------------
    optimiser = torch.optim.Adam(loss.parameters(), lr=config.lr, fused=True)
    # The loss compiled once (about 10 s) into one graph: the paper's tiny network makes each update
    # pure Python overhead otherwise.
    gradient = make_gradient(loss, compile=config.compile and _has_compiler())

    # next_episode: the first episode index no collected batch has reached (a resume starts there)
    counters = {
        "frames": 0,
        "episodes": 0,
        "next_episode": 0,
        "updates": 0,
        "best_validation_delay_s": math.inf,
    }
    if state is not None:
        loss.load_state_dict(state["loss"])
        optimiser.load_state_dict(state["optimiser"])
        greedy.load_state_dict(state["exploration"])
        counters = {**counters, **state["counters"]}
        counters["next_episode"] = _next_episode(state["counters"], max(config.collector_workers, 1))
        target_updater.counter = counters["updates"] % config.target_update  # its phase, as if never stopped
        _restore_replay(buffer, replay_path, config.scenario, counters["frames"])

    # -- logger: CSV (and TensorBoard when installed) -----------------------------------------------
    log_path = out / "training.csv"
    fields = ["episode", "frames", "updates", "return", "mean_queue_veh", "mean_delay_ratio",
              "epsilon", "loss", "validation_delay_s", "wall_s"]  # fmt: skip
    if not resume or not log_path.exists():
        with open(log_path, "w", newline="") as handle:
            csv.writer(handle).writerow(fields)
    else:  # after a hard kill the log may hold episodes past the checkpoint: the resumed run redoes them
        _trim_log(log_path, counters["episodes"])
    board = _tensorboard(out, counters["episodes"] if state is not None else None)

    def save(path: Path = checkpoint_path, **counted: int) -> None:
        if path == checkpoint_path:  # the buffer, by its frame count: a resume takes the one that matches
            save_checkpoint(replay_path, {
                "scenario": config.scenario, "frames": counters["frames"], "buffer": buffer.state_dict(),
            })  # fmt: skip
        save_checkpoint(path, {
            "scenario": config.scenario, "agents": agents, "obs_dim": obs_dim,
            "num_phases": num_phases, "num_actions": num_actions, "hidden": list(config.hidden),
            "symmetries": symmetries,
            "config": dataclasses.asdict(config), "policy": policy.state_dict(), "loss": loss.state_dict(),
            "optimiser": optimiser.state_dict(), "exploration": greedy.state_dict(),
            "counters": {**counters, **counted}, "software": software_versions(),
        })  # fmt: skip

    # -- collector: the environment runs in its own process(es), concurrently with learning -------
    # (collector_workers=0 collects in this process, in turn with learning: slower, deterministic)
    # Everything below is undone in reverse order, however the loop ends. The workers' temporary files
    # (each episode's routes, SUMO's log) go in a folder of this process, removed after them: a killed
    # worker leaves nothing behind. Each worker keeps a private copy of the policy, replaced between two
    # of its steps after each batch (TorchRL 0.16's default, opted into): a worker that does not take an
    # update within TorchRL's timeout (60 s) no longer holds the learner for good, as with 0.15's default.
    count = config.collector_workers
    with contextlib.ExitStack() as cleanup:
        if board is not None:
            cleanup.callback(board.close)  # its last events are written now, not at the writer's next flush
        folder = cleanup.enter_context(
            tempfile.TemporaryDirectory(prefix="signal_marl-collector-", ignore_cleanup_errors=True)
        )
        env_fns = [
            env_factory(config, counters["next_episode"], worker, count, folder) for worker in range(count)
        ]
        weight_sync = SharedMemWeightSyncScheme(atomic=True)
        cleanup.callback(weight_sync.shutdown)  # now: left to the interpreter's exit, it can hang there
        collector = Collector(
            create_env_fn=env_fns or env_factory(config, counters["next_episode"])(), policy=explore,
            frames_per_batch=config.frames_per_batch, total_frames=-1, auto_register_policy_transforms=False,
            **({"num_collectors": count, "sync": False, "weight_sync_schemes": {"policy": weight_sync}}
               if env_fns else {}),
        )  # fmt: skip
        cleanup.callback(collector.shutdown)

        # -- loop -----------------------------------------------------------------------------------
        bar = cleanup.enter_context(
            tqdm(total=config.episodes, initial=counters["episodes"], unit="episode", disable=not progress)
        )
        episodes_under_way: dict[int, dict] = {}  # by trajectory id: the running sums of _episode_stats
        losses: list[float] = []
        updates_due = 0.0
        open_tails: dict[int, TensorDictBase] = {}  # by trajectory id: frames of decisions still open
        try:
            for batch in collector:
                batch = batch.reshape(-1)
                # before the buffer takes its frames: a checkpoint saved between the two never has the
                # frames of an episode it counts as not reached
                counters["next_episode"] = max(counters["next_episode"], int(batch["episode"].max()) + 1)
                per_agent = batch_decisions(batch, open_tails, config)
                buffer.extend(torch.cat([n_step_returns(t, config.n_step, config.gamma) for t in per_agent]))
                counters["frames"] += batch.numel()
                greedy.step(batch.numel())
                if len(buffer) >= config.replay_start:
                    updates_due += batch.numel() * config.updates_per_frame
                    updates, updates_due = int(updates_due), updates_due % 1
                    for value in learn(
                        buffer, updates, config.batch_size, gradient, optimiser, target_updater
                    ):
                        counters["updates"] += 1
                        losses.append(value)
                check_collector_workers(collector)
                collector.update_policy_weights_()
                finished = _episode_stats(batch, episodes_under_way, config.reward_scale)
                for stats in finished:
                    number = counters["episodes"] + 1  # counted once validated and logged: a stop before
                    validation = math.nan  # that saves the run without it, and the resumed run redoes it
                    new_best = False
                    if config.validate_every and number % config.validate_every == 0:
                        in_process = bool(config.collector_workers)  # no simulation runs in this process
                        validation = validate(save, out, config, in_process)
                        if validation < counters["best_validation_delay_s"]:
                            counters["best_validation_delay_s"] = validation
                            save(best_path, episodes=number)
                            new_best = True
                    row = [number, counters["frames"], counters["updates"], stats["return"], stats["queue"],
                           stats["delay"], float(greedy.eps), mean_or_nan(losses), validation,
                           time.perf_counter() - start]  # fmt: skip
                    losses.clear()
                    with open(log_path, "a", newline="") as handle:
                        csv.writer(handle).writerow(row)
                    counters["episodes"] = number
                    if board is not None:
                        for name, value in zip(fields[3:9], row[3:9], strict=True):
                            if not math.isnan(value):
                                board.add_scalar(name, value, number)
                    bar.update(1)
                    if new_best or counters["episodes"] % config.checkpoint_every == 0:
                        save()  # with each new best.pt too: a resume after a hard kill never goes behind it
                if counters["episodes"] >= config.episodes:
                    break
        except (KeyboardInterrupt, SystemExit):  # Ctrl-C, or SIGTERM (see main)
            save()
            print(
                f"\ninterrupted: checkpoint saved to {checkpoint_path}; continue with --resume",
                file=sys.stderr,
            )
            raise
        except Exception as error:  # a broken pipe or the like, when a worker died: its death is the error
            if not isinstance(error, signal_marl.SimulationError):  # not the check's own already
                check_collector_workers(collector)
            raise
    if counters["episodes"] % config.checkpoint_every:  # else the last episode's periodic save holds this
        save()
    draw_training_curve(config, out)
    return best_path if best_path.exists() else checkpoint_path


def draw_training_curve(config: DQNConfig, out: Path) -> Path:
    """``OUT/training_curve.png`` from ``OUT/training.csv``, titled with the preset and demand."""
    low, high = config.train_range_veh_h or signal_marl.spec(config.scenario).train_range_veh_h
    demand = {
        "train": f"random demand U({low:g}, {high:g}) veh/h per approach",
        "train-hours": "the volume table's hours, each approach scaled by U(0.75, 1.25)",
        ROUTE_FILES_DEMAND: "the scenario's own routes",
    }[training_demand(config)]
    title = f"DQN training ({config.preset} preset) on {demand}"
    seeds = sorted(config.validation_seeds)
    listed = ", ".join(map(str, seeds)) if len(seeds) <= 3 else f"{len(seeds)} from {seeds[0]} to {seeds[-1]}"
    validated_on = f"seed(s) {listed}"
    if list(config.validation_periods) != ["all"]:
        validated_on += f" of {', '.join(config.validation_periods)}"
    return plot_training_curve(
        out / "training.csv", out / "training_curve.png", title, config.reward, validated_on
    )


def decision_transitions(batch: TensorDictBase) -> list[TensorDictBase]:
    """Each agent's decisions in ``batch`` (one trajectory's steps in time order), one transition each.

    The environment steps whenever any agent is due. An agent that is not due (mid-change or
    mid-keep) takes no decision: it gets reward 0, its last observation and a forced keep. So an
    agent's transition runs from the step where it decided to the one where it is due again, or
    where the episode ends: the rewards and ``steps_to_next_obs`` of those steps add up, and the next
    state is the last one's. A decision whose transition runs past the batch's end is left out
    (:func:`stitched_decisions` carries it over to the trajectory's next batch).

    Returns one TensorDict per agent, its decisions in time order, each with a group of one agent
    (the agents share one network), without the ``due`` keys. With one agent every step is a
    decision and the one TensorDict holds the same values as ``batch``."""
    group, after = batch[GROUP], batch["next", GROUP]
    size, agents = group.batch_size
    decided, ends = _decisions_and_ends(batch)
    reward, steps = after["reward"], after["steps_to_next_obs"]
    transitions = []
    for agent in range(agents):
        own = slice(agent, agent + 1)
        starts = decided[:, agent].nonzero().flatten()
        end_frames = ends[:, agent].nonzero().flatten()
        position = torch.searchsorted(end_frames, starts)  # the first end at or after each decision
        complete = position < len(end_frames)
        starts, last = starts[complete], end_frames[position[complete]]
        total_reward, total_steps = reward[starts, own], steps[starts, own]
        for k in range(1, int((last - starts).max()) + 1 if len(starts) else 1):
            later = (starts + k).clamp(max=size - 1)
            within = (starts + k <= last).reshape(-1, 1, 1)
            total_reward = torch.where(within, total_reward + reward[later, own], total_reward)
            total_steps = torch.where(within, total_steps + steps[later, own], total_steps)
        following = after.exclude("due")[last, own]
        following["reward"], following["steps_to_next_obs"] = total_reward, total_steps
        decision = {GROUP: group.exclude("due")[starts, own], "next": {GROUP: following}}
        transitions.append(TensorDict(decision, batch_size=[len(starts)]))
    return transitions


def batch_decisions(
    batch: TensorDictBase, open_tails: dict[int, TensorDictBase], config: DQNConfig
) -> list[TensorDictBase]:
    """Each agent's decisions completed in a collected (flat) batch, for the replay buffer: its
    rewards scaled and its discount exponents set (in ``batch`` too, which the episode statistics
    read), only what the loss reads (faster sampling) and the flags that delimit each agent's
    decisions kept; a decision still open at the batch's end is completed by its trajectory's next
    batch (:func:`stitched_decisions`)."""
    if config.reward_scale != 1.0:
        batch["next", GROUP, "reward"] = batch["next", GROUP, "reward"] * config.reward_scale
    batch["next", GROUP, "steps_to_next_obs"] = discount_steps(batch["next", GROUP, "duration_s"], config)
    replay = batch.select(*REPLAY_KEYS, (GROUP, "due"), ("next", GROUP, "due"))
    return stitched_decisions(replay, batch["collector", "traj_ids"], open_tails)


def stitched_decisions(
    batch: TensorDictBase, trajectory: torch.Tensor, open_tails: dict[int, TensorDictBase]
) -> list[TensorDictBase]:
    """:func:`decision_transitions` of a collected batch (``trajectory``: its frames' trajectory
    ids), after the decisions its trajectory left open at the end of its previous batch, which
    ``open_tails`` holds by trajectory id. The decisions still open at this batch's end go into
    ``open_tails`` in turn, so that every decision is taken once, whichever worker's batch comes next."""
    if (carried := open_tails.pop(int(trajectory[0]), None)) is not None:
        batch = torch.cat([carried, batch])
    if len(tail := open_decisions(batch)):
        open_tails[int(trajectory[-1])] = tail
    return decision_transitions(batch)


def open_decisions(batch: TensorDictBase) -> TensorDictBase:
    """The frames of ``batch`` from its first decision still open at its end (the agent is not due
    again before the batch ends, and the episode goes on), to put before the same trajectory's next
    batch. Only the open decisions keep their ``due`` flag, so that :func:`decision_transitions`
    takes every other decision once. Empty when every decision in ``batch`` is closed (always with
    one agent)."""
    decided, ends = _decisions_and_ends(batch)
    frames = torch.arange(decided.shape[0]).reshape(-1, 1)
    last_end = torch.where(ends, frames, -1).amax(0)  # per agent; -1: no end in the batch
    still_open = decided & (frames > last_end)  # at most one decision per agent
    if not still_open.any():
        return batch[:0]
    first = int(still_open.any(1).nonzero()[0])
    tail = batch[first:]  # a new TensorDict: setting its flags leaves ``batch``'s alone
    tail[GROUP, "due"] = still_open[first:].reshape(tail[GROUP, "due"].shape).to(tail[GROUP, "due"].dtype)
    return tail


def _decisions_and_ends(batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """Per frame and agent (``[frames, agents]``): whether the agent decided, and whether its
    decision's transition ends there (it is due at the next step, or the episode ends)."""
    group, after = batch[GROUP], batch["next", GROUP]
    size, agents = group.batch_size
    decided = group["due"].reshape(size, agents) > 0
    ends = (after["due"].reshape(size, agents) > 0) | after["done"].reshape(size, agents)
    return decided, ends


def n_step_returns(batch: TensorDictBase, n: int, gamma: float) -> TensorDictBase:
    """A copy of ``batch`` (one trajectory's transitions in time order) with each frame's reward
    replaced by its discounted return over the next ``n`` decisions and its next state by the one
    ``n`` decisions on, so that ``DQNLoss``'s one-step target becomes an n-step one.

    Each frame's discount exponent is its ``steps_to_next_obs`` (1 per decision, or the simulated
    time with ``time_discount``); the window's exponents add up into the bootstrap's. A window stops
    at the frame where the episode ends and at the end of the batch. ``n = 1`` (or an empty batch)
    returns ``batch``."""
    if n == 1 or batch.shape[0] == 0:
        return batch
    size = batch.shape[0]
    agents = batch["next", GROUP]
    reward, steps = agents["reward"], agents["steps_to_next_obs"]
    episode_ends = agents["done"].reshape(size, -1).any(-1)
    frames = torch.arange(size)
    returns, exponent, last = reward, steps, frames
    extends = ~episode_ends
    for k in range(1, n):
        later = (frames + k).clamp(max=size - 1)
        extends = extends & (frames + k < size)
        grow = extends.reshape(size, *([1] * (reward.ndim - 1)))
        returns = torch.where(grow, returns + gamma**exponent * reward[later], returns)
        exponent = torch.where(grow, exponent + steps[later], exponent)
        last = torch.where(extends, later, last)
        extends = extends & ~episode_ends[later]
    out = batch.copy()
    out["next", GROUP] = agents[last]
    out["next", GROUP, "reward"] = returns
    out["next", GROUP, "steps_to_next_obs"] = exponent
    return out


def _restore_replay(buffer: ReplayBuffer, path: Path, scenario: str, frames: int) -> None:
    """Refill ``buffer`` from the replay file saved with the checkpoint of ``frames`` frames; without
    one (a run from before replay files, or a file that does not match), say it starts empty."""
    try:
        saved = load_checkpoint(path, scenario, holds="buffer")
    except signal_marl.ConfigurationError as error:
        reason = str(error)
    else:
        if saved["frames"] == frames:
            buffer.load_state_dict(saved["buffer"])
            return
        reason = f"{path} holds the buffer of frame {saved['frames']}, not the checkpoint's {frames}"
    print(f"resuming with an empty replay buffer ({reason}); it refills before learning resumes",
          file=sys.stderr)  # fmt: skip


def validate(save: Callable[[Path], None], out: Path, config: DQNConfig, in_process: bool) -> float:
    """Mean delay per vehicle (s) of the current greedy policy over the validation's periods and seeds.

    ``in_process`` runs them in this process, which is free of SUMO when the collector's environments
    run in workers of their own; starting a worker costs about 4 s, most of a validation's time."""
    candidate = out / "validation.pt"
    save(candidate)
    try:
        result = signal_marl.evaluate("dqn", config.scenario, periods=config.validation_periods,
                                      seeds=config.validation_seeds, workers=0 if in_process else 1,
                                      progress=False, checkpoint=candidate)  # fmt: skip
    finally:
        candidate.unlink()
    if result.failures:
        return math.inf
    return sum(run["mean_delay_s"] for run in result.summary) / len(result.summary)


def check_collector_workers(collector: Collector) -> None:
    """Refuse to go on once a collector worker has died (an error in its environment, a killed
    process): the weight sync that follows each batch waits for every worker's acknowledgement, a
    dead one's for TorchRL's timeout (60 s; for good with TorchRL 0.15's default scheme)."""
    ended = [(i, p.exitcode) for i, p in enumerate(getattr(collector, "procs", ())) if not p.is_alive()]
    failed = [(i, code) for i, code in ended if code != 0] or ended  # not one that then ended cleanly
    if failed:
        named = ", ".join(f"worker {i} (exit code {code})" for i, code in failed)
        raise signal_marl.SimulationError(
            f"the collector's {named} died, its error (if it raised one) printed above; "
            "--resume continues the run from its last checkpoint, if it has one"
        )


def learn(
    buffer: ReplayBuffer, updates: int, batch_size: int, gradient, optimiser, target_updater
) -> Iterator[float]:
    """Take ``updates`` gradient steps on minibatches of ``batch_size``, yielding each loss.

    Every minibatch comes from one draw: the buffer's default sampler is uniform with replacement and
    the buffer does not change in between, so this is the same as one draw per step, at a fraction of
    the cost."""
    if updates < 1:
        return
    for minibatch in buffer.sample(updates * batch_size).reshape(updates, batch_size).unbind(0):
        optimiser.zero_grad()
        value = gradient(minibatch)
        optimiser.step()
        target_updater.step()
        yield float(value)


def _has_compiler() -> bool:
    """Whether torch.compile's CPU backend finds a C++ compiler (it needs one); warn if not."""
    if any(shutil.which(name) for name in ("c++", "g++", "clang++")):
        return True
    print("no C++ compiler found: updates run uncompiled (slower); install g++ or set compile=False",
          file=sys.stderr)  # fmt: skip
    return False


def make_gradient(loss: DQNLoss, compile: bool = True) -> Callable[[TensorDictBase], torch.Tensor]:
    """``gradient(sample)``: accumulate the gradient of the loss on ``sample`` into the parameters'
    ``.grad``, as ``loss(sample)["loss"].backward()`` does; return the loss value.

    Compiled, the loss and its gradient (``torch.autograd.grad``, traced into the graph) are one
    forward-only graph (``fullgraph``: no break), so an update runs no autograd engine: for the
    paper's tiny network that is about half the cost of compiling the loss and calling
    ``backward()``, with the same values. The first call compiles; later calls skip dynamo's guard
    checks: every minibatch has the same keys, shapes and dtypes and gradients are always on, so
    the one graph is always the right one."""
    params = [p for p in loss.parameters() if p.requires_grad]

    def value_and_grads(sample: TensorDictBase) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        value = loss(sample)["loss"]
        return value.detach(), torch.autograd.grad(value, params)

    if compile:
        trace_gradient = torch._dynamo.config.patch(trace_autograd_ops=True)
        value_and_grads = _guards_checked_once(torch.compile(value_and_grads, fullgraph=True), trace_gradient)

    def gradient(sample: TensorDictBase) -> torch.Tensor:
        value, grads = value_and_grads(sample)
        for param, grad in zip(params, grads, strict=True):
            if param.grad is None:
                param.grad = grad
            else:
                param.grad += grad
        return value

    return gradient


def _guards_checked_once(compiled: Callable, compile_context: contextlib.AbstractContextManager) -> Callable:
    """``compiled`` whose first call compiles (inside ``compile_context``) and checks guards, and whose
    later calls skip them."""
    compiled_once = False

    def call(*args):
        nonlocal compiled_once
        if not compiled_once:
            compiled_once = True
            with compile_context:
                return compiled(*args)
        with torch.compiler.set_stance("default", skip_guard_eval_unsafe=True):
            return compiled(*args)

    return call


def _trim_log(log_path: Path, episodes: int) -> None:
    """Keep the header and the rows of the first ``episodes`` episodes of ``training.csv``."""
    with open(log_path, newline="") as handle:
        header, *rows = list(csv.reader(handle))
    kept = [row for row in rows if row and int(row[0]) <= episodes]
    if len(kept) < len(rows):
        text = io.StringIO(newline="")
        csv.writer(text).writerows([header, *kept])
        atomic_write_text(log_path, text.getvalue())


def _episode_stats(batch, running: dict[int, dict], reward_scale: float) -> list[dict]:
    """Accumulate each trajectory's per-step rewards and terms (the collector's workers take turns in
    the batches, so trajectories interleave); return the stats of every episode that ended. A step's
    queue and delay ratio are the mean over the agents whose readings it brought: those that were
    due, or all at the episode's end (the others' terms are 0 until their next decision)."""
    rewards = batch["next", GROUP, "reward"].sum((-1, -2)).tolist()
    read = (batch["next", GROUP, "due"] > 0) | batch["next", GROUP, "done"]
    readers = read.sum((-1, -2)).clamp(min=1)
    queues = ((batch["next", GROUP, "queue_veh"] * read).sum((-1, -2)) / readers).tolist()
    delays = ((batch["next", GROUP, "delay_ratio"] * read).sum((-1, -2)) / readers).tolist()
    dones = batch["next", "done"].reshape(-1).tolist()
    trajectories = batch["collector", "traj_ids"].reshape(-1).tolist()
    finished = []
    for trajectory, reward, queue, delay, done in zip(
        trajectories, rewards, queues, delays, dones, strict=True
    ):
        episode = running.setdefault(trajectory, {"return": 0.0, "queue": 0.0, "delay": 0.0, "steps": 0})
        episode["return"] += reward / reward_scale
        episode["queue"] += queue
        episode["delay"] += delay
        episode["steps"] += 1
        if done:
            steps = max(episode["steps"], 1)
            finished.append({"return": episode["return"], "queue": episode["queue"] / steps,
                             "delay": episode["delay"] / steps})  # fmt: skip
            del running[trajectory]
    return finished


def _tensorboard(out: Path, resumed_from: int | None):
    """A TensorBoard writer into ``OUT/tensorboard`` (``None`` without TensorBoard). A run resumed
    after ``resumed_from`` episodes purges its own logs of the episodes after those (written past its
    checkpoint, before a hard kill), as its ``training.csv`` is trimmed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    purge = None if resumed_from is None else resumed_from + 1
    return SummaryWriter(str(out / "tensorboard"), purge_step=purge)


def plot_training_curve(
    log_path: Path, png_path: Path, title: str, reward: str = "paper", validated_on: str = ""
) -> Path:
    """Episode return and mean queue against episodes (with a 20-episode moving average), and the
    validation delay when the run validated (collapsed policies marked at the top edge; its axis
    names ``validated_on``, the validation's seeds and periods)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    with open(log_path) as handle:
        rows = list(csv.DictReader(handle))
    episodes = np.array([int(r["episode"]) for r in rows])
    validation = np.array([float(r.get("validation_delay_s") or "nan") for r in rows])
    validated = ~np.isnan(validation)
    panels = [
        ("return", f"episode return ({reward} reward)"),
        ("mean_queue_veh", "mean detector queue (veh)"),
    ]
    fig, axes = plt.subplots(1, 2 + bool(validated.any()), figsize=(16 if validated.any() else 11, 4),
                             constrained_layout=True)  # fmt: skip
    for ax, (key, label) in zip(axes, panels, strict=False):
        values = np.array([float(r[key]) for r in rows])
        ax.plot(episodes, values, color="0.75", lw=0.8, label="per episode")
        if len(values) >= 20:
            smooth = np.convolve(values, np.ones(20) / 20, mode="valid")
            ax.plot(episodes[19:], smooth, color="C0", lw=2, label="20-episode moving average")
        ax.set_ylabel(label)
        ax.legend()
    if validated.any():
        ax = axes[2]
        best = np.nanargmin(validation)
        # The scale shows the good policies apart; a collapsed one (often 100 times the delay) or a
        # failed validation (inf) is drawn at the top edge as a triangle instead of squashing them flat.
        found = np.isfinite(validation[best])  # a run whose validations all failed keeps no best.pt
        low = validation[best] if found else 1.0
        top = 1.3 * low
        shown = np.minimum(validation[validated], top)
        ax.plot(episodes[validated], shown, "o-", color="C1", label="greedy policy")
        off = validation[validated] > top
        if off.any():
            ax.plot(episodes[validated][off], shown[off], "^", color="C3", ms=9,
                    label=f"> {top:.1f} s or failed")  # fmt: skip
        if found:
            ax.plot(episodes[best], validation[best], "*", color="C3", ms=14, label="kept (best.pt)")
        ax.set_ylim(0.97 * low, 1.15 * top)  # room for the legend above the top edge
        ax.set_ylabel(f"validation mean delay (s){', ' if validated_on else ''}{validated_on}")
        ax.legend(loc="upper center", ncols=3, fontsize="small")
    for ax in axes:
        ax.set_xlabel("training episode (1 simulated hour each)")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.savefig(png_path, dpi=130)
    plt.close(fig)
    return png_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("runs/dqn"))
    parser.add_argument("--preset", default=None, choices=sorted(PRESETS), help="default: default")
    parser.add_argument("--episodes", type=int, default=None)
    parser.add_argument("--scenario", default=None, help="default: douglas-70th-v0, or the resumed run's")
    parser.add_argument("--seed", type=int, default=None, help="default: 0")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="override DQNConfig fields (JSON values; a bare word is a string)")  # fmt: skip
    args = parser.parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        return _run(parser, args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    try:
        overrides = parse_settings(args.set)
        if args.episodes is not None:
            overrides["episodes"] = args.episodes
        given = {
            key: value
            for key, value in {"preset": args.preset, "seed": args.seed, "scenario": args.scenario}.items()
            if value is not None
        }
        if args.resume and (args.out / "checkpoint.pt").exists():
            # a resumed run keeps its configuration (its scenario too), and its length unless told
            config = dataclasses.replace(check_resume(args.out, given | overrides), **overrides)
        else:
            config = make_config(
                given.pop("preset", "default"),
                **{"scenario": "douglas-70th-v0", "seed": 0, **given, **overrides},
            )
    except ValueError as exc:  # and ConfigurationError
        parser.error(str(exc))
    try:
        path = train(config, args.out, resume=args.resume)
    except (signal_marl.ConfigurationError, signal_marl.UnknownScenarioError) as exc:
        parser.error(exc.args[0])  # e.g. a bad scenario, an occupied folder, a foreign checkpoint
    except signal_marl.SimulationError as exc:  # e.g. a collector worker died
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    except KeyboardInterrupt:
        return 130
    print(f"checkpoint: {path}")
    return 0


def _exit_on_sigterm(signum: int, _frame: object) -> None:
    """SIGTERM (a job scheduler's stop) ends the run as Ctrl-C does: checkpoint saved, workers closed."""
    raise SystemExit(128 + signum)


OWN_FLAGS = ("scenario", "seed", "preset")
"""Fields of :class:`DQNConfig` that the command line sets with a flag of their own, not ``--set``."""


def parse_settings(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as overrides of :class:`DQNConfig`; an unknown key (named with the
    closest valid one), one of :data:`OWN_FLAGS` or an item without ``=`` is refused."""
    fields = [field.name for field in dataclasses.fields(DQNConfig)]
    overrides = {}
    for item in items:
        key, equals, text = item.partition("=")
        if not equals:
            raise ValueError(f"--set takes KEY=VALUE items, got {item!r}")
        if key in OWN_FLAGS:
            raise ValueError(f"--set: {key} has its own flag: use --{key} {text}")
        if key not in fields:
            raise ValueError(
                f"--set: unknown setting {key!r}.{closest_hint(key, fields)} Valid settings: {fields}"
            )
        try:
            overrides[key] = json.loads(text)
        except json.JSONDecodeError:
            overrides[key] = text
    return overrides


if __name__ == "__main__":
    sys.exit(main())
