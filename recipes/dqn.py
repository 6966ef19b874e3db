"""Train the paper's DQN agent (Tan et al. 2019) on a signal_marl scenario with TorchRL.

    python recipes/dqn.py --out runs/dqn                          # the default preset, 500 episodes
    python recipes/dqn.py --preset paper --episodes 50            # the paper's exact recipe, shorter
    python recipes/dqn.py --out runs/dqn --episodes 20 --compile False --hidden 64 64
    python recipes/dqn.py --out runs/dqn --resume                 # continue from runs/dqn/checkpoint.pt
    python recipes/dqn.py --help                                  # every setting, documented

Reads top to bottom: configuration, environment, model, exploration, buffer, loss, optimiser, logger,
collector, loop. Every part comes from the public API of ``signal_marl.training``, whose ``train()``
composes the same parts (it is what ``signal-marl reproduce`` runs); change a block here to try an
idea, and keep the rest.

Writes ``OUT/checkpoint.pt`` (every few episodes, atomically, keeping the one before as
``checkpoint.prev.pt``, and on Ctrl-C or SIGTERM at the next safe point), ``OUT/replay.pt`` (the
replay buffer, beside each checkpoint), ``OUT/best.pt`` (when validating), ``OUT/training.csv`` and
``OUT/training_curve.png``. A resumed run starts from the checkpoint's weights, optimiser,
exploration, counters and replay buffer, so it learns again at once.
"""

from __future__ import annotations

import sys

import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, ReplayBuffer

from signal_marl import training

PROG = "recipes/dqn.py"


def main(argv: list[str] | None = None) -> int:
    # -- configuration: one dataclass (training.DQNConfig), its presets, parsed by tyro --------------
    # --preset sets the defaults (default: "default"); --resume takes the run's own configuration.
    command = training.parse_command(argv, prog=PROG)
    # SIGINT / SIGTERM only request a stop: the loop saves the checkpoint at its next safe point.
    with training.StopRequests() as stop, training.exit_on_error(PROG):
        config, state = training.open_run(command.config, command.out, command.resume, command.restart)
        if state is not None and state["counters"]["episodes"] >= config.episodes:
            print(f"the run in {command.out} has its {config.episodes} episodes already")
            return 0
        training.seed_learner(config)  # torch's seed; the demand seeds follow training.seeds

        # -- environment: every signal of the scenario is an agent of one group ("agents") ------------
        # A TorchRL env over the PettingZoo one; episode k runs demand seed seed * 1000003 + k.
        shape = training.EnvShape.probe(config)  # agents, observation size, actions, symmetries

        # -- model: MLP 32-16 ReLU -> one Q-value per action, shared by every agent -------------------
        # greedy over the action mask (a maxed-out green cannot be kept)
        policy = training.make_policy(config, shape)

        # -- exploration: epsilon-greedy, 1 -> 0.005 over 20,000 frames -------------------------------
        exploration = training.make_exploration(config, shape)
        explore = TensorDictSequential(policy, exploration)

        # -- buffer: uniform replay of one transition per agent decision ------------------------------
        # (training.DecisionAssembler turns collected steps into decisions; the Learner feeds it)
        buffer = ReplayBuffer(storage=LazyTensorStorage(config.buffer_size))

        # -- loss: DQN (or Double DQN) on the agent-level keys, hard target-network updates -----------
        # discounted by gamma ** steps_to_next_obs (per decision, or by simulated time)
        loss, target_updater = training.make_loss(policy, config)

        # -- optimiser: Adam; the loss and its gradient compiled into one graph ---------------------
        optimiser = torch.optim.Adam(loss.parameters(), lr=config.lr, fused=True)
        gradient = training.make_gradient(loss, compile=config.compile and training.has_compiler())
        learner = training.Learner(config, policy, exploration, buffer, loss, target_updater, optimiser,
                                   gradient)  # fmt: skip

        # -- logger: training.csv (and TensorBoard), validation, checkpoints --------------------------
        # a resumed run takes its checkpoint's state (weights, optimiser, counters, replay buffer)
        run = training.TrainingRun(config, command.out, shape, learner, stop, state)

        # -- collector: the environments run in worker processes, concurrently with learning --------
        # (collector_workers=0 collects in this process, in turn with learning: slower, deterministic)
        collector = training.make_collector(config, explore, run.counters["next_episode"])

        # -- loop -------------------------------------------------------------------------------------
        with run, collector as batches:
            for batch in batches:
                batch = learner.observe(batch)  # its decisions into the buffer, epsilon annealed
                learner.learn()  # the gradient steps due (updates_per_frame, after replay_start)
                run.sync(batches)  # the new weights to the workers
                if run.end_episodes(batch):  # log, validate, checkpoint; the end or a stop
                    break
        path = run.finish()  # the last checkpoint, the training curve (a stop saves and ends here)
    print(f"checkpoint: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
