"""Transition assembly: collected environment steps -> one replay transition per agent decision.

The environment steps whenever any agent is due; an agent's decision runs from the step where it
decided to the one where it is due again (or the episode ends), and may cross the end of a
collected batch. `DecisionAssembler` turns each collected batch into the transitions it
completes, with their rewards scaled, their discount exponents set and their n-step returns.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

import signal_marl
from signal_marl.torchrl_env import GROUP
from signal_marl.training.config import DQNConfig

REPLAY_KEYS = [
    (GROUP, "observation"), (GROUP, "action"), (GROUP, "action_mask"), ("next", GROUP, "observation"),
    ("next", GROUP, "action_mask"), ("next", GROUP, "reward"), ("next", GROUP, "done"),
    ("next", GROUP, "terminated"), ("next", GROUP, "steps_to_next_obs"),
]  # fmt: skip
"""What the loss reads of each transition (and so what the replay buffer keeps)."""


def discount_steps(duration_s: torch.Tensor, config: DQNConfig) -> torch.Tensor:
    """Each step's discount exponent (``steps_to_next_obs``): one per decision, or with
    ``time_discount`` the simulated seconds it lasted in the scenario's decision steps (the paper's
    3 s), so that a 15 s change is discounted by ``gamma ** 5``."""
    if not config.time_discount:
        return torch.ones_like(duration_s)
    return duration_s / float(signal_marl.spec(config.scenario).timings.decision_s)


def decision_transitions(batch: TensorDictBase) -> list[TensorDictBase]:
    """Each agent's decisions in ``batch`` (one trajectory's steps in time order), one transition each.

    The environment steps whenever any agent is due. An agent that is not due (mid-change or
    mid-keep) takes no decision: it gets reward 0, its last observation and a forced keep. So an
    agent's transition runs from the step where it decided to the one where it is due again, or
    where the episode ends: the rewards and ``steps_to_next_obs`` of those steps add up, and the next
    state is the last one's. A decision whose transition runs past the batch's end is left out
    (`stitched_decisions` carries it over to the trajectory's next batch).

    Returns one TensorDict per agent, its decisions in time order, each with a group of one agent
    (the agents share one network), without the ``due`` keys. With one agent every step is a
    decision and the one TensorDict holds the same values as ``batch``."""
    group, after = batch[GROUP], batch["next", GROUP]
    size, agents = group.batch_size
    decided, ends = _decisions_and_ends(batch)
    reward, steps = after["reward"], after["steps_to_next_obs"]
    transitions = []
    for agent in range(agents):
        own = slice(agent, agent + 1)
        starts = decided[:, agent].nonzero().flatten()
        end_frames = ends[:, agent].nonzero().flatten()
        position = torch.searchsorted(end_frames, starts)  # the first end at or after each decision
        complete = position < len(end_frames)
        starts, last = starts[complete], end_frames[position[complete]]
        total_reward, total_steps = reward[starts, own], steps[starts, own]
        for k in range(1, int((last - starts).max()) + 1 if len(starts) else 1):
            later = (starts + k).clamp(max=size - 1)
            within = (starts + k <= last).reshape(-1, 1, 1)
            total_reward = torch.where(within, total_reward + reward[later, own], total_reward)
            total_steps = torch.where(within, total_steps + steps[later, own], total_steps)
        following = after.exclude("due")[last, own]
        following["reward"], following["steps_to_next_obs"] = total_reward, total_steps
        decision = {GROUP: group.exclude("due")[starts, own], "next": {GROUP: following}}
        transitions.append(TensorDict(decision, batch_size=[len(starts)]))
    return transitions


def batch_decisions(
    batch: TensorDictBase, open_tails: dict[int, TensorDictBase], config: DQNConfig
) -> list[TensorDictBase]:
    """Each agent's decisions completed in a collected (flat) batch, for the replay buffer: its
    rewards scaled and its discount exponents set (in ``batch`` too, which the episode statistics
    read), only what the loss reads (faster sampling) and the flags that delimit each agent's
    decisions kept; a decision still open at the batch's end is completed by its trajectory's next
    batch (`stitched_decisions`)."""
    if config.reward_scale != 1.0:
        batch["next", GROUP, "reward"] = batch["next", GROUP, "reward"] * config.reward_scale
    batch["next", GROUP, "steps_to_next_obs"] = discount_steps(batch["next", GROUP, "duration_s"], config)
    replay = batch.select(*REPLAY_KEYS, (GROUP, "due"), ("next", GROUP, "due"))
    return stitched_decisions(replay, batch["collector", "traj_ids"], open_tails)


def stitched_decisions(
    batch: TensorDictBase, trajectory: torch.Tensor, open_tails: dict[int, TensorDictBase]
) -> list[TensorDictBase]:
    """`decision_transitions` of a collected batch (``trajectory``: its frames' trajectory
    ids), after the decisions its trajectory left open at the end of its previous batch, which
    ``open_tails`` holds by trajectory id. The decisions still open at this batch's end go into
    ``open_tails`` in turn, so that every decision is taken once, whichever worker's batch comes next."""
    if (carried := open_tails.pop(int(trajectory[0]), None)) is not None:
        batch = torch.cat([carried, batch])
    if len(tail := open_decisions(batch)):
        open_tails[int(trajectory[-1])] = tail
    return decision_transitions(batch)


def open_decisions(batch: TensorDictBase) -> TensorDictBase:
    """The frames of ``batch`` from its first decision still open at its end (the agent is not due
    again before the batch ends, and the episode goes on), to put before the same trajectory's next
    batch. Only the open decisions keep their ``due`` flag, so that `decision_transitions`
    takes every other decision once. Empty when every decision in ``batch`` is closed (always with
    one agent)."""
    decided, ends = _decisions_and_ends(batch)
    frames = torch.arange(decided.shape[0]).reshape(-1, 1)
    last_end = torch.where(ends, frames, -1).amax(0)  # per agent; -1: no end in the batch
    still_open = decided & (frames > last_end)  # at most one decision per agent
    if not still_open.any():
        return batch[:0]
    first = int(still_open.any(1).nonzero()[0])
    tail = batch[first:]  # a new TensorDict: setting its flags leaves ``batch``'s alone
    tail[GROUP, "due"] = still_open[first:].reshape(tail[GROUP, "due"].shape).to(tail[GROUP, "due"].dtype)
    return tail


def _decisions_and_ends(batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """Per frame and agent (``[frames, agents]``): whether the agent decided, and whether its
    decision's transition ends there (it is due at the next step, or the episode ends)."""
    group, after = batch[GROUP], batch["next", GROUP]
    size, agents = group.batch_size
    decided = group["due"].reshape(size, agents) > 0
    ends = (after["due"].reshape(size, agents) > 0) | after["done"].reshape(size, agents)
    return decided, ends


def n_step_returns(batch: TensorDictBase, n: int, gamma: float) -> TensorDictBase:
    """A copy of ``batch`` (one trajectory's transitions in time order) with each frame's reward
    replaced by its discounted return over the next ``n`` decisions and its next state by the one
    ``n`` decisions on, so that ``DQNLoss``'s one-step target becomes an n-step one.

    Each frame's discount exponent is its ``steps_to_next_obs`` (1 per decision, or the simulated
    time with ``time_discount``); the window's exponents add up into the bootstrap's. A window stops
    at the frame where the episode ends and at the end of the batch. ``n = 1`` (or an empty batch)
    returns ``batch``."""
    if n == 1 or batch.shape[0] == 0:
        return batch
    size = batch.shape[0]
    agents = batch["next", GROUP]
    reward, steps = agents["reward"], agents["steps_to_next_obs"]
    episode_ends = agents["done"].reshape(size, -1).any(-1)
    frames = torch.arange(size)
    returns, exponent, last = reward, steps, frames
    extends = ~episode_ends
    for k in range(1, n):
        later = (frames + k).clamp(max=size - 1)
        extends = extends & (frames + k < size)
        grow = extends.reshape(size, *([1] * (reward.ndim - 1)))
        returns = torch.where(grow, returns + gamma**exponent * reward[later], returns)
        exponent = torch.where(grow, exponent + steps[later], exponent)
        last = torch.where(extends, later, last)
        extends = extends & ~episode_ends[later]
    out = batch.copy()
    out["next", GROUP] = agents[last]
    out["next", GROUP, "reward"] = returns
    out["next", GROUP, "steps_to_next_obs"] = exponent
    return out


class DecisionAssembler:
    """``assembler(batch)``: the replay transitions a collected (flat) batch completes, n-step
    returns and all (`batch_decisions`, `n_step_returns`); the decisions it leaves
    open are kept by trajectory and completed by that trajectory's next batch."""

    def __init__(self, config: DQNConfig) -> None:
        self.config = config
        self.open_tails: dict[int, TensorDictBase] = {}
        """By trajectory id: the frames of its decisions still open at its last batch's end."""

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        per_agent = batch_decisions(batch, self.open_tails, self.config)
        return torch.cat([n_step_returns(t, self.config.n_step, self.config.gamma) for t in per_agent])
