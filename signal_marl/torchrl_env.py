"""A lean TorchRL environment over the same core as the PettingZoo one (needs the ``train`` extra).

``SignalTorchEnv`` wraps `SignalParallelEnv` directly (no PettingZoo
wrapper in between) and stacks every agent into one group, ``"agents"``: the layout TorchRL's
multi-agent modules and losses expect. Keys (``n`` agents, ``d`` observation entries):

==================================  =========  ====================================================
key                                 shape      meaning
==================================  =========  ====================================================
``"episode"``                       (1,)       the running episode's index (its demand seed: ``seed`` plus it)
``("agents", "observation")``       (n, d)     the agents' observations (see `observation`)
``("agents", "action_mask")``       (n, 2)     keep allowed (unless a green maxes out); change only when due
``("agents", "due")``               (n, 1)     whether the agent decided at this step
``("agents", "duration_s")``        (n, 1)     simulated seconds the step just taken lasted (0 at reset)
``("agents", "queue_veh")``         (n, 1)     the paper's reward terms, for logging
``("agents", "delay_ratio")``       (n, 1)
``("agents", "action")``            (n,)       0 keep, 1 change
``("agents", "reward")``            (n, 1)
``("agents", "done")`` etc.         (n, 1)     also ``done`` / ``terminated`` / ``truncated`` at the root
==================================  =========  ====================================================

The environment's ``k``-th episode (from 0 at construction) is reset with seed
``seed + first_episode + k * episode_stride``: with the defaults, ``seed + k``. Collector workers
``i`` of ``W`` take ``first_episode = E + i`` and ``episode_stride = W``, so that no two run the
same demand (the workers run at their own pace, so the indices they have reached at a time need not
be consecutive: the ``"episode"`` key tells which each step belongs to).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from signal_marl.environment import parallel_env
from signal_marl.errors import ConfigurationError

GROUP = "agents"
_INFO_KEYS = ("queue_veh", "delay_ratio")


class SignalTorchEnv(EnvBase):
    """TorchRL ``EnvBase`` of a registered scenario; ``overrides`` as for `parallel_env`."""

    def __init__(
        self,
        scenario_id: str,
        seed: int = 0,
        first_episode: int = 0,
        episode_stride: int = 1,
        **overrides: Any,
    ) -> None:
        super().__init__(batch_size=torch.Size([]))
        if isinstance(episode_stride, bool) or not isinstance(episode_stride, int) or episode_stride < 1:
            raise ConfigurationError(f"episode_stride must be a whole number >= 1, got {episode_stride!r}")
        if overrides.get("due_agents_only"):
            raise ConfigurationError(
                "SignalTorchEnv stacks every agent at every step and marks the ones not due by "
                "('agents', 'due'): leave due_agents_only out (TorchRL's PettingZooWrapper takes it)"
            )
        self.core = parallel_env(scenario_id, **overrides)
        self.agent_ids = list(self.core.possible_agents)
        dims = {self.core.observation_space(a).shape for a in self.agent_ids}
        if len(dims) != 1:
            raise ConfigurationError(
                f"all agents of {scenario_id} must share one observation shape to form a group, got {dims}"
            )
        n, (d,) = len(self.agent_ids), dims.pop()
        choices = {self.core.action_space(a).n for a in self.agent_ids}
        if len(choices) != 1:
            raise ConfigurationError(
                f"all agents of {scenario_id} must share one action space to form a group, got {choices}"
            )
        k = choices.pop()
        self.seed_base, self.episode, self.episode_stride = int(seed), int(first_episode), episode_stride
        group = {
            "observation": Unbounded(shape=(n, d), dtype=torch.float32),
            "action_mask": Binary(n=k, shape=(n, k), dtype=torch.bool),
            "due": Unbounded(shape=(n, 1), dtype=torch.float32),
            "duration_s": Unbounded(shape=(n, 1), dtype=torch.float32),
            **{key: Unbounded(shape=(n, 1), dtype=torch.float32) for key in _INFO_KEYS},
        }
        self.observation_spec = Composite(
            {GROUP: Composite(group, shape=(n,)), "episode": Unbounded(shape=(1,), dtype=torch.int64)}
        )
        self.action_spec = Composite({GROUP: Composite({"action": Categorical(k, shape=(n,))}, shape=(n,))})
        self.reward_spec = Composite({GROUP: Composite({"reward": Unbounded(shape=(n, 1))}, shape=(n,))})
        flags = {k: Categorical(2, shape=(1,), dtype=torch.bool) for k in ("done", "terminated", "truncated")}
        agent_flags = {k: Categorical(2, shape=(n, 1), dtype=torch.bool) for k in flags}
        self.done_spec = Composite({**flags, GROUP: Composite(agent_flags, shape=(n,))})
        self._n = n

    # The environment does its own seeding per episode (see the module docstring).
    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self.seed_base = int(seed)

    def _observation(self, observations, infos, duration_s: float = 0.0) -> dict[str, torch.Tensor]:
        ids = self.agent_ids
        return {
            "duration_s": torch.full((self._n, 1), float(duration_s)),
            "observation": torch.as_tensor(np.stack([observations[a] for a in ids])),
            "action_mask": torch.as_tensor(np.stack([infos[a]["action_mask"] for a in ids]).astype(bool)),
            "due": torch.tensor([[infos[a]["due"]] for a in ids], dtype=torch.float32),
            **{k: torch.tensor([[infos[a][k]] for a in ids], dtype=torch.float32) for k in _INFO_KEYS},
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        observations, infos = self.core.reset(seed=self.seed_base + self.episode)
        self._running = torch.tensor([self.episode])
        self.episode += self.episode_stride
        false = torch.zeros(1, dtype=torch.bool)
        agents_false = torch.zeros(self._n, 1, dtype=torch.bool)
        group = TensorDict(
            {**self._observation(observations, infos), "done": agents_false, "terminated": agents_false,
             "truncated": agents_false},
            batch_size=[self._n],
        )  # fmt: skip
        return TensorDict(
            {GROUP: group, "episode": self._running, "done": false, "terminated": false, "truncated": false},
            batch_size=[],
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action")).tolist()
        before_s = self.core.time_s
        observations, rewards, terminations, truncations, infos = self.core.step(
            {a: int(action[i]) for i, a in enumerate(self.agent_ids)}
        )
        ids = self.agent_ids
        terminated = torch.tensor([[terminations[a]] for a in ids], dtype=torch.bool)
        truncated = torch.tensor([[truncations[a]] for a in ids], dtype=torch.bool)
        done = terminated | truncated
        group = TensorDict(
            {**self._observation(observations, infos, self.core.time_s - before_s),
             "reward": torch.tensor([[rewards[a]] for a in ids], dtype=torch.float32),
             "done": done, "terminated": terminated, "truncated": truncated},
            batch_size=[self._n],
        )  # fmt: skip
        return TensorDict(
            {
                GROUP: group,
                "episode": self._running,
                "done": done.any(0),
                "terminated": terminated.any(0),
                "truncated": truncated.any(0),
            },
            batch_size=[],
        )

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close the simulation."""
        self.core.close()
        super().close(raise_if_closed=raise_if_closed)


def training_env(scenario_id: str, **kwargs: Any) -> SignalTorchEnv:
    """`SignalTorchEnv` for a collector worker process, with one torch thread: the paper's
    tiny network runs fastest single-threaded, and the worker's core is busy with SUMO."""
    torch.set_num_threads(1)
    return SignalTorchEnv(scenario_id, **kwargs)
