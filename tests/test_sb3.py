"""Stable-Baselines3 (the ``sb3`` extra) trains on the Gymnasium env of the reference intersection as it
is, with no wrapper of the user's own: a smoke run of DQN and PPO over a few thousand steps."""

from __future__ import annotations

import pytest

sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")
from stable_baselines3.common.env_checker import check_env  # noqa: E402

STEPS = 2048
"""Decisions per algorithm: at 600 s per episode (40 to 200 decisions), several episodes each."""


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny MLP: more threads only contend with SUMO
    yield
    torch.set_num_threads(threads)


def test_stable_baselines3s_env_checker_passes(make_gym):
    check_env(make_gym(duration_s=60).unwrapped, warn=False)


@pytest.mark.parametrize(
    ("algorithm", "settings"),
    [
        ("DQN", {"learning_starts": 256, "train_freq": 4, "buffer_size": 4096}),
        ("PPO", {"n_steps": 512, "batch_size": 128, "n_epochs": 2}),
    ],
)
def test_dqn_and_ppo_run_several_episodes(make_gym, algorithm, settings):
    env = make_gym(network="training", demand="morning", duration_s=600)
    model = getattr(sb3, algorithm)("MlpPolicy", env, seed=0, device="cpu", **settings)
    model.learn(total_timesteps=STEPS)
    assert model.num_timesteps >= STEPS
    episodes = list(model.ep_info_buffer)  # SB3's Monitor: one entry per finished episode
    assert len(episodes) >= 10
    assert all(40 <= e["l"] <= 200 for e in episodes)  # 600 s of 3 s keeps or 15 s changes
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(int(action))
