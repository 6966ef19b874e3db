"""The training's one configuration, `DQNConfig`, and its presets.

Every field is documented below; the documentation is also the command line's help
(``python recipes/dqn.py --help``), which `tyro` builds from this dataclass.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import signal_marl
from signal_marl.demand import TRAIN, TRAIN_HOURS
from signal_marl.evaluation import checked_periods, checked_seeds
from signal_marl.sumo_files import ROUTE_FILES_DEMAND
from signal_marl.training.seeds import validation_overlap

LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")
"""What ``DQNLoss`` takes as its ``loss_function``."""
TRAINING_DEMANDS = (TRAIN, TRAIN_HOURS)
"""The training demand samplers (the real periods are for validation and evaluation)."""


@dataclass(frozen=True)
class DQNConfig:
    """Every knob of a DQN training; the defaults are the paper's Table 1 (``preset="paper"``)."""

    scenario: str = "douglas-70th-v0"
    """The registered scenario (or the path of a ``.sumocfg``) to train on."""
    episodes: int = 500
    """Training episodes (one simulated hour each); a resumed run may change it."""
    hidden: tuple[int, ...] = (32, 16)
    """The Q-network's hidden layer widths (ReLU)."""
    gamma: float = 0.99
    """The discount per decision (or per scenario decision step with ``time_discount``)."""
    lr: float = 1e-3
    """Adam's learning rate."""
    batch_size: int = 16
    """Transitions per gradient step."""
    eps_start: float = 1.0
    """Epsilon-greedy exploration at the first frame."""
    eps_end: float = 0.005
    """Epsilon-greedy exploration after ``eps_steps`` frames."""
    eps_steps: int = 20_000
    """Frames over which epsilon falls linearly from ``eps_start`` to ``eps_end``."""
    replay_start: int = 15_000
    """Transitions in the replay buffer before learning starts."""
    target_update: int = 2_000
    """Gradient steps between two hard updates of the target network."""
    buffer_size: int = 100_000
    """Transitions the replay buffer keeps (the oldest go first)."""
    updates_per_frame: float = 1.0
    """Gradient steps per collected frame (fractions accumulate: 1/3 is one step every 3 frames)."""
    compile: bool = True
    """Compile the loss with ``torch.compile`` (same result, faster updates; needs a C++ compiler)."""
    double_dqn: bool = False
    """Double DQN's target: the online network chooses the next action, the target network values it."""
    dueling: bool = False
    """A dueling head: the state value plus the actions' advantages (see
    `ScaledMLP`)."""
    mirror: bool = False
    """Average the Q-values over the mirror images of each junction (each phase's two opposing
    approaches swapped or not; see `signal_marl.observation.mirror_symmetries`), so that
    approaches alike are treated alike and each transition teaches every image of itself."""
    n_step: int = 1
    """Decisions summed into each TD target's reward before bootstrapping (1: one-step TD). Windows
    stop at an episode's end and at the end of a collected batch (shorter there, still exact)."""
    time_discount: bool = False
    """Discount by simulated time (gamma per scenario decision step, the paper's 3 s, so gamma**5
    over a 15 s change) instead of once per decision."""
    normalise: bool = False
    """Scale every observation entry to order one by fixed physical units (see
    `observation_scale`)."""
    reward_scale: float = 1.0
    """Factor on every reward before it enters the replay buffer (the log shows unscaled returns)."""
    loss_function: Literal["l1", "l2", "smooth_l1"] = "l2"
    """The TD error's loss (``smooth_l1``: Huber)."""
    frames_per_batch: int = 128
    """Frames (decisions) per collected batch."""
    collector_workers: int = 2
    """Processes that collect (0: collect in this process, in turn with learning: slower, deterministic)."""
    seed: int = 0
    """The run's seed: torch's, and the base of the training episodes' demand seeds (see
    `signal_marl.training.seeds`)."""
    max_insertion_delay_s: int | None = 120
    """Drop a vehicle that waits so long to enter the network (``None``: never)."""
    demand: Literal["train", "train-hours"] = "train"
    """The training demand sampler: ``"train"`` (the paper's uniform draw per direction) or
    ``"train-hours"`` (an hour of the volume table, each direction scaled by U(0.75, 1.25)). A
    scenario of SUMO files trains on its own routes, each episode with its own seed, whatever this
    says."""
    network: str = "training"
    """``"training"`` (the scenario's training network, shorter approaches, if it has one) or ``"full"``."""
    train_range_veh_h: tuple[float, float] | None = None
    """The ``"train"`` sampler's volume range per direction (``None``: the scenario's)."""
    reward: str = "paper"
    """The reward, by its registered name (see `signal_marl.rewards`)."""
    observation: str = "paper"
    """The observation layout (see `signal_marl.observation`)."""
    action: Literal["keep-change", "phase"] = "keep-change"
    """``"keep-change"`` (the paper's) or ``"phase"`` (the agent names the next green phase)."""
    decision_s: int | None = None
    """The agent's keep step in seconds (``None``: the scenario's, the paper's 3 s)."""
    max_out: bool = False
    """End every green at the scenario's ``max_green_s`` (60 s), as a field controller's max-out does
    (``Timings.max_out``): the agent's keep is masked there, in training and in evaluation."""
    checkpoint_every: int = 10
    """Episodes between two periodic checkpoints (a stop and the run's end save one too)."""
    validate_every: int = 0
    """Every so many episodes, evaluate the greedy policy on the real periods and keep the best one as
    ``best.pt`` (0: never; the last one is used)."""
    validation_seeds: tuple[int, ...] = (20000,)
    """The validation's demand seeds (never the run's training seeds; ``signal-marl reproduce``
    evaluates on none of them); the mean delay over them and the periods picks ``best.pt``."""
    validation_periods: tuple[str, ...] = ("all",)
    """The scenario's periods the validation runs (``("all",)``: every one)."""
    preset: Literal["paper", "default"] = "paper"
    """The preset these settings started from (see `PRESETS`)."""

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):  # lists (from Python or a checkpoint) held as tuples
            if isinstance(getattr(self, field.name), list):
                object.__setattr__(self, field.name, tuple(getattr(self, field.name)))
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
        self._check_choices()
        try:
            checked_periods(self.validation_periods, self.scenario)
        except signal_marl.UnknownScenarioError as error:
            raise ValueError(str(error)) from None
        except signal_marl.ConfigurationError as error:
            raise ValueError(f"validation_periods: {error}") from None
        if not self.validation_seeds:
            raise ValueError("validation_seeds must name one or more seeds, got []; e.g. 20000")
        try:
            checked_seeds(self.validation_seeds)
        except signal_marl.ConfigurationError as error:
            raise ValueError(f"validation_seeds: {error}") from None
        overlap = validation_overlap(self)
        if overlap:
            raise ValueError(overlap)

    def _check_choices(self) -> None:
        """Refuse a field outside its choices (Python callers and checkpoints; the command line
        offers only the valid ones)."""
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


PRESETS: dict[str, dict[str, object]] = {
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
"""Each preset's settings that differ from `DQNConfig`'s defaults (the paper's)."""


def make_config(preset: str = "default", **overrides: object) -> DQNConfig:
    """The configuration of ``preset`` with ``overrides`` (fields of `DQNConfig`; an unknown
    preset is refused by its check)."""
    return DQNConfig(**{**PRESETS.get(preset, {}), "preset": preset, **overrides})


def training_demand(config: DQNConfig) -> str:
    """The demand the training runs: ``config.demand``, or a scenario of SUMO files' own routes."""
    return ROUTE_FILES_DEMAND if signal_marl.spec(config.scenario).files is not None else config.demand
