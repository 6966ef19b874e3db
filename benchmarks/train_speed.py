"""Training throughput of the DQN recipe: collection alone, learning alone, the full loop, and SUMO.

Run: ``python benchmarks/train_speed.py [--frames 3000]``. Prints frames (decisions) per second for
each part, in one process, on the training demand, and the ratios to SUMO's own cost for the same
simulated time, on the training network and the paper's training demand. The project's target, the
500-episode paper recipe in 10 minutes, is measured by running it (``python recipes/dqn.py --preset
paper``): a few episodes of the full loop mostly time compiling and starting the workers.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import EGreedyModule

from signal_marl import training
from signal_marl.torchrl_env import GROUP
from signal_marl.training import build_policy
from signal_marl.training.transitions import REPLAY_KEYS

SCENARIO = "douglas-70th-v0"


def collection(frames: int) -> tuple[float, list[torch.Tensor], float]:
    """Frames per second of the TorchRL collector (exploring policy) and SUMO's share of the time, on
    the paper recipe's training environment."""
    env = training.env_factory(training.make_config("paper", scenario=SCENARIO))()
    policy = build_policy(env.observation_spec[GROUP, "observation"].shape[-1], (32, 16), None)
    greedy = EGreedyModule(spec=env.full_action_spec[GROUP, "action"], action_key=(GROUP, "action"),
                           action_mask_key=(GROUP, "action_mask"))  # fmt: skip
    explore = TensorDictSequential(policy, greedy)
    sim = env.core._sim
    sumo_s = 0.0
    original = sim.step

    def timed_step():
        nonlocal sumo_s
        t = time.perf_counter()
        result = original()
        sumo_s += time.perf_counter() - t
        return result

    sim.step = timed_step
    whole_batches = -(-frames // 128) * 128  # the collector collects whole batches
    collector = Collector(create_env_fn=env, policy=explore, frames_per_batch=128, total_frames=whole_batches,
                          auto_register_policy_transforms=False)  # fmt: skip
    batches = []
    start = time.perf_counter()
    for batch in collector:
        batches.append(batch.reshape(-1))
    wall = time.perf_counter() - start
    collector.shutdown()
    env.close()
    return sum(len(batch) for batch in batches) / wall, batches, sumo_s / wall


def learning(batches: list, updates: int) -> float:
    """Gradient steps per second of the recipe's update (compiled DQNLoss, fused Adam, HardUpdate) at
    minibatch 16, after compiling, 128 at a time (one collector batch's worth, as in the recipe)."""
    config = training.make_config("paper")
    policy = build_policy(batches[0][GROUP, "observation"].shape[-1], (32, 16), None)
    loss, target = training.make_loss(policy, config)
    optimiser = torch.optim.Adam(loss.parameters(), lr=1e-3, fused=True)
    gradient = training.make_gradient(loss)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000))
    for batch in batches:
        batch["next", GROUP, "steps_to_next_obs"] = torch.ones_like(batch["next", GROUP, "reward"])
        buffer.extend(batch.select(*REPLAY_KEYS))

    def steps(n: int) -> None:
        for _ in training.learn(buffer, n, 16, gradient, optimiser, target):
            pass

    steps(1)  # compiles
    start = time.perf_counter()
    for _ in range(updates // 128):  # as the recipe does: a collector batch's 128 updates at a time
        steps(128)
    return (updates // 128 * 128) / (time.perf_counter() - start)


def full_loop(episodes: int, workers: int) -> float:
    config = training.make_config("paper", episodes=episodes, replay_start=256, collector_workers=workers)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        checkpoint = training.train(config, Path(folder), progress=False)
        wall = time.perf_counter() - start
        frames = training.load_checkpoint(checkpoint)["counters"]["frames"]
    return frames / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(1)
    np.random.seed(0)
    collect_fps, batches, sumo_share = collection(args.frames)
    learn_ups = learning(batches, 3000)
    loop_fps = full_loop(args.episodes, args.workers)
    sumo_fps = collect_fps / sumo_share
    print(f"training demand, {SCENARIO}; one frame = one decision of the agent")
    print(f"  SUMO alone (simulationStep)     : {sumo_fps:8.0f} frames/s")
    print(f"  collection (env + policy)       : {collect_fps:8.0f} frames/s  "
          f"({sumo_share:.0%} of it in SUMO; ratio to SUMO {sumo_fps / collect_fps:.2f})")  # fmt: skip
    print(f"  learning alone (update steps)   : {learn_ups:8.0f} updates/s at minibatch 16")
    print(f"  full loop, {args.workers} workers, {args.episodes} episodes (with compile, start-up): "
          f"{loop_fps:6.0f} frames/s "
          f"(ratio to SUMO {sumo_fps / loop_fps:.2f})")  # fmt: skip
    print("  (a short full loop is dominated by compiling and starting the workers: time the 500 episodes")
    print("   themselves with `python recipes/dqn.py --preset paper`)")


if __name__ == "__main__":
    main()
