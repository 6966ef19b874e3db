"""The loss's TD targets by hand (simulated-time discount, Double DQN), the gradient step against
``backward()``, eager and compiled, and the learning step's minibatches."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from signal_marl import training
from signal_marl.torchrl_env import GROUP
from signal_marl.training import transitions


def keep_and_change_sample(config, obs, action, next_obs) -> TensorDict:
    """Two one-agent transitions for the loss: a 3 s keep with reward -1 and a 15 s change with
    reward -5, neither ending the episode, discounted as ``config`` says."""
    duration = torch.tensor([[[3.0]], [[15.0]]])
    return TensorDict(
        {GROUP: {"observation": obs, "action": action, "action_mask": torch.ones(2, 1, 2, dtype=torch.bool)},
         "next": {GROUP: {"observation": next_obs, "action_mask": torch.ones(2, 1, 2, dtype=torch.bool),
                          "reward": torch.tensor([[[-1.0]], [[-5.0]]]),
                          "done": torch.zeros(2, 1, 1, dtype=torch.bool),
                          "terminated": torch.zeros(2, 1, 1, dtype=torch.bool),
                          "steps_to_next_obs": transitions.discount_steps(duration, config)}}},
        batch_size=[2],
    )  # fmt: skip


@pytest.mark.parametrize("time_discount", [False, True])
def test_td_target_discounts_by_simulated_time(time_discount):
    config = training.make_config("default", time_discount=time_discount, gamma=0.9)
    policy = training.build_policy(3, (4,), None)
    loss, _ = training.make_loss(policy, config)
    obs, next_obs = torch.tensor([[[1.0, 0.0, 2.0]]] * 2), torch.tensor([[[0.5, 1.0, 0.0]]] * 2)
    sample = keep_and_change_sample(config, obs, torch.zeros(2, 1, dtype=torch.long), next_obs)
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
    config = training.make_config("default", gamma=0.9, loss_function="l2")
    assert config.double_dqn and config.time_discount  # the default preset's
    torch.manual_seed(1)
    policy = training.build_policy(3, (4,), None)
    loss, _ = training.make_loss(policy, config)
    obs = torch.tensor([[[1.0, 0.0, 2.0]], [[0.2, 1.0, 0.3]]])
    next_obs = torch.tensor([[[0.5, 1.0, 0.0]], [[1.0, 0.5, 2.0]]])
    sample = keep_and_change_sample(config, obs, torch.tensor([[0], [1]]), next_obs)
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


def test_gradient_matches_backward_step_by_step_eager_and_compiled():
    config = training.make_config("paper", target_update=3)  # a target update inside the run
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

    def backward(loss):  # the textbook path make_gradient must reproduce
        def gradient(minibatch):
            value = loss(minibatch)["loss"]
            value.backward()
            return value.detach()

        return gradient

    runs = []
    for make in (backward, lambda loss: training.make_gradient(loss, compile=False),
                 lambda loss: training.make_gradient(loss, compile=True)):  # fmt: skip
        torch.manual_seed(1)
        loss, target = training.make_loss(training.build_policy(11, (32, 16), None), config)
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
    loss, _ = training.make_loss(training.build_policy(11, (32, 16), None), config)
    gradient = training.make_gradient(loss, compile=False)
    first = data[:16]
    gradient(first)
    once = [p.grad.clone() for p in loss.parameters() if p.requires_grad]
    gradient(first)
    for a, b in zip([p.grad for p in loss.parameters() if p.requires_grad], once, strict=True):
        torch.testing.assert_close(a, 2 * b)


def test_learn_takes_one_step_per_minibatch_from_one_draw():
    buffer = ReplayBuffer(storage=LazyTensorStorage(100))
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

    losses = list(training.learn(buffer, 5, 16, gradient, optimiser, target))
    assert len(losses) == len(seen) == 5
    assert calls == {"zero_grad": 5, "step": 5, "target": 5}
    assert all(batch.shape == (16,) for batch in seen)
    assert losses == pytest.approx([float(batch.mean()) for batch in seen])
    assert len(torch.cat(seen).unique()) > 40  # 80 draws with replacement from 100: about 55 distinct
    assert list(training.learn(buffer, 0, 16, gradient, optimiser, target)) == []
