"""The paper's Q-network (one MLP shared by every agent of the group), its greedy policy and its
epsilon-greedy exploration.

The network reads ``("agents", "observation")``, scales it by fixed physical units when
``normalise`` is on (travel times / 60 s, queues / 10 veh, elapsed green / 60 s, presence / 5 veh,
vehicles in the zone / 10 veh, the advance loop's gap / 10 s, the oldest wait / 60 s, the vehicles on
each of the radar's zones / 3 veh), and outputs ``("agents", "action_value")`` (parameter sharing,
decentralised execution).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import MLP, EGreedyModule, QValueModule

from signal_marl.errors import ConfigurationError
from signal_marl.observation import block_size, observation_blocks
from signal_marl.torchrl_env import GROUP
from signal_marl.training.config import DQNConfig
from signal_marl.training.environment import EnvShape

_BLOCK_SCALE = {
    "travel_time_s": 60.0,
    "queue": 10.0,
    "phase": 1.0,
    "elapsed_green_s": 60.0,
    "presence": 5.0,
    "in_zone": 10.0,
    "since_arrival_s": 10.0,
    "oldest_wait_s": 60.0,
    "cells": 3.0,
}
"""Divisor of each observation block (see `observation_blocks`)."""


def observation_scale(num_lanes: int, num_phases: int, kind: str = "paper") -> torch.Tensor:
    """Per-entry divisor that brings every observation entry to order one (see `observation`)."""
    blocks = observation_blocks(num_phases, kind)
    scale = [[_BLOCK_SCALE[block.name]] * block_size(block, num_lanes) for block in blocks]
    return torch.tensor([entry for run in scale for entry in run])


class ScaledMLP(nn.Module):
    """``MLP(observation / scale)``; ``scale`` is a buffer, saved with the weights.

    ``dueling`` (Wang et al. 2016): the hidden layers but the last are shared, and the last one is
    doubled into two streams, one giving the state value ``V`` and one the actions' advantages ``A``;
    ``Q = V + A - mean(A)``. The value of a state, which dwarfs the difference between keeping and
    changing, is then learnt by every update, whichever action it took.

    ``symmetries`` (observation permutations, see
    `mirror_symmetries`): the Q-values are the mean over the
    observation seen through each, so states that are mirror images of each other get the same
    values, and every transition teaches the network each of its mirror images.
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int],
        scale: torch.Tensor | None,
        dueling: bool = False,
        symmetries: Sequence[Sequence[int]] | None = None,
        num_actions: int = 2,
    ) -> None:
        super().__init__()
        self.register_buffer("scale", torch.ones(obs_dim) if scale is None else scale.clone().float())
        self.register_buffer("symmetries", torch.tensor(symmetries) if symmetries else None, persistent=False)
        self.dueling = dueling
        if not dueling:
            self.mlp = MLP(
                in_features=obs_dim,
                out_features=num_actions,
                num_cells=list(hidden),
                activation_class=nn.ReLU,
            )
            return
        if len(hidden) < 2:
            raise ConfigurationError(
                f"a dueling network needs at least two hidden layers, got {list(hidden)}"
            )
        *shared, stream = hidden
        self.mlp = MLP(in_features=obs_dim, out_features=shared[-1], num_cells=shared[:-1],
                       activation_class=nn.ReLU, activate_last_layer=True)  # fmt: skip
        self.value = MLP(in_features=shared[-1], out_features=1, num_cells=[stream], activation_class=nn.ReLU)
        self.advantage = MLP(
            in_features=shared[-1], out_features=num_actions, num_cells=[stream], activation_class=nn.ReLU
        )

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """The Q-values of the scaled observation (averaged over the symmetries, when there are some)."""
        scaled = observation / self.scale
        if self.symmetries is None:
            return self._q_values(scaled)
        return self._q_values(scaled[..., self.symmetries]).mean(-2)  # [..., symmetry, entry]

    def _q_values(self, scaled: torch.Tensor) -> torch.Tensor:
        features = self.mlp(scaled)
        if not self.dueling:
            return features
        advantage = self.advantage(features)
        return self.value(features) + advantage - advantage.mean(-1, keepdim=True)


def build_policy(
    obs_dim: int,
    hidden: Sequence[int],
    scale: torch.Tensor | None,
    dueling: bool = False,
    symmetries: Sequence[Sequence[int]] | None = None,
    num_actions: int = 2,
) -> TensorDictSequential:
    """Q-network (see `ScaledMLP`) followed by TorchRL's greedy ``QValueModule`` (masked by
    the action mask); ``num_actions``: 2 (keep / change) or the phases (phase choice)."""
    q_net = TensorDictModule(
        ScaledMLP(obs_dim, hidden, scale, dueling, symmetries, num_actions),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "action_value")],
    )
    greedy = QValueModule(
        spec=Categorical(num_actions),
        action_value_key=(GROUP, "action_value"),
        action_mask_key=(GROUP, "action_mask"),
        out_keys=[(GROUP, "action"), (GROUP, "action_value"), (GROUP, "chosen_action_value")],
    )
    return TensorDictSequential(q_net, greedy)


def policy_from_checkpoint(payload: Mapping[str, Any]) -> TensorDictSequential:
    """The greedy policy stored in a checkpoint. The caller's random numbers are left alone: the
    layers' initial weights, which the stored ones replace, are drawn from a forked generator (a
    validation during training would otherwise change the minibatches that follow it)."""
    with torch.random.fork_rng(devices=[]):
        policy = build_policy(
            payload["obs_dim"], payload["hidden"], None, payload["config"].get("dueling", False),
            payload.get("symmetries"), payload.get("num_actions", 2),
        )  # fmt: skip
    policy.load_state_dict(payload["policy"])
    return policy.eval()


def make_policy(config: DQNConfig, shape: EnvShape) -> TensorDictSequential:
    """The greedy policy `build_policy` of ``config`` for environments of ``shape``."""
    scale = (
        observation_scale(shape.num_lanes, shape.num_phases, config.observation) if config.normalise else None
    )
    return build_policy(
        shape.obs_dim, config.hidden, scale, config.dueling, shape.symmetries, shape.num_actions
    )


def make_exploration(config: DQNConfig, shape: EnvShape) -> EGreedyModule:
    """Epsilon-greedy exploration over the action mask, ``eps_start`` to ``eps_end`` over
    ``eps_steps`` frames (``.step(frames)`` anneals it)."""
    return EGreedyModule(
        spec=shape.action_spec, eps_init=config.eps_start, eps_end=config.eps_end,
        annealing_num_steps=config.eps_steps, action_key=(GROUP, "action"),
        action_mask_key=(GROUP, "action_mask"),
    )  # fmt: skip
