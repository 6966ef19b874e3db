"""Training the paper's DQN agent with TorchRL (needs the package's ``train`` extra).

The building blocks, one job per module, which `train` and ``recipes/dqn.py`` compose:

- `config`: `DQNConfig` (every setting, documented) and its presets;
- `environment`: the training environment of each collector worker;
- `model`: the shared Q-network, its greedy policy and exploration;
- `transitions`: collected steps -> one replay transition per decision;
- `learning`: the loss, the gradient step and the `Learner`;
- `collector`: the collector and its workers;
- `logger` and `curve`: the log and its figure;
- `checkpoint`: the checkpoint format (read with ``weights_only=True``);
- `seeds`: the seed scheme;
- `validation` and `resume`: validation, resume;
- `stop`: stopping at a safe point on SIGINT / SIGTERM;
- `run`: a run in its folder, and `train`;
- `command_line`: the command line (tyro);
- `controller`: a trained checkpoint as an evaluation controller.
"""

from signal_marl.training.checkpoint import (
    CHECKPOINT_FORMAT,
    load_checkpoint,
    previous_path,
    restore_replay,
    save_checkpoint,
    save_keeping_previous,
)
from signal_marl.training.collector import check_collector_workers, make_collector
from signal_marl.training.command_line import TrainCommand, exit_on_error, main, parse_command
from signal_marl.training.config import PRESETS, DQNConfig, make_config, training_demand
from signal_marl.training.controller import DQNController
from signal_marl.training.curve import draw_training_curve, plot_training_curve
from signal_marl.training.environment import EnvShape, env_factory
from signal_marl.training.learning import Learner, has_compiler, learn, make_gradient, make_loss
from signal_marl.training.logger import EpisodeTracker, TrainingLog
from signal_marl.training.model import (
    ScaledMLP,
    build_policy,
    make_exploration,
    make_policy,
    observation_scale,
    policy_from_checkpoint,
)
from signal_marl.training.resume import (
    check_resume,
    checkpoint_config,
    checkpoint_seeds,
    open_run,
    refuse_existing_run,
    run_config,
    run_seeds,
)
from signal_marl.training.run import TrainingRun, build_learner, seed_learner, train
from signal_marl.training.stop import StopRequests
from signal_marl.training.transitions import DecisionAssembler, n_step_returns
from signal_marl.training.validation import validate

__all__ = [
    "CHECKPOINT_FORMAT",
    "PRESETS",
    "DQNConfig",
    "DQNController",
    "DecisionAssembler",
    "EnvShape",
    "EpisodeTracker",
    "Learner",
    "ScaledMLP",
    "StopRequests",
    "TrainCommand",
    "TrainingLog",
    "TrainingRun",
    "build_learner",
    "build_policy",
    "check_collector_workers",
    "check_resume",
    "checkpoint_config",
    "checkpoint_seeds",
    "draw_training_curve",
    "env_factory",
    "exit_on_error",
    "has_compiler",
    "learn",
    "load_checkpoint",
    "main",
    "make_collector",
    "make_config",
    "make_exploration",
    "make_gradient",
    "make_loss",
    "make_policy",
    "n_step_returns",
    "observation_scale",
    "open_run",
    "parse_command",
    "plot_training_curve",
    "policy_from_checkpoint",
    "previous_path",
    "refuse_existing_run",
    "restore_replay",
    "run_config",
    "run_seeds",
    "save_checkpoint",
    "save_keeping_previous",
    "seed_learner",
    "train",
    "training_demand",
    "validate",
]
