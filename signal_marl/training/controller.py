"""A trained checkpoint as an evaluation controller (greedy, no exploration)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from signal_marl.controllers import ControllerContext
from signal_marl.errors import ConfigurationError
from signal_marl.signals import KEEP
from signal_marl.training.checkpoint import load_checkpoint
from signal_marl.training.model import policy_from_checkpoint


class DQNController:
    """A trained checkpoint as a `Controller` (greedy, no exploration)."""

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
        """Refuse an episode whose agents, scenario or phases are not those the policy was trained on."""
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
        """Each due agent's greedy action (with phase choice, among the phases its mask allows); the
        others keep."""
        with torch.no_grad():
            obs = torch.as_tensor(np.stack([observations[a] for a in self._agents]))
            values = self._net(obs)
            if self.action == "phase":  # a phase the mask forbids (a maxed-out green) is never chosen
                mask = torch.as_tensor(np.stack([infos[a]["action_mask"] for a in self._agents]).astype(bool))
                values = values.masked_fill(~mask, -torch.inf)
            greedy = values.argmax(-1).tolist()
        keep = {a: int(infos[a]["phase"]) if self.action == "phase" else KEEP for a in self._agents}
        return {a: (greedy[i] if infos[a]["due"] else keep[a]) for i, a in enumerate(self._agents)}
