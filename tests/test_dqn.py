"""The recipe: its loss, transitions and learning step by hand; it trains, checkpoints, resumes and
stops cleanly; a checkpoint loads as a controller."""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

import signal_marl
from signal_marl import ConfigurationError
from signal_marl.cli import main
from signal_marl.dqn import DQNController, load_checkpoint, save_checkpoint
from signal_marl.observation import OBSERVATIONS, mirror_symmetries, observation_size
from signal_marl.report import load_recipe
from signal_marl.runner import controller_context, run_one
from signal_marl.torchrl_env import GROUP, SignalTorchEnv
from tests.conftest import children, rows, running, tiny_config


def keep_and_change_sample(recipe, config, obs, action, next_obs) -> TensorDict:
    """Two one-agent transitions for the loss: a 3 s keep with reward -1 and a 15 s change with
    reward -5, neither ending the episode, discounted as ``config`` says."""
    duration = torch.tensor([[[3.0]], [[15.0]]])
    return TensorDict(
        {GROUP: {"observation": obs, "action": action, "action_mask": torch.ones(2, 1, 2, dtype=torch.bool)},
         "next": {GROUP: {"observation": next_obs, "action_mask": torch.ones(2, 1, 2, dtype=torch.bool),
                          "reward": torch.tensor([[[-1.0]], [[-5.0]]]),
                          "done": torch.zeros(2, 1, 1, dtype=torch.bool),
                          "terminated": torch.zeros(2, 1, 1, dtype=torch.bool),
                          "steps_to_next_obs": recipe.discount_steps(duration, config)}}},
        batch_size=[2],
    )  # fmt: skip


@pytest.mark.parametrize("time_discount", [False, True])
def test_td_target_discounts_by_simulated_time(time_discount):
    recipe = load_recipe()
    config = recipe.make_config("default", time_discount=time_discount, gamma=0.9)
    policy = signal_marl.dqn.build_policy(3, (4,), None)
    loss, _ = recipe.make_loss(policy, config)
    obs, next_obs = torch.tensor([[[1.0, 0.0, 2.0]]] * 2), torch.tensor([[[0.5, 1.0, 0.0]]] * 2)
    sample = keep_and_change_sample(recipe, config, obs, torch.zeros(2, 1, dtype=torch.long), next_obs)
    with torch.no_grad():
        q_next = policy[0].module(next_obs)  # target net = online net before any update
        q_next_best = q_next.gather(-1, policy[0].module(next_obs).argmax(-1, keepdim=True))
    steps = torch.tensor([1.0, 5.0]) if time_discount else torch.ones(2)
    expected = torch.tensor([-1.0, -5.0]) + 0.9**steps * q_next_best.reshape(2)
    target = loss.value_estimator.value_estimate(sample.clone()).reshape(2)
    torch.testing.assert_close(target, expected)


def test_double_dqn_loss_values_the_online_networks_choice_with_the_target_network():
    """Through DQNLoss itself, with the target network apart from the online one: the TD target of
    a step takes the action the online network would choose and the target network's value of it,
    discounted by simulated time (a 3 s keep and a 15 s change)."""
    recipe = load_recipe()
    config = recipe.make_config("default", gamma=0.9, loss_function="l2")
    assert config.double_dqn and config.time_discount  # the default preset's
    torch.manual_seed(1)
    policy = signal_marl.dqn.build_policy(3, (4,), None)
    loss, _ = recipe.make_loss(policy, config)
    obs = torch.tensor([[[1.0, 0.0, 2.0]], [[0.2, 1.0, 0.3]]])
    next_obs = torch.tensor([[[0.5, 1.0, 0.0]], [[1.0, 0.5, 2.0]]])
    sample = keep_and_change_sample(recipe, config, obs, torch.tensor([[0], [1]]), next_obs)
    net = policy[0].module
    with torch.no_grad():
        for key, value in loss.target_value_network_params.items(True, True):
            if key[-1] in ("weight", "bias"):
                value.add_(torch.randn_like(value))  # the target network as after some learning
        online_next = net(next_obs).reshape(2, 2)
        with loss.target_value_network_params.to_module(loss.value_network):
            target_next = net(next_obs).reshape(2, 2)
        chosen = online_next.argmax(-1)
        assert chosen.tolist() != target_next.argmax(-1).tolist()  # plain DQN's max would differ
        target = torch.tensor([-1.0, -5.0]) + 0.9 ** torch.tensor([1.0, 5.0]) * target_next[[0, 1], chosen]
        q = net(obs).reshape(2, 2)[[0, 1], [0, 1]]
    torch.testing.assert_close(loss(sample.clone())["loss"].detach(), ((q - target) ** 2).mean())


PAPER_SCALE = [60.0] * 4 + [10.0] * 4 + [1.0, 1.0] + [60.0]  # travel times, queues, phase, elapsed green
EXTRA_SCALE = {  # then per lane: presence, vehicles in the zone, and the layout's own readings
    "paper": [],
    "extended": [5.0] * 4 + [10.0] * 4,
    "timed": [5.0] * 4 + [10.0] * 4 + [10.0] * 4 + [60.0] * 4,  # the advance loop's gap, the oldest wait
    "radar": [5.0] * 4 + [10.0] * 4 + [3.0] * 24,  # six zones per lane
}


@pytest.mark.parametrize("kind", OBSERVATIONS)
def test_observation_scale_matches_each_layout(kind):
    scale = signal_marl.dqn.observation_scale(4, 2, kind)
    assert scale.shape == (observation_size(4, 2, kind),)
    assert scale.tolist() == PAPER_SCALE + EXTRA_SCALE[kind]


def test_dueling_head_by_hand_and_through_a_checkpoint(tmp_path):
    """Q = V + A - mean(A): with the streams' last weights zero, their biases alone set the values."""
    recipe = load_recipe()
    policy = signal_marl.dqn.build_policy(3, (4, 2), None, dueling=True)
    net = policy[0].module
    with torch.no_grad():
        for stream, bias in ((net.value, [2.0]), (net.advantage, [1.0, 5.0])):
            stream[-1].weight.zero_()
            stream[-1].bias.copy_(torch.tensor(bias))
    torch.testing.assert_close(net(torch.randn(5, 1, 3)), torch.tensor([0.0, 4.0]).expand(5, 1, 2))
    config = recipe.make_config("default", dueling=True, hidden=(4, 2))
    path = tmp_path / "dueling.pt"
    save_checkpoint(path, {"scenario": "douglas-70th-v0", "obs_dim": 3, "hidden": [4, 2],
                           "config": dataclasses.asdict(config), "policy": policy.state_dict()})  # fmt: skip
    loaded = signal_marl.dqn.policy_from_checkpoint(load_checkpoint(path))[0].module
    obs = torch.randn(7, 1, 3)
    torch.testing.assert_close(loaded(obs), net(obs))
    with pytest.raises(ValueError, match="dueling needs at least two hidden layers"):
        recipe.make_config("default", dueling=True, hidden=(32,))


def test_a_mirrored_network_values_mirror_images_alike_and_keeps_it_through_a_checkpoint(tmp_path):
    recipe = load_recipe()
    images = mirror_symmetries([(0, 2), (1, 3)], 4, "extended")
    obs = torch.rand(6, 1, 19) * 10
    plain = signal_marl.dqn.build_policy(19, (8, 4), None)[0].module
    mirrored_policy = signal_marl.dqn.build_policy(19, (8, 4), None, symmetries=images)
    mirrored = mirrored_policy[0].module
    mirrored.load_state_dict(plain.state_dict())  # the same weights: only the averaging differs
    for image in images[1:]:
        torch.testing.assert_close(mirrored(obs[..., image]), mirrored(obs))
        assert not torch.allclose(plain(obs[..., image]), plain(obs))
    by_hand = torch.stack([plain(obs[..., image]) for image in images]).mean(0)
    torch.testing.assert_close(mirrored(obs), by_hand)
    config = recipe.make_config("default", mirror=True, hidden=(8, 4))
    path = tmp_path / "mirror.pt"
    save_checkpoint(path, {"scenario": "douglas-70th-v0", "obs_dim": 19, "hidden": [8, 4],
                           "symmetries": images, "config": dataclasses.asdict(config),
                           "policy": mirrored_policy.state_dict()})  # fmt: skip
    loaded = signal_marl.dqn.policy_from_checkpoint(load_checkpoint(path))[0].module
    torch.testing.assert_close(loaded(obs), mirrored(obs))
    # one network for every signal: their phases must serve the same lanes of their observations
    assert (
        recipe._mirror_symmetries({"J1": ((0, 2), (1, 3)), "J2": ((0, 2), (1, 3))}, 4, "extended") == images
    )
    with pytest.raises(
        ConfigurationError, match="mirror needs every signal's phases to serve the same lanes"
    ):
        recipe._mirror_symmetries({"J1": ((0, 2), (1, 3)), "J2": ((0, 1), (2, 3))}, 4, "paper")


def test_n_step_returns_by_hand():
    """Five frames, the episode ending at the third: windows of 3 stop there and at the batch's end."""
    recipe = load_recipe()
    size = 5
    ends = torch.tensor([False, False, True, False, False]).reshape(size, 1, 1)
    markers = torch.arange(size, dtype=torch.float).reshape(size, 1, 1).expand(size, 1, 3).clone()
    batch = TensorDict(
        {GROUP: {"observation": markers, "action": torch.zeros(size, 1, dtype=torch.long),
                 "action_mask": torch.ones(size, 1, 2, dtype=torch.bool)},
         "next": {GROUP: {"observation": markers + 10,
                          "action_mask": torch.ones(size, 1, 2, dtype=torch.bool),
                          "reward": torch.tensor([1.0, 2, 3, 4, 5]).reshape(size, 1, 1),
                          "done": ends, "terminated": ends,
                          "steps_to_next_obs": torch.tensor([1.0, 1, 2, 1, 1]).reshape(size, 1, 1)}}},
        batch_size=[size],
    )  # fmt: skip
    out = recipe.n_step_returns(batch, 3, 0.5)
    # frame 0: 1 + 0.5**1 * 2 + 0.5**2 * 3; frame 1: 2 + 0.5 * 3; frame 3: 4 + 0.5 * 5 (the batch ends)
    assert out["next", GROUP, "reward"].flatten().tolist() == [2.75, 3.5, 3.0, 6.5, 5.0]
    assert out["next", GROUP, "steps_to_next_obs"].flatten().tolist() == [4.0, 3, 2, 2, 1]
    assert out["next", GROUP, "observation"][:, 0, 0].tolist() == [12.0, 12.0, 12.0, 14.0, 14.0]
    assert out["next", GROUP, "done"].flatten().tolist() == [True, True, True, False, False]
    assert batch["next", GROUP, "reward"].flatten().tolist() == [1.0, 2, 3, 4, 5]  # the batch is untouched
    assert recipe.n_step_returns(batch, 1, 0.5) is batch
    with pytest.raises(ValueError, match="n_step"):
        recipe.make_config("paper", n_step=0)


def agent_steps(due, next_due, done, reward, steps):
    """A batch of environment steps (lists per frame, per agent); the observations number the frames
    (plus 100 per agent) and the actions count through frames and agents."""
    size, agents = len(due), len(due[0])
    frames = torch.arange(size, dtype=torch.float).reshape(size, 1, 1) + 100 * torch.arange(agents).reshape(
        1, -1, 1
    )

    def per_agent(values):
        return torch.tensor(values, dtype=torch.float).reshape(size, agents, 1)

    done = torch.tensor(done).reshape(size, 1, 1).expand(size, agents, 1).clone()
    mask = torch.ones(size, agents, 2, dtype=torch.bool)
    group = TensorDict(
        {"observation": frames.expand(size, agents, 3).clone(), "due": per_agent(due),
         "action": torch.arange(agents * size).reshape(size, agents), "action_mask": mask},
        batch_size=[size, agents],
    )  # fmt: skip
    following = TensorDict(
        {"observation": frames.expand(size, agents, 3) + 0.5, "due": per_agent(next_due),
         "action_mask": mask.clone(), "reward": per_agent(reward), "steps_to_next_obs": per_agent(steps),
         "done": done, "terminated": done.clone()},
        batch_size=[size, agents],
    )  # fmt: skip
    return TensorDict({GROUP: group, "next": {GROUP: following}}, batch_size=[size])


def two_agents_one_changing():
    """Agent 0 decides at every step. Agent 1 changes at frame 0 and is due again after frame 2
    (its reward for the change arrives there); it decides at frame 3, which the episode's end at
    frame 4 closes; its decision at frame 5 runs past the batch."""
    return agent_steps(
        due=[[1, 1], [1, 0], [1, 0], [1, 1], [1, 0], [1, 1]],
        next_due=[[1, 0], [1, 0], [1, 1], [1, 0], [0, 0], [1, 0]],
        done=[False, False, False, False, True, False],
        reward=[[-1, 0], [-2, 0], [-3, -9], [-4, 0], [-5, -6], [-7, 0]],
        steps=[[1, 1], [1, 1], [3, 3], [1, 1], [2, 2], [1, 1]],
    )


def test_decision_transitions_span_the_steps_an_agent_is_not_due():
    """The batch above: agent 1's decision at frame 5 is left out (it stays open)."""
    recipe = load_recipe()
    batch = two_agents_one_changing()
    first, second = recipe.decision_transitions(batch)
    assert (first.batch_size, first[GROUP].batch_size, second.batch_size) == ((6,), (6, 1), (2,))
    # Agent 0: its own column, step for step.
    keys = [(GROUP, "observation"), (GROUP, "action")]
    keys += [("next", GROUP, key) for key in ("observation", "reward", "steps_to_next_obs", "done")]
    for key in keys:
        torch.testing.assert_close(first[key], batch[key][:, :1])
    # Agent 1: frame 0 -> next state of frame 2 (reward -9 over 1 + 1 + 3 steps); frame 3 -> frame 4.
    assert second[GROUP, "observation"][:, 0, 0].tolist() == [100.0, 103.0]
    assert second[GROUP, "action"].flatten().tolist() == [1, 7]
    assert second["next", GROUP, "observation"][:, 0, 0].tolist() == [102.5, 104.5]
    assert second["next", GROUP, "reward"].flatten().tolist() == [-9.0, -6.0]
    assert second["next", GROUP, "steps_to_next_obs"].flatten().tolist() == [5.0, 3.0]
    assert second["next", GROUP, "done"].flatten().tolist() == [False, True]
    assert "due" not in second[GROUP].keys() and "due" not in second["next", GROUP].keys()


def test_a_decision_open_at_a_batch_end_is_completed_by_the_next_batch():
    """The batch above, cut after frame 1: agent 1's change (frame 0) is still open
    there. The first part's open tail goes before the second part (agent 0's decisions in it no
    longer due), and the two parts give the whole batch's transitions, each decision once."""
    recipe = load_recipe()
    whole = two_agents_one_changing()
    head, rest = whole[:2], whole[2:]
    tail = recipe.open_decisions(head)
    assert tail[GROUP, "due"][:, :, 0].tolist() == [[0.0, 1.0], [0.0, 0.0]]
    assert head[GROUP, "due"][:, :, 0].tolist() == [[1.0, 1.0], [1.0, 0.0]]  # the batch is untouched
    parts = zip(
        recipe.decision_transitions(head), recipe.decision_transitions(torch.cat([tail, rest])),
        recipe.decision_transitions(whole), strict=True,
    )  # fmt: skip
    for agent, (first, second, own) in enumerate(parts):
        assert (torch.cat([first, second]) == own).all(), f"agent {agent}"
    # The whole batch leaves agent 1's decision at frame 5 open; an episode's end closes every one.
    last = recipe.open_decisions(whole)
    assert last[GROUP, "observation"][:, :, 0].tolist() == [[5.0, 105.0]]
    assert last[GROUP, "due"][:, :, 0].tolist() == [[0.0, 1.0]]
    assert len(recipe.open_decisions(whole[:5])) == 0


def test_collector_workers_run_distinct_demands_that_together_are_the_runs_episodes():
    recipe = load_recipe()
    config = recipe.make_config("default", seed=2)
    envs = [recipe.env_factory(config, 5, worker, 3)() for worker in range(3)]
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


def test_episode_stats_follow_each_trajectory_and_average_the_agents_that_read():
    """Two workers' steps interleave in a batch; a step's queue is the mean over the agents due."""
    recipe = load_recipe()
    # steps: trajectory, reward per agent, due per agent, queue per agent, episode done
    steps = [
        (0, (-1.0, -2.0), (1, 1), (4.0, 2.0), False),
        (1, (-10.0, 0.0), (1, 0), (6.0, 0.0), False),
        (0, (-3.0, 0.0), (1, 0), (8.0, 2.0), True),  # the end: every agent's readings count
        (1, (-20.0, -5.0), (0, 0), (2.0, 4.0), True),
    ]
    n = len(steps)
    done = torch.tensor([d for *_, d in steps]).reshape(n, 1)
    batch = TensorDict(
        {"collector": {"traj_ids": torch.tensor([t for t, *_ in steps])},
         "next": {"done": done, GROUP: {
             "reward": torch.tensor([r for _, r, *_ in steps]).reshape(n, 2, 1),
             "due": torch.tensor([d for _, _, d, *_ in steps], dtype=torch.float32).reshape(n, 2, 1),
             "queue_veh": torch.tensor([q for *_, q, _ in steps]).reshape(n, 2, 1),
             "delay_ratio": torch.ones(n, 2, 1),
             "done": done.reshape(n, 1, 1).expand(n, 2, 1)}}},
        batch_size=[n],
    )  # fmt: skip
    running: dict = {}
    finished = recipe._episode_stats(batch, running, reward_scale=0.5)
    # trajectory 0: return (-3 - 3) / 0.5 = -12; queues (4 + 2) / 2 = 3 and (8 + 2) / 2 = 5 -> 4
    # trajectory 1: return (-10 - 25) / 0.5 = -70; queues 6 and (2 + 4) / 2 = 3 -> 4.5
    assert finished == [
        {"return": -12.0, "queue": 4.0, "delay": 1.0},
        {"return": -70.0, "queue": 4.5, "delay": 1.0},
    ]
    assert running == {}


def test_every_decision_of_a_corridor_enters_the_replay_once():
    """Real collector batches of three signals, an episode's end among them, stitched as the recipe
    does: each agent's transitions are those of all the batches taken as one."""
    from tensordict.nn import TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.modules import EGreedyModule

    recipe = load_recipe()
    torch.manual_seed(0)
    config = recipe.make_config("default", scenario="arterial-3-v0")
    env = recipe.env_factory(config)()
    policy = signal_marl.dqn.build_policy(env.observation_spec[GROUP, "observation"].shape[-1], (8,), None)
    explore = TensorDictSequential(policy, EGreedyModule(
        spec=env.full_action_spec[GROUP, "action"], eps_init=1.0, action_key=(GROUP, "action"),
        action_mask_key=(GROUP, "action_mask"),
    ))  # fmt: skip
    collector = Collector(create_env_fn=env, policy=explore, frames_per_batch=64, total_frames=64 * 20,
                          auto_register_policy_transforms=False)  # fmt: skip
    batches, stitched, open_tails, carried = [], [], {}, 0
    for batch in collector:
        stitched.append(recipe.batch_decisions(batch, open_tails, config))  # as the recipe's loop does
        batches.append(batch.select(*recipe.REPLAY_KEYS, (GROUP, "due"), ("next", GROUP, "due")))
        carried += sum(float(tail[GROUP, "due"].sum()) for tail in open_tails.values())
    collector.shutdown()
    whole = torch.cat(batches)
    assert whole["next", GROUP, "done"].any() and carried > 10  # episodes end; decisions cross batch ends
    for agent, own in enumerate(recipe.decision_transitions(whole)):
        assert (torch.cat([per_agent[agent] for per_agent in stitched]) == own).all(), f"agent {agent}"


def test_decision_transitions_of_a_batch_that_starts_mid_window():
    """Agent 0 is mid-change when the batch starts: the end of that change (frame 0) closes a decision
    taken in the previous batch and is skipped; it decides at frame 1. Agent 1 decides at frame 0
    and is not due again within the batch: no complete decision, an empty sequence, for n-step too."""
    recipe = load_recipe()
    batch = agent_steps(
        due=[[0, 1], [1, 0], [1, 0]], next_due=[[1, 0], [1, 0], [1, 0]], done=[False] * 3,
        reward=[[-5, 0], [-1, 0], [-2, 0]], steps=[[1, 1], [1, 1], [1, 1]],
    )  # fmt: skip
    first, second = recipe.decision_transitions(batch)
    assert first[GROUP, "observation"][:, 0, 0].tolist() == [1.0, 2.0]
    assert first["next", GROUP, "reward"].flatten().tolist() == [-1.0, -2.0]
    assert second.batch_size == (0,) and second[GROUP].batch_size == (0, 1)
    stored = torch.cat([recipe.n_step_returns(t, 3, 0.5) for t in (first, second)])
    assert stored["next", GROUP, "reward"].flatten().tolist() == [-1.0 + 0.5 * -2.0, -2.0]


def test_decision_transitions_of_one_agent_are_its_steps():
    recipe = load_recipe()
    batch = agent_steps(
        due=[[1]] * 4, next_due=[[1], [1], [0], [1]], done=[False, False, True, False],
        reward=[[-1], [-2], [-3], [-4]], steps=[[1], [5], [1], [1]],
    )  # fmt: skip
    (only,) = recipe.decision_transitions(batch)
    assert (only == batch.exclude((GROUP, "due"), ("next", GROUP, "due"))).all()


def test_gradient_matches_backward_step_by_step_eager_and_compiled():
    recipe = load_recipe()
    config = recipe.make_config("paper", target_update=3)  # a target update inside the run
    g = torch.Generator().manual_seed(0)
    n = 96
    data = TensorDict(
        {GROUP: {"observation": torch.rand(n, 1, 11, generator=g) * 20,
                 "action": torch.randint(0, 2, (n, 1), generator=g),
                 "action_mask": torch.ones(n, 1, 2, dtype=torch.bool)},
         "next": {GROUP: {"observation": torch.rand(n, 1, 11, generator=g) * 20,
                          "action_mask": torch.ones(n, 1, 2, dtype=torch.bool),
                          "reward": -torch.rand(n, 1, 1, generator=g) * 10,
                          "done": torch.zeros(n, 1, 1, dtype=torch.bool),
                          "terminated": torch.zeros(n, 1, 1, dtype=torch.bool),
                          "steps_to_next_obs": torch.ones(n, 1, 1)}}},
        batch_size=[n],
    )  # fmt: skip

    def backward(loss):  # the textbook path the recipe's gradient must reproduce
        def gradient(minibatch):
            value = loss(minibatch)["loss"]
            value.backward()
            return value.detach()

        return gradient

    runs = []
    for make in (backward, lambda loss: recipe.make_gradient(loss, compile=False),
                 lambda loss: recipe.make_gradient(loss, compile=True)):  # fmt: skip
        torch.manual_seed(1)
        loss, target = recipe.make_loss(signal_marl.dqn.build_policy(11, (32, 16), None), config)
        optimiser = torch.optim.Adam(loss.parameters(), lr=1e-2)
        gradient = make(loss)
        values, grads = [], []
        for minibatch in data.split(16):  # six steps: weights and target weights change in between
            optimiser.zero_grad()
            values.append(float(gradient(minibatch)))
            grads.append([p.grad.clone() for p in loss.parameters() if p.requires_grad])
            optimiser.step()
            target.step()
        runs.append((values, grads, [p.detach().clone() for p in loss.parameters()]))
    reference = runs[0]
    assert len(set(reference[0])) == len(reference[0])  # the loss really moved
    for values, grads, params in runs[1:]:
        assert values == pytest.approx(reference[0], rel=1e-4)
        for step, ref_step in zip(grads, reference[1], strict=True):
            for a, b in zip(step, ref_step, strict=True):
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
        for a, b in zip(params, reference[2], strict=True):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    # like backward(), the gradient accumulates into .grad until zero_grad()
    loss, _ = recipe.make_loss(signal_marl.dqn.build_policy(11, (32, 16), None), config)
    gradient = recipe.make_gradient(loss, compile=False)
    first = data[:16]
    gradient(first)
    once = [p.grad.clone() for p in loss.parameters() if p.requires_grad]
    gradient(first)
    for a, b in zip([p.grad for p in loss.parameters() if p.requires_grad], once, strict=True):
        torch.testing.assert_close(a, 2 * b)


def test_learn_takes_one_step_per_minibatch_from_one_draw():
    recipe = load_recipe()
    buffer = recipe.ReplayBuffer(storage=recipe.LazyTensorStorage(100))
    buffer.extend(TensorDict({"x": torch.arange(100.0)}, batch_size=[100]))
    calls = {"zero_grad": 0, "step": 0, "target": 0}
    seen = []

    class Counter:
        def __init__(self, name):
            self.name = name

        def __call__(self):
            calls[self.name] += 1

    optimiser = type("Optimiser", (), {"zero_grad": Counter("zero_grad"), "step": Counter("step")})()
    target = type("Target", (), {"step": Counter("target")})()

    def gradient(minibatch):
        seen.append(minibatch["x"].clone())
        return minibatch["x"].mean()

    losses = list(recipe.learn(buffer, 5, 16, gradient, optimiser, target))
    assert len(losses) == len(seen) == 5
    assert calls == {"zero_grad": 5, "step": 5, "target": 5}
    assert all(batch.shape == (16,) for batch in seen)
    assert losses == pytest.approx([float(batch.mean()) for batch in seen])
    assert len(torch.cat(seen).unique()) > 40  # 80 draws with replacement from 100: about 55 distinct
    assert list(recipe.learn(buffer, 0, 16, gradient, optimiser, target)) == []


def test_training_curve_reads_good_validations_beside_a_collapse(tmp_path, monkeypatch):
    import matplotlib.figure

    recipe = load_recipe()
    fields = ["episode", "frames", "updates", "return", "mean_queue_veh", "mean_delay_ratio", "epsilon",
              "loss", "validation_delay_s", "wall_s"]  # fmt: skip
    validations = {25: 1800.0, 50: 15.0, 75: math.inf, 100: 14.0}  # a collapse and a failed run
    with open(tmp_path / "training.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(fields)
        for episode in range(1, 101):
            writer.writerow([episode, 100 * episode, 90 * episode, -1000.0, 3.0, 1.5, 0.1, 2.0,
                             validations.get(episode, math.nan), float(episode)])  # fmt: skip
    figures = []
    save = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(
        matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: (figures.append(fig), save(fig, *a, **k))
    )
    recipe.plot_training_curve(tmp_path / "training.csv", tmp_path / "curve.png", "test")
    ax = figures[0].axes[2]
    low, high = ax.get_ylim()
    assert low < 14.0 < 15.0 < 1.3 * 14.0 < high < 25.0  # 14 and 15 s stay apart, not squashed by 1800 s
    lines = {line.get_label(): line.get_ydata() for line in ax.get_lines()}
    assert list(lines["greedy policy"]) == pytest.approx([1.3 * 14.0, 15.0, 1.3 * 14.0, 14.0])
    assert list(lines["> 18.2 s or failed"]) == pytest.approx([1.3 * 14.0] * 2)
    assert list(lines["kept (best.pt)"]) == [14.0]


def copy_run(out: Path, folder: Path) -> Path:
    """A copy of the run in ``out`` (its checkpoint, replay buffer and log) in ``folder``."""
    folder.mkdir()
    for name in ("checkpoint.pt", "replay.pt", "training.csv"):
        (folder / name).write_bytes((out / name).read_bytes())
    return folder


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A compiled tiny run validated after each episode, checkpointed only with a new best policy and
    at its end: the recipe, its folder, the policy it returned and its saves (file name, episodes)."""
    recipe = load_recipe()
    out = tmp_path_factory.mktemp("dqn")
    saves, save = [], recipe.save_checkpoint

    def recorded(path, payload):
        saves.append((Path(path).name, payload.get("counters", {}).get("episodes")))
        save(path, payload)

    config = tiny_config(recipe, validate_every=1, checkpoint_every=10, compile=True)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(recipe, "save_checkpoint", recorded)
        checkpoint = recipe.train(config, out, progress=False)
    return recipe, out, checkpoint, saves


def test_a_tiny_run_writes_a_checkpoint_that_loads_and_evaluates(trained):
    _, out, checkpoint, _ = trained
    payload = load_checkpoint(out / "checkpoint.pt", "douglas-70th-v0")
    assert payload["counters"]["episodes"] == 2
    assert payload["counters"]["updates"] > 0
    assert (out / "training_curve.png").stat().st_size > 10_000
    log = rows(out / "training.csv")
    assert [int(r["episode"]) for r in log] == [1, 2]
    # Validated after each episode on the real periods; the best policy is the one returned.
    delays = [float(r["validation_delay_s"]) for r in log]
    assert all(0 < d < 3600 for d in delays)
    assert checkpoint == out / "best.pt"
    best = load_checkpoint(checkpoint)
    assert best["counters"]["best_validation_delay_s"] == min(delays)
    assert best["counters"]["episodes"] == 1 + delays.index(min(delays))
    assert not (out / "validation.pt").exists()
    record = run_one(DQNController(checkpoint, "douglas-70th-v0"), "douglas-70th-v0", "0800", seed=0)
    s = record.summary
    assert s["controller"] == "dqn" and s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"]


def test_cli_run_simulates_an_hour_under_a_checkpoint(trained, capsys):
    _, _, checkpoint, _ = trained
    assert main(["run", "--controller", "dqn", "--checkpoint", str(checkpoint), "--demand", "0800"]) == 0
    printed = capsys.readouterr().out
    assert "controller=dqn" in printed and "mean delay" in printed
    assert main(["run", "--controller", "dqn", "--demand", "0800"]) == 2
    assert "controller 'dqn' needs a checkpoint" in capsys.readouterr().err


def test_the_dqn_controller_takes_max_out_from_its_checkpoint(trained, tmp_path):
    _, _, checkpoint, _ = trained
    payload = load_checkpoint(checkpoint)
    assert DQNController(checkpoint).max_out is True  # the default preset's
    payload["config"]["max_out"] = False
    save_checkpoint(tmp_path / "no_max_out.pt", payload)
    assert DQNController(tmp_path / "no_max_out.pt").max_out is False
    del payload["config"]["max_out"]  # a checkpoint from before the setting: no max-out
    save_checkpoint(tmp_path / "older.pt", payload)
    assert DQNController(tmp_path / "older.pt").max_out is False


def test_a_planner_over_a_checkpoint_plans_with_its_policy(trained, tmp_path):
    from signal_marl.evaluation import resolve_controllers

    _, _, checkpoint, _ = trained
    [planner] = resolve_controllers("clairvoyant-time-loss-over-dqn", checkpoint, "douglas-70th-v0")
    assert isinstance(planner.base, DQNController) and planner.name == "clairvoyant-time-loss-over-dqn"
    assert (planner.observation, planner.max_out) == ("extended", True)  # the default preset's
    with pytest.raises(ConfigurationError, match="trained on 'douglas-70th-v0', not 'arterial-3-v0'"):
        resolve_controllers("clairvoyant-over-dqn", checkpoint, "arterial-3-v0")
    payload = load_checkpoint(checkpoint)
    payload["config"]["decision_s"] = None  # the paper preset's 3 s steps
    save_checkpoint(tmp_path / "paper.pt", payload)
    with pytest.raises(ConfigurationError, match="must decide every second"):
        resolve_controllers("clairvoyant-over-dqn", tmp_path / "paper.pt")


def test_a_tiny_run_trains_the_shared_policy_of_a_corridor(tmp_path):
    recipe = load_recipe()
    config = tiny_config(recipe, scenario="arterial-3-v0", episodes=1, replay_start=300)
    checkpoint = recipe.train(config, tmp_path, progress=False)
    payload = load_checkpoint(checkpoint, "arterial-3-v0")
    assert payload["agents"] == ["J1", "J2", "J3"] and payload["counters"]["updates"] > 0
    record = run_one(DQNController(checkpoint, "arterial-3-v0"), "arterial-3-v0", "0800", seed=0)
    s = record.summary
    assert s["vehicles"] == s["arrived"] + s["in_network"] + s["not_inserted"] and s["arrived"] > 0


def test_with_collector_workers_the_validation_runs_in_the_learner(monkeypatch, tmp_path):
    recipe = load_recipe()
    evaluate, validations = signal_marl.evaluate, []

    def spied(*args, **kwargs):
        validations.append((kwargs["workers"], kwargs["periods"], kwargs["seeds"]))
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(signal_marl, "evaluate", spied)
    config = tiny_config(recipe, episodes=1, collector_workers=1, validate_every=1, validation_seeds=[20001])
    checkpoint = recipe.train(config, tmp_path, progress=False)
    # the learner's process runs no simulation of its own, so the validation can use it; on the
    # configuration's periods and seeds
    assert validations == [(0, ("morning",), (20001,))] and checkpoint == tmp_path / "best.pt"
    logged = float(rows(tmp_path / "training.csv")[0]["validation_delay_s"])
    again = evaluate("dqn", "douglas-70th-v0", periods="morning", seeds="20001", workers=0, progress=False,
                     checkpoint=checkpoint)  # fmt: skip
    (run,) = again.summary  # one run: the morning's two hours
    assert logged == run["mean_delay_s"]


def test_the_same_seed_gives_the_same_losses(trained, tmp_path):
    recipe, out, checkpoint, _ = trained
    state = torch.get_rng_state()
    DQNController(checkpoint)  # as a validation loads it: the learner's random numbers are untouched
    assert torch.equal(torch.get_rng_state(), state)
    # so the fixture's run, validated after every episode, learns as one that never validates
    recipe.train(tiny_config(recipe, compile=True), tmp_path, progress=False)
    first, again = rows(out / "training.csv"), rows(tmp_path / "training.csv")
    assert [r["loss"] for r in first] == [r["loss"] for r in again]
    assert [r["return"] for r in first] == [r["return"] for r in again]
    other = tmp_path / "other"
    recipe.train(tiny_config(recipe, seed=1, compile=True), other, progress=False)
    assert [r["return"] for r in rows(other / "training.csv")] != [r["return"] for r in first]


def test_a_folder_that_holds_a_run_is_refused_without_resume(trained, capsys):
    recipe, out, _, _ = trained
    before = {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()}
    with pytest.raises(SystemExit) as exit_info:
        recipe.main(["--out", str(out), "--episodes", "1"])
    assert exit_info.value.code == 2 and "holds a training run already" in capsys.readouterr().err
    assert {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()} == before


@pytest.mark.parametrize(
    ("setting", "message"),
    [("lrate=0.1", "unknown setting 'lrate'"), ("gama=0.9", "Did you mean 'gamma'?"),
     ("reward", "KEY=VALUE"), ("gamma=2", "gamma must lie in"),
     ("double_dqn=False", "double_dqn must be true or false, got 'False'"),
     ("gamma=abc", "gamma must be float, got 'abc'"),
     ("hidden=32", "hidden must be tuple[int, ...] (a JSON list)"),
     ("lr=0", "lr must be > 0"), ("reward_scale=-1", "reward_scale must be > 0"),
     ("buffer_size=10000", "replay_start (15000) must lie in [0, buffer_size (10000)]"),
     ("loss_function=huber", "loss_function must be one of ('l1', 'l2', 'smooth_l1')"),
     ("demand=morning", "demand must be a training sampler"), ("eps_end=2", "need 0 <= eps_end <= eps_start"),
     ("seed=1", "seed has its own flag: use --seed 1"), ("preset=paper", "use --preset paper"),
     ("reward=speed", "unknown reward 'speed'"), ("observation=camera", "observation must be one of"),
     ("train_range_veh_h=[900,100]", "train_range_veh_h must satisfy 0 <= low <= high"),
     ("validation_periods=[\"dawn\"]", "validation_periods: unknown period 'dawn' for douglas-70th-v0"),
     ("validation_periods=[]", "validation_periods: no period to evaluate"),
     ("validation_periods=morning", "validation_periods must be tuple[str, ...] (a JSON list)"),
     ("validation_seeds=[]", "validation_seeds must name one or more seeds, got []"),
     ("validation_seeds=[20000,-1]", "validation_seeds: seeds must be whole numbers >= 0, got -1"),
     ("validation_seeds=[3,20000]", "validation_seeds [3] lie among the run's training seeds 0-1001 (seed 0, "
      "500 episodes, 2 collector workers): choose validation seeds outside them")],
)  # fmt: skip
def test_the_recipe_refuses_a_bad_setting_in_plain_words(setting, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        load_recipe().main(["--out", str(tmp_path / "run"), "--set", setting])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_an_unknown_scenario_or_too_long_a_run_is_refused_in_plain_words(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        load_recipe().main(["--out", str(tmp_path / "run"), "--scenario", "douglas-70th-v9"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "no scenario 'douglas-70th-v9' is registered" in err
    # 10,000 episodes of seed 0 on two workers reach demand seed 20000, the validation's
    assert main(["reproduce", "--out", str(tmp_path / "rep"), "--episodes", "10000"]) == 2
    assert "validation_seeds [20000] lie among the run's training seeds 0-20001" in capsys.readouterr().err
    assert not (tmp_path / "run").exists() and not (tmp_path / "rep").exists()


def test_a_resume_whose_workers_ran_ahead_into_the_validation_seeds_is_refused(trained, tmp_path):
    recipe, out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    state = load_checkpoint(copy / "checkpoint.pt")
    state["config"] = {**state["config"], "validation_seeds": [10]}  # beyond what 4 episodes reach afresh
    state["counters"] = {**state["counters"], "next_episode": 8}  # but its worker had reached index 8
    save_checkpoint(copy / "checkpoint.pt", state)
    longer = dataclasses.replace(recipe.checkpoint_config(copy / "checkpoint.pt"), episodes=4)
    assert recipe.validation_overlap(longer) == ""  # indices 0-4 from the start
    with pytest.raises(ConfigurationError, match=r"validation_seeds \[10\] lie among .* seeds 0-10 "):
        recipe.train(recipe.make_config("default", episodes=4), copy, resume=True, progress=False)
    assert load_checkpoint(copy / "checkpoint.pt")["counters"] == state["counters"]  # untouched


def test_a_resume_refuses_settings_other_than_the_runs_own(trained, tmp_path, capsys):
    recipe, out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    before = {path.name: path.read_bytes() for path in copy.iterdir()}
    for flags, named in [
        (["--set", "lr=0.0005"], "lr=0.001 (given 0.0005)"),
        (["--preset", "paper"], "preset='default' (given 'paper')"),
        (["--seed", "1"], "seed=0 (given 1)"), (["--set", "hidden=[8]"], "hidden=(32, 16) (given [8])"),
    ]:  # fmt: skip
        with pytest.raises(SystemExit) as exit_info:
            recipe.main(["--out", str(copy), "--resume", *flags])
        error = capsys.readouterr().err
        assert (
            exit_info.value.code == 2 and named in error and "a resumed run keeps its configuration" in error
        )
    assert {path.name: path.read_bytes() for path in copy.iterdir()} == before
    # the run's own settings, spelled out, are no conflict (the run has its 2 episodes: kept as it is)
    assert recipe.main(["--out", str(copy), "--resume", "--seed", "0", "--set", "hidden=[32,16]"]) == 0
    from signal_marl.report import reproduce

    (tmp_path / "rep").mkdir()
    copy.rename(tmp_path / "rep" / "training")
    with pytest.raises(ConfigurationError, match="preset='default' \\(given 'paper'\\)"):
        reproduce(tmp_path / "rep", preset="paper", seeds="10000", progress=False, resume=True)


def test_a_bare_word_setting_is_a_string():
    assert load_recipe().parse_settings(["reward=time-loss", "hidden=[64,64]"]) == {
        "reward": "time-loss", "hidden": [64, 64],
    }  # fmt: skip


def test_resume_continues_with_identical_counters_and_weights(trained, tmp_path, monkeypatch):
    recipe, out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    before = load_checkpoint(copy / "checkpoint.pt")
    # the batch that ended episode 2 may have begun episode index 2: it counts as reached
    assert before["counters"]["next_episode"] in (2, 3)
    first_episodes = []
    factory = recipe.env_factory
    monkeypatch.setattr(
        recipe,
        "env_factory",
        lambda config, first=0, *rest: (first_episodes.append(first), factory(config, first, *rest))[1],
    )
    assert recipe.main(["--out", str(copy), "--resume"]) == 0  # its own 2 episodes, not the preset's 500
    same = load_checkpoint(copy / "checkpoint.pt")
    assert same["counters"] == before["counters"]
    for key, value in before["policy"].items():
        assert torch.equal(value, same["policy"][key]), key
    assert recipe.main(["--out", str(copy), "--resume", "--set", "episodes=3"]) == 0
    after = load_checkpoint(copy / "checkpoint.pt")
    assert after["counters"]["episodes"] == 3
    # the probe, then the collector from the first episode no batch had reached: no demand twice
    assert first_episodes == [0, before["counters"]["next_episode"]]
    assert after["counters"]["next_episode"] > before["counters"]["next_episode"]
    assert after["counters"]["frames"] > before["counters"]["frames"]
    log = rows(copy / "training.csv")
    assert [int(r["episode"]) for r in log] == [1, 2, 3]
    # the replay buffer came back with the checkpoint, so learning went on at once (one update per
    # 3 frames) rather than after refilling replay_start (200) frames
    frames, updates = (int(log[2][key]) - int(log[1][key]) for key in ("frames", "updates"))
    assert abs(updates - frames / 3) <= 1
    # the optimiser went on from its saved state: Adam's step count is the whole run's
    steps = [float(state["optimiser"]["state"][0]["step"]) for state in (before, after)]
    assert steps == [before["counters"]["updates"], after["counters"]["updates"]] and steps[1] > steps[0]


def test_a_resume_after_a_hard_kill_redoes_the_episodes_its_checkpoint_lacks(trained, tmp_path, monkeypatch):
    recipe, out, _, _ = trained
    copy = copy_run(out, tmp_path / "run")
    writers, steps = [], set()  # TensorBoard, installed or not: a stand-in records its use

    class SummaryWriter:
        def __init__(self, log_dir, purge_step=None):
            writers.append((log_dir, purge_step))

        def add_scalar(self, tag, value, step):
            steps.add(step)

        def close(self):
            writers.append("closed")

    monkeypatch.setitem(
        sys.modules, "torch.utils.tensorboard", types.SimpleNamespace(SummaryWriter=SummaryWriter)
    )
    logged = (copy / "training.csv").read_text()
    with open(copy / "training.csv", "a") as handle:  # killed after logging episodes 3 and 4, unsaved
        handle.write("3,9999,1,-1,1,1,0.1,1,,1\n4,9999,1,-1,1,1,0.1,1,,1\n")
    assert recipe.main(["--out", str(copy), "--resume", "--set", "episodes=3"]) == 0
    log = rows(copy / "training.csv")
    assert [int(r["episode"]) for r in log] == [1, 2, 3] and log[2]["frames"] != "9999"
    assert (copy / "training.csv").read_text().startswith(logged)
    assert recipe.load_checkpoint(copy / "checkpoint.pt")["counters"]["episodes"] == 3
    # its logs of episode 3 on are purged, at the steps it logs them at: the episodes' numbers
    assert writers == [(str(copy / "tensorboard"), 3), "closed"] and steps == {3}
    recipe._tensorboard(tmp_path / "fresh", None)  # a run from the start purges nothing
    assert writers[-1] == (str(tmp_path / "fresh" / "tensorboard"), None)


def test_a_new_best_policy_is_saved_with_a_checkpoint(trained):
    _, out, _, saves = trained  # validated at episodes 1 and 2, periodic checkpoints every 10 episodes
    assert load_checkpoint(out / "checkpoint.pt")["config"]["checkpoint_every"] > 2  # so none between
    bests = [episodes for name, episodes in saves if name == "best.pt"]
    assert bests and bests[0] == 1  # the first validation is a new best
    for episode in bests:  # each followed by the run's checkpoint of that episode, before the next one
        after = saves[saves.index(("best.pt", episode)) + 1 :]
        assert next(e for name, e in after if name == "checkpoint.pt") == episode


def test_a_resume_takes_the_runs_own_scenario_and_settings(trained, tmp_path, monkeypatch):
    recipe, out, _, _ = trained
    state = load_checkpoint(out / "checkpoint.pt")
    state["scenario"] = "arterial-3-v0"  # a corridor run, resumed without naming its scenario
    state["config"] = {**state["config"], "scenario": "arterial-3-v0", "buffer_size": 1000}
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", state)
    seen = []
    monkeypatch.setattr(
        recipe, "train", lambda config, out, resume: seen.append(config) or out / "checkpoint.pt"
    )
    assert (
        recipe.main(["--out", str(tmp_path / "run"), "--resume", "--set", "episodes=4", "buffer_size=1000"])
        == 0
    )
    (config,) = seen
    stored = recipe.checkpoint_config(tmp_path / "run" / "checkpoint.pt")
    assert config == dataclasses.replace(stored, episodes=4) and config.scenario == "arterial-3-v0"
    assert (config.replay_start, config.buffer_size) == (200, 1000)  # the run's, not the preset's 15,000
    # reproduce --resume too: the run's scenario unless another is named, which is refused
    from signal_marl import report

    rep = tmp_path / "rep"
    (rep / "training").mkdir(parents=True)
    (rep / "training" / "checkpoint.pt").write_bytes((tmp_path / "run" / "checkpoint.pt").read_bytes())

    class Trained(Exception):
        pass

    def train(config, out, resume, progress):
        seen.append(config)
        raise Trained

    monkeypatch.setattr(recipe, "train", train)
    monkeypatch.setattr(report, "load_recipe", lambda: recipe)
    with pytest.raises(Trained):
        report.reproduce(rep, seeds="10000", progress=False, resume=True)
    assert seen[-1].scenario == "arterial-3-v0" and seen[-1].episodes == stored.episodes
    with pytest.raises(ConfigurationError, match="scenario='arterial-3-v0' \\(given 'douglas-70th-v0'\\)"):
        report.reproduce(rep, scenario="douglas-70th-v0", seeds="10000", progress=False, resume=True)
    assert len(seen) == 2


def test_a_resume_without_its_replay_buffer_says_it_starts_empty(trained, tmp_path, capsys):
    recipe, out, _, _ = trained
    frames = load_checkpoint(out / "checkpoint.pt")["counters"]["frames"]
    saved = load_checkpoint(out / "replay.pt", holds="buffer")
    assert saved["frames"] == frames
    buffer = recipe.ReplayBuffer(storage=recipe.LazyTensorStorage(100_000))
    recipe._restore_replay(buffer, out / "replay.pt", "douglas-70th-v0", frames)
    assert 0 < len(buffer) == saved["buffer"]["_storage"]["_len"] and capsys.readouterr().err == ""
    for path, checkpoint_frames, reason in [
        (tmp_path / "replay.pt", frames, "does not exist"),
        (out / "replay.pt", frames + 64, f"buffer of frame {frames}, not the checkpoint's {frames + 64}"),
    ]:  # fmt: skip
        empty = recipe.ReplayBuffer(storage=recipe.LazyTensorStorage(100_000))
        recipe._restore_replay(empty, path, "douglas-70th-v0", checkpoint_frames)
        err = capsys.readouterr().err
        assert len(empty) == 0 and "resuming with an empty replay buffer" in err and reason in err


def test_a_stop_during_validation_leaves_the_episode_to_the_resumed_run(monkeypatch, tmp_path):
    recipe = load_recipe()
    config = tiny_config(recipe, episodes=1, validate_every=1)

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C in the middle of the first validation

    with monkeypatch.context() as patch:
        patch.setattr(signal_marl, "evaluate", stopped)
        with pytest.raises(KeyboardInterrupt):
            recipe.train(config, tmp_path, progress=False)
    stopped_at = load_checkpoint(tmp_path / "checkpoint.pt")["counters"]
    assert stopped_at["episodes"] == 0 and stopped_at["frames"] > 0
    assert rows(tmp_path / "training.csv") == [] and not (tmp_path / "validation.pt").exists()
    recipe.train(config, tmp_path, resume=True, progress=False)
    (log,) = rows(tmp_path / "training.csv")
    assert int(log["episode"]) == 1 and 0 < float(log["validation_delay_s"]) < 3600


def test_a_checkpoint_has_the_permissions_of_any_new_file(tmp_path):
    before = os.umask(0o022)
    try:
        save_checkpoint(tmp_path / "checkpoint.pt", {"counters": {}})
    finally:
        os.umask(before)
    assert stat.S_IMODE((tmp_path / "checkpoint.pt").stat().st_mode) == 0o644  # not mkstemp's 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


def test_bad_checkpoints_are_refused(trained, tmp_path):
    _, _, checkpoint, _ = trained
    with pytest.raises(ConfigurationError, match="was trained on 'douglas-70th-v0', not 'arterial-3-v0'"):
        DQNController(checkpoint, "arterial-3-v0")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(checkpoint.read_bytes()[:200])
    with pytest.raises(ConfigurationError, match="is not readable"):
        DQNController(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": 1}, foreign)
    with pytest.raises(ConfigurationError, match="not a signal_marl DQN checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(ConfigurationError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    out = checkpoint.parent  # the run's folder and its replay buffer, beside its policies
    with pytest.raises(ConfigurationError, match=r"is a folder: give a file in it, such as .*best\.pt"):
        DQNController(out)
    with pytest.raises(ConfigurationError, match="holds a replay buffer, not a trained policy"):
        DQNController(out / "replay.pt")
    assert main(["run", "--controller", "dqn", "--checkpoint", str(out / "replay.pt")]) == 2
    with pytest.raises(ConfigurationError, match="holds a training's checkpoint, not a replay buffer"):
        load_checkpoint(out / "checkpoint.pt", holds="buffer")


def test_a_dead_collector_worker_is_named_before_the_weight_sync_waits_for_it():
    recipe = load_recipe()
    alive, dead = (
        types.SimpleNamespace(is_alive=lambda: True, exitcode=None),
        types.SimpleNamespace(is_alive=lambda: False, exitcode=-9),
    )
    recipe.check_collector_workers(types.SimpleNamespace(procs=[alive, alive]))  # all running: no error
    with pytest.raises(signal_marl.SimulationError, match=r"collector's worker 1 \(exit code -9\) died"):
        recipe.check_collector_workers(types.SimpleNamespace(procs=[alive, dead]))
    ended = types.SimpleNamespace(is_alive=lambda: False, exitcode=0)  # after the other's death
    with pytest.raises(signal_marl.SimulationError, match=r"collector's worker 0 \(exit code -9\) died"):
        recipe.check_collector_workers(types.SimpleNamespace(procs=[dead, ended]))


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads child processes from /proc")
@pytest.mark.parametrize("learning_s", [0, 5], ids=["starting", "learning"])
def test_a_training_whose_collector_worker_dies_ends_with_an_error_instead_of_waiting_for_it(
    learning_s, tmp_path, request
):
    # killed as the workers begin (before the first weight sync, whose shutdown, left to the
    # interpreter's exit, hung there), or once the learner learns: from the first batches on, four
    # gradient steps a frame, so that it spends most of its time between a batch and the weight sync
    # after it, which waited for a dead worker for good with TorchRL 0.15's default scheme
    out = tmp_path / "run"
    command = [sys.executable, str(load_recipe().__file__), "--out", str(out), "--set", "compile=false",
               "replay_start=256", "updates_per_frame=4"]  # fmt: skip
    # the system's temporary folder, for the run: a short path, since the workers' sockets go in it too
    scratch = Path(tempfile.mkdtemp(prefix="sm-"))
    request.addfinalizer(lambda: shutil.rmtree(scratch, ignore_errors=True))
    environment = {**os.environ, "TMPDIR": str(scratch)}
    with open(tmp_path / "stderr.txt", "w") as stderr:
        parent = subprocess.Popen(command, stderr=stderr, stdout=subprocess.DEVNULL, env=environment)
        try:
            deadline = time.monotonic() + 180
            while len(list(scratch.glob("**/signal_marl-routes-*"))) < 2:  # both workers' episodes began
                assert time.monotonic() < deadline, "the collector's workers never began an episode"
                time.sleep(0.2)
            time.sleep(learning_s)  # 5 s: their first 256 frames are in, the learner learns
            workers = [pid for pid in children(parent.pid)
                       if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()]  # fmt: skip
            os.kill(workers[0], signal.SIGKILL)  # as the out-of-memory killer would
            code = parent.wait(timeout=90)  # a death in the weight sync itself: TorchRL's 60 s timeout
        finally:
            parent.kill()
    assert code != 0
    # ours (before a weight sync), or TorchRL's own (a worker found dead while waiting for a batch, or
    # while the collector was being built)
    said = (tmp_path / "stderr.txt").read_text()
    assert re.search(r"worker \d \(exit code -9\)|Worker \d failed to initialize", said), said[-2000:]
    left = sorted(path.name for path in scratch.iterdir() if path.name.startswith("signal_marl-"))
    assert not left, f"the killed worker's temporary files were left behind: {left}"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads child processes from /proc")
@pytest.mark.parametrize("entry", ["signal-marl reproduce", "recipes/dqn.py"])
def test_sigterm_saves_the_training_checkpoint_and_ends_the_collector_workers(entry, tmp_path):
    out = tmp_path / "rep"
    if entry == "recipes/dqn.py":
        recipe = str(load_recipe().__file__)
        command, training = [sys.executable, recipe, "--out", str(out), "--set", "checkpoint_every=1"], out
    else:
        command = [sys.executable, "-m", "signal_marl.cli", "reproduce", "--out", str(out), "--quiet"]
        training = out / "training"
    with open(tmp_path / "stderr.txt", "w") as stderr:
        parent = subprocess.Popen(command, stderr=stderr, stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 180
        while not (training / "checkpoint.pt").exists():  # the first periodic one
            assert time.monotonic() < deadline, "the training never wrote its first checkpoint"
            time.sleep(0.2)
        first = load_checkpoint(training / "checkpoint.pt")["counters"]
        (training / "checkpoint.pt").unlink()  # so the one found after the stop is the stop's
        workers = children(parent.pid)  # the collector's two workers (and the resource tracker)
        assert len(workers) >= 2
        parent.send_signal(signal.SIGTERM)
        code = parent.wait(timeout=60)
    assert code == 128 + signal.SIGTERM
    assert "checkpoint saved to" in (tmp_path / "stderr.txt").read_text()
    # the stop saves what has been collected so far (no new batch may have come in meanwhile)
    assert load_checkpoint(training / "checkpoint.pt")["counters"]["frames"] >= first["frames"]
    deadline = time.monotonic() + 10
    while any(map(running, workers)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(map(running, workers)), "a collector worker outlived the training"


def test_a_phase_choice_policy_trains_on_the_turns_scenario_and_chooses_phases(tmp_path):
    recipe = load_recipe()
    config = tiny_config(recipe, episodes=1, scenario="douglas-70th-turns-v0", action="phase",
                         validation_periods=("morning",), compile=False)  # fmt: skip
    checkpoint = recipe.train(config, tmp_path, progress=False)
    payload = load_checkpoint(checkpoint, "douglas-70th-turns-v0")
    assert payload["num_actions"] == 8 and payload["num_phases"] == 8
    controller = DQNController(checkpoint, "douglas-70th-turns-v0")
    assert controller.action == "phase"
    env = signal_marl.parallel_env("douglas-70th-turns-v0", demand="0700", action="phase", duration_s=300,
                                   observation=controller.observation, timings=signal_marl.Timings(
                                       decision_s=1, max_out=True))  # fmt: skip
    try:
        observations, infos = env.reset(seed=0)
        controller.reset(controller_context(env))
        chosen = set()
        while env.agents:
            actions = controller.act(observations, infos)
            assert infos["C"]["action_mask"][actions["C"]], "a masked phase was chosen"
            if not infos["C"]["due"]:
                assert actions["C"] == int(infos["C"]["phase"])  # not due: keep
            chosen.add(actions["C"])
            observations, _, _, _, infos = env.step(actions)
    finally:
        env.close()
    assert chosen <= set(range(8))
    with pytest.raises(ValueError, match="mirror symmetry holds for keep / change"):
        recipe.make_config("default", action="phase", mirror=True)


class _Malicious:
    """A pickle that, loaded unsafely, leaves a file behind (as ``os.system`` could do anything)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_checkpoint_that_would_run_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    hostile = tmp_path / "hostile.pt"
    torch.save({"format": "signal_marl-dqn", "payload": _Malicious(marker)}, hostile)
    with pytest.raises(ConfigurationError, match="is not readable"):
        load_checkpoint(hostile)
    with pytest.raises(ConfigurationError, match="is not readable"):
        DQNController(hostile)
    assert not marker.exists()


def test_a_corrupted_checkpoint_names_the_way_out(tmp_path):
    recipe = load_recipe()
    (tmp_path / "checkpoint.pt").write_bytes(b"\x80\x02 truncated")
    torch.save({"weights": 1}, tmp_path / "best.pt")
    for attempt in (lambda: recipe.check_resume(tmp_path, {}), lambda: recipe.refuse_existing_run(tmp_path)):
        with pytest.raises(ConfigurationError) as info:
            attempt()
        message = str(info.value)
        assert "is not readable" in message and "cannot be resumed from it" in message
        assert f"evaluate it with --checkpoint {tmp_path / 'best.pt'}" in message
        assert "Start over in another folder" in message and "continue it with --resume" not in message
