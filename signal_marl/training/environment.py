"""The training environment of a configuration: its constructor for each collector worker, and
the shape the model is built for."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from torchrl.data import TensorSpec

import signal_marl
from signal_marl.observation import mirror_symmetries, reads_presence
from signal_marl.torchrl_env import GROUP, training_env
from signal_marl.training.config import DQNConfig, training_demand
from signal_marl.training.seeds import seed_base


def env_factory(
    config: DQNConfig,
    first_episode: int = 0,
    worker: int = 0,
    workers: int = 1,
    temporary_dir: str | None = None,
) -> functools.partial:
    """A picklable constructor of the training environment of collector worker ``worker`` of
    ``workers``: the run's episodes from ``first_episode`` on, dealt out in turn, so that no two
    workers run the same demand; the worker's temporary files go in ``temporary_dir`` if given."""
    timings = signal_marl.spec(config.scenario).timings.for_agent(config.decision_s, config.max_out)
    return functools.partial(
        training_env, config.scenario, seed=seed_base(config), first_episode=first_episode + worker,
        episode_stride=workers,
        demand=training_demand(config),
        max_insertion_delay_s=config.max_insertion_delay_s, train_range_veh_h=config.train_range_veh_h,
        reward=config.reward, observation=config.observation, network=config.network, timings=timings,
        action=config.action,
        presence_detector=reads_presence(config.observation),  # SUMO updates every lane-area detector
        temporary_dir=temporary_dir,
    )  # fmt: skip


@dataclass(frozen=True)
class EnvShape:
    """What the model and the checkpoint need to know of the training environment."""

    agents: list[str]
    """The signals, in the environment's order (one shared network acts for each)."""
    obs_dim: int
    """Entries of one agent's observation."""
    num_lanes: int
    """Sensor lanes of one agent."""
    num_phases: int
    """Green phases of one signal."""
    num_actions: int
    """2 (keep / change) or the phases (phase choice)."""
    action_spec: TensorSpec
    """The environment's ``("agents", "action")`` spec."""
    symmetries: list[list[int]] | None
    """The observation's mirror images the network averages over (``None``: no ``mirror``)."""

    @classmethod
    def probe(cls, config: DQNConfig) -> EnvShape:
        """Build one training environment of ``config`` (checking its settings), read it and close it."""
        env = env_factory(config)()
        try:
            num_lanes = len(env.core.sensor_lanes[env.agent_ids[0]])
            phase_lanes = env.core.phase_lanes
            symmetries = (
                shared_symmetries(phase_lanes, num_lanes, config.observation) if config.mirror else None
            )
            action_spec = env.full_action_spec[GROUP, "action"]
            return cls(
                agents=list(env.agent_ids), obs_dim=env.observation_spec[GROUP, "observation"].shape[-1],
                num_lanes=num_lanes, num_phases=len(signal_marl.spec(config.scenario).plans[0].phases),
                num_actions=int(action_spec.space.n), action_spec=action_spec, symmetries=symmetries,
            )  # fmt: skip
        finally:
            env.close()


def shared_symmetries(phase_lanes: dict, num_lanes: int, observation: str) -> list[list[int]]:
    """The mirror images the shared network averages over: every agent's must be the same."""
    images = {agent: mirror_symmetries(lanes, num_lanes, observation) for agent, lanes in phase_lanes.items()}
    first = next(iter(images.values()))
    if any(other != first for other in images.values()):
        raise signal_marl.ConfigurationError(
            f"mirror needs every signal's phases to serve the same lanes of its observation, got "
            f"{phase_lanes}"
        )
    return first
