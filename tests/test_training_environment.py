"""The training environments of the collector's workers."""

from __future__ import annotations

import pytest

from signal_marl import ConfigurationError, training
from signal_marl.torchrl_env import SignalTorchEnv


def test_collector_workers_run_distinct_demands_that_together_are_the_runs_episodes():
    config = training.make_config("default", seed=2)
    envs = [training.env_factory(config, 5, worker, 3)() for worker in range(3)]
    real = envs[0].core.reset(seed=0)  # one real reset; the spies hand its readings back
    seen: dict[int, list[int]] = {w: [] for w in range(3)}
    for worker, env in enumerate(envs):
        env.core.reset = lambda seed=None, options=None, w=worker: (seen[w].append(seed), real)[1]
        for _ in range(3):
            env.reset()
    envs[0].core.close()
    base = 2 * 1_000_003
    assert seen == {w: [base + 5 + w + 3 * k for k in range(3)] for w in range(3)}  # episodes dealt in turn
    assert sorted(s for seeds in seen.values() for s in seeds) == list(range(base + 5, base + 14))
    with pytest.raises(ConfigurationError, match="episode_stride must be a whole number >= 1, got 0"):
        SignalTorchEnv("douglas-70th-v0", episode_stride=0)
