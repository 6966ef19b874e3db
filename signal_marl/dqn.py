"""The paper's Q-network, its checkpoints, and a trained checkpoint as an evaluation controller.

Needs the ``train`` extra (torch, torchrl, tensordict). The network reads ``("agents",
"observation")``, scales it by fixed physical units when ``normalise`` is on (travel times / 60 s,
queues / 10 veh, elapsed green / 60 s, presence / 5 veh, vehicles in the zone / 10 veh, the
advance loop's gap / 10 s, the oldest wait / 60 s, the vehicles on each of the radar's zones / 3 veh),
and outputs ``("agents", "action_value")``: one MLP shared by every agent of the group (parameter
sharing, decentralised execution).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import MLP, QValueModule

from signal_marl.cache import atomic_path
from signal_marl.controllers import ControllerContext
from signal_marl.errors import ConfigurationError
from signal_marl.observation import block_size, observation_blocks
from signal_marl.signals import KEEP

GROUP = "agents"
CHECKPOINT_FORMAT = "signal_marl.dqn/1"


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
"""Divisor of each observation block (see :func:`~signal_marl.observation.observation_blocks`)."""


def observation_scale(num_lanes: int, num_phases: int, kind: str = "paper") -> torch.Tensor:
    """Per-entry divisor that brings every observation entry to order one (see :mod:`observation`)."""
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
    :func:`~signal_marl.observation.mirror_symmetries`): the Q-values are the mean over the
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
    """Q-network (see :class:`ScaledMLP`) followed by TorchRL's greedy ``QValueModule`` (masked by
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


def save_checkpoint(path: Path, payload: Mapping[str, Any]) -> None:
    """Write ``payload`` with torch.save to ``path`` atomically (a crash leaves the old file)."""
    with atomic_path(path) as tmp:
        torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)


def load_checkpoint(path: Path, scenario_id: str | None = None, holds: str = "policy") -> dict[str, Any]:
    """Read a checkpoint; a missing, corrupted or foreign file, another scenario's, or one that does
    not hold ``holds`` (``"policy"``: a training's checkpoint or best policy; ``"buffer"``: its replay
    buffer) is refused."""
    path = Path(path)
    if path.is_dir():
        raise ConfigurationError(
            f"checkpoint {path} is a folder: give a file in it, such as {path / 'best.pt'}"
        )
    if not path.is_file():
        raise ConfigurationError(f"checkpoint {path} does not exist")
    try:  # weights_only: tensors and plain containers only, so a stranger's file cannot run code
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigurationError(
            f"checkpoint {path} is not readable ({type(exc).__name__}: {reason})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigurationError(f"{path} is not a signal_marl DQN checkpoint")
    if holds not in payload:
        what = "a replay buffer" if "buffer" in payload else "a training's checkpoint"
        wanted = "a trained policy (checkpoint.pt or best.pt)" if holds == "policy" else "a replay buffer"
        raise ConfigurationError(f"{path} holds {what}, not {wanted}")
    if scenario_id is not None and payload["scenario"] != scenario_id:
        raise ConfigurationError(
            f"checkpoint {path} was trained on {payload['scenario']!r}, not {scenario_id!r}"
        )
    return payload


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


class DQNController:
    """A trained checkpoint as a :class:`~signal_marl.controllers.Controller` (greedy, no exploration)."""

    name = "dqn"
    program = "agent"

    def __init__(self, checkpoint: Path | str, scenario_id: str | None = None) -> None:
        self.checkpoint = Path(checkpoint)
        payload = load_checkpoint(self.checkpoint, scenario_id)  # fail early on a bad or foreign file
        self.observation = payload["config"].get("observation", "paper")
        self.decision_s = payload["config"].get("decision_s")
        self.max_out = payload["config"].get("max_out", False)
        self.action = payload["config"].get("action", "keep-change")
        self._trained_on = payload["agents"], payload["scenario"], payload["num_phases"]
        self._net = policy_from_checkpoint(payload)[0].module  # the weights read here serve every run

    def reset(self, context: ControllerContext) -> None:
        agents, scenario, num_phases = self._trained_on
        if agents != list(context.agents):
            raise ConfigurationError(
                f"checkpoint {self.checkpoint} controls {agents} ({scenario}), not {list(context.agents)}"
            )
        phase_counts = {len(lanes) for lanes in context.phase_lanes.values()}
        if phase_counts != {num_phases}:
            raise ConfigurationError(
                f"checkpoint {self.checkpoint} was trained on signals of {num_phases} phases, "
                f"these have {sorted(phase_counts)}"
            )
        self._agents = list(context.agents)

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, dict]) -> dict[str, int]:
        with torch.no_grad():
            obs = torch.as_tensor(np.stack([observations[a] for a in self._agents]))
            values = self._net(obs)
            if self.action == "phase":  # a phase the mask forbids (a maxed-out green) is never chosen
                mask = torch.as_tensor(np.stack([infos[a]["action_mask"] for a in self._agents]).astype(bool))
                values = values.masked_fill(~mask, -torch.inf)
            greedy = values.argmax(-1).tolist()
        keep = {a: int(infos[a]["phase"]) if self.action == "phase" else KEEP for a in self._agents}
        return {a: (greedy[i] if infos[a]["due"] else keep[a]) for i, a in enumerate(self._agents)}
