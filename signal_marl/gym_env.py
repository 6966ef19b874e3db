"""Gymnasium's single-agent API on a one-signal scenario: ``gymnasium.make("signal_marl/douglas-70th-v0")``.

Importing `signal_marl` registers every scenario of its registry with Gymnasium, under the
``signal_marl`` namespace (`register` does so for each one added later); nothing
is built or started until ``gymnasium.make``. Keyword arguments of ``make`` are
`EnvConfig` overrides, plus ``mask_in_observation``.

```python
import gymnasium
import signal_marl  # registers the ids (or: gymnasium.make("signal_marl:signal_marl/douglas-70th-v0"))

env = gymnasium.make("signal_marl/douglas-70th-v0", demand="evening", network="training")
observation, info = env.reset(seed=0)
observation, reward, terminated, truncated, info = env.step(info["action_mask"].argmax())
```

A scenario of several signals is refused (its agents act together: use
`parallel_env`). A ``.sumocfg`` not registered under an id runs through
`GYMNASIUM_ANY_SCENARIO_ID`:
``gymnasium.make("signal_marl/Scenario-v0", scenario="my.sumocfg")``.
"""

from __future__ import annotations

import os
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from signal_marl.environment import SignalParallelEnv, parallel_env
from signal_marl.errors import ConfigurationError
from signal_marl.registry import GYMNASIUM_NAMESPACE, Scenario, registered_ids, spec


class SignalGymEnv(gymnasium.Env):
    """The one agent of a one-signal scenario as a Gymnasium ``Env``, over
    `SignalParallelEnv`.

    Observation, action, reward, episode end and info are that agent's, as the parallel environment
    specifies them (one agent: every step is a decision, 3 s after a keep, 15 s after a change);
    ``info["action_mask"]`` (``int8``) says which actions are allowed: a change only when the green
    may change, a keep not once it has maxed out (``Timings(max_out=True)``). A disallowed action is
    not an error: a change that is not allowed is taken as keep, and a keep that is not allowed as a
    change. The episode ends truncated (``terminated`` is always ``False``).

    Args:
        scenario: a registered id, a ``.sumocfg`` path or a `Scenario`, with one
            signal.
        mask_in_observation: make the observation a ``Dict`` of ``"observation"`` (the ``Box``) and
            ``"action_mask"`` (``MultiBinary``), for learners that read the mask from it.
        render_mode: passed on to the parallel environment when given.
        **overrides: `EnvConfig` overrides (``demand="evening"``, ...).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": SignalParallelEnv.metadata["render_modes"]}

    def __init__(
        self,
        scenario: str | os.PathLike | Scenario,
        mask_in_observation: bool = False,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        resolved = spec(scenario)
        if len(resolved.plans) != 1:
            raise ConfigurationError(single_signal_refusal(resolved))
        if not isinstance(mask_in_observation, bool):
            raise ConfigurationError(
                f"mask_in_observation must be True or False, got {mask_in_observation!r}"
            )
        if render_mode is not None:
            overrides["render_mode"] = render_mode
        self.core = parallel_env(resolved, **overrides)
        """The PettingZoo environment underneath (its properties and measurements: ``green_log``, ...)."""
        self.render_mode = self.core.render_mode
        [self.agent] = self.core.possible_agents
        self.mask_in_observation = mask_in_observation
        box, self.action_space = self.core.observation_space(self.agent), self.core.action_space(self.agent)
        self.observation_space = (
            spaces.Dict({"observation": box, "action_mask": spaces.MultiBinary(int(self.action_space.n))})
            if mask_in_observation
            else box
        )

    def _observation(self, observation: np.ndarray, info: dict[str, Any]) -> np.ndarray | dict:
        if self.mask_in_observation:
            return {"observation": observation, "action_mask": info["action_mask"]}
        return observation

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray | dict, dict[str, Any]]:
        """Start an episode (SUMO starts here); the same ``seed`` gives the same demand and run."""
        super().reset(seed=seed)
        observations, infos = self.core.reset(seed=seed, options=options)
        info = infos[self.agent]
        return self._observation(observations[self.agent], info), info

    def step(self, action: Any) -> tuple[np.ndarray | dict, float, bool, bool, dict[str, Any]]:
        """Take the agent's decision (0 keep, 1 change; with ``action="phase"``, the phase)."""
        observations, rewards, terminations, truncations, infos = self.core.step({self.agent: action})
        info = infos[self.agent]
        return (
            self._observation(observations[self.agent], info),
            rewards[self.agent],
            terminations[self.agent],
            truncations[self.agent],
            info,
        )

    def render(self) -> Any:
        """The parallel environment's rendering."""
        return self.core.render()

    def close(self) -> None:
        """Close the simulation."""
        self.core.close()


def single_signal_refusal(scenario: Scenario) -> str:
    """Why a scenario of several signals has no Gymnasium env, and what to use instead."""
    signals = [plan.tls_id for plan in scenario.plans]
    singles = [i for i in registered_ids() if len(spec(i).plans) == 1]
    return (
        f"{scenario.id} has {len(signals)} signals ({', '.join(signals)}), and a Gymnasium env has one "
        f"agent: use the PettingZoo API, signal_marl.parallel_env({scenario.id!r}) (a ParallelEnv; "
        "TorchRL's PettingZooWrapper and SuperSuit take it from there). gymnasium.make serves the "
        f"one-signal scenarios: {[f'{GYMNASIUM_NAMESPACE}/{i}' for i in singles]}"
    )
