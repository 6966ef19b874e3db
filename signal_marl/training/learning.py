"""The learning side of a run: the DQN loss and its gradient step, and `Learner`, which holds
what a checkpoint saves (policy, exploration, replay buffer, loss, optimiser, counters) and turns
each collected batch into replay transitions and gradient steps."""

from __future__ import annotations

import contextlib
import math
import shutil
import sys
from collections.abc import Callable, Iterator
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import ReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate

from signal_marl.torchrl_env import GROUP
from signal_marl.training.config import DQNConfig
from signal_marl.training.seeds import next_episode
from signal_marl.training.transitions import DecisionAssembler

Gradient = Callable[[TensorDictBase], torch.Tensor]
"""``gradient(sample)``: accumulate the loss's gradient on ``sample`` into ``.grad``; return the loss."""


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


def has_compiler() -> bool:
    """Whether torch.compile's CPU backend finds a C++ compiler (it needs one); warn if not."""
    if any(shutil.which(name) for name in ("c++", "g++", "clang++")):
        return True
    print("no C++ compiler found: updates run uncompiled (slower); install g++ or set --compile False",
          file=sys.stderr)  # fmt: skip
    return False


def make_gradient(loss: DQNLoss, compile: bool = True) -> Gradient:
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


def learn(
    buffer: ReplayBuffer,
    updates: int,
    batch_size: int,
    gradient: Gradient,
    optimiser: Any,
    target_updater: Any,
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


def new_counters() -> dict[str, Any]:
    """A run's counters at its start (``next_episode``: the first episode index no collected batch
    has reached, where a resumed run's collector starts)."""
    return {"frames": 0, "episodes": 0, "next_episode": 0, "updates": 0, "best_validation_delay_s": math.inf}


class Learner:
    """The parts of a run that learn, and its counters: what a checkpoint holds.

    Each collected batch goes to `observe` (its decisions into the replay buffer, exploration
    annealed), then `learn` takes the gradient steps due (``updates_per_frame`` per frame once
    the buffer holds ``replay_start`` transitions)."""

    def __init__(
        self,
        config: DQNConfig,
        policy: TensorDictSequential,
        exploration: EGreedyModule,
        buffer: ReplayBuffer,
        loss: DQNLoss,
        target_updater: HardUpdate,
        optimiser: torch.optim.Optimizer,
        gradient: Gradient,
    ) -> None:
        self.config, self.policy, self.exploration, self.buffer = config, policy, exploration, buffer
        self.loss, self.target_updater, self.optimiser, self.gradient = (
            loss,
            target_updater,
            optimiser,
            gradient,
        )
        self.counters = new_counters()
        self.losses: list[float] = []
        """The loss of every gradient step since the last episode was logged."""
        self._transitions = DecisionAssembler(config)
        self._updates_due = 0.0

    def observe(self, batch: TensorDictBase) -> TensorDictBase:
        """Count a collected batch and put its decisions into the replay buffer; return it flat."""
        batch = batch.reshape(-1)
        # before the buffer takes its frames: a checkpoint saved between the two never has the frames
        # of an episode it counts as not reached
        self.counters["next_episode"] = max(self.counters["next_episode"], int(batch["episode"].max()) + 1)
        self.buffer.extend(self._transitions(batch))
        self.counters["frames"] += batch.numel()
        self.exploration.step(batch.numel())
        if len(self.buffer) >= self.config.replay_start:
            self._updates_due += batch.numel() * self.config.updates_per_frame
        return batch

    def learn(self) -> int:
        """Take the gradient steps due; return how many."""
        updates, self._updates_due = int(self._updates_due), self._updates_due % 1
        steps = learn(self.buffer, updates, self.config.batch_size, self.gradient, self.optimiser,
                      self.target_updater)  # fmt: skip
        for value in steps:
            self.counters["updates"] += 1
            self.losses.append(value)
        return updates

    def state_dict(self) -> dict[str, Any]:
        """The learning state a checkpoint holds (the replay buffer goes in a file of its own)."""
        return {"policy": self.policy.state_dict(), "loss": self.loss.state_dict(),
                "optimiser": self.optimiser.state_dict(), "exploration": self.exploration.state_dict(),
                "counters": dict(self.counters)}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a checkpoint's ``state`` (as `state_dict` gives it)."""
        self.loss.load_state_dict(state["loss"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.exploration.load_state_dict(state["exploration"])
        self.counters = {**self.counters, **state["counters"]}
        self.counters["next_episode"] = next_episode(state["counters"], max(self.config.collector_workers, 1))
        # the target network's phase, as if never stopped
        self.target_updater.counter = self.counters["updates"] % self.config.target_update
