"""The lean TorchRL env gives the PettingZoo env's trajectories."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import signal_marl
from signal_marl.torchrl_env import GROUP, SignalTorchEnv


def test_torchrl_env_and_pettingzoo_env_give_identical_trajectories():
    actions = [int(a) for a in np.random.default_rng(5).integers(0, 2, 150)]
    torch_env = SignalTorchEnv("douglas-70th-v0", seed=11, demand="1700")
    td = torch_env.reset()
    torch_steps = [(td[GROUP, "observation"][0].numpy().copy(), None)]
    assert float(td[GROUP, "duration_s"][0, 0]) == 0.0
    for action in actions:
        td[GROUP, "action"] = torch.tensor([action])
        before_s = torch_env.core.time_s
        td = torch_env.step(td)["next"]
        assert float(td[GROUP, "duration_s"][0, 0]) == torch_env.core.time_s - before_s
        torch_steps.append((td[GROUP, "observation"][0].numpy().copy(), float(td[GROUP, "reward"][0, 0])))
    torch_env.close()

    env = signal_marl.parallel_env("douglas-70th-v0", demand="1700")
    obs, _ = env.reset(seed=11)
    pz_steps = [(obs["C"], None)]
    for action in actions:
        obs, rewards, *_ = env.step({"C": action})
        pz_steps.append((obs["C"], rewards["C"]))
    env.close()
    assert len(torch_steps) == len(pz_steps)
    np.testing.assert_array_equal(torch_steps[0][0], pz_steps[0][0])
    for (o1, r1), (o2, r2) in zip(torch_steps[1:], pz_steps[1:], strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == pytest.approx(r2, rel=1e-6)
