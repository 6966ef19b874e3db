"""Transition assembly: one replay transition per agent decision, across the steps an agent is not
due and across batch ends, and n-step returns, by hand and on real collector batches."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from signal_marl import training
from signal_marl.torchrl_env import GROUP
from signal_marl.training import transitions


def test_n_step_returns_by_hand():
    """Five frames, the episode ending at the third: windows of 3 stop there and at the batch's end."""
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
    out = transitions.n_step_returns(batch, 3, 0.5)
    # frame 0: 1 + 0.5**1 * 2 + 0.5**2 * 3; frame 1: 2 + 0.5 * 3; frame 3: 4 + 0.5 * 5 (the batch ends)
    assert out["next", GROUP, "reward"].flatten().tolist() == [2.75, 3.5, 3.0, 6.5, 5.0]
    assert out["next", GROUP, "steps_to_next_obs"].flatten().tolist() == [4.0, 3, 2, 2, 1]
    assert out["next", GROUP, "observation"][:, 0, 0].tolist() == [12.0, 12.0, 12.0, 14.0, 14.0]
    assert out["next", GROUP, "done"].flatten().tolist() == [True, True, True, False, False]
    assert batch["next", GROUP, "reward"].flatten().tolist() == [1.0, 2, 3, 4, 5]  # the batch is untouched
    assert transitions.n_step_returns(batch, 1, 0.5) is batch
    with pytest.raises(ValueError, match="n_step"):
        training.make_config("paper", n_step=0)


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
    batch = two_agents_one_changing()
    first, second = transitions.decision_transitions(batch)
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
    whole = two_agents_one_changing()
    head, rest = whole[:2], whole[2:]
    tail = transitions.open_decisions(head)
    assert tail[GROUP, "due"][:, :, 0].tolist() == [[0.0, 1.0], [0.0, 0.0]]
    assert head[GROUP, "due"][:, :, 0].tolist() == [[1.0, 1.0], [1.0, 0.0]]  # the batch is untouched
    parts = zip(
        transitions.decision_transitions(head), transitions.decision_transitions(torch.cat([tail, rest])),
        transitions.decision_transitions(whole), strict=True,
    )  # fmt: skip
    for agent, (first, second, own) in enumerate(parts):
        assert (torch.cat([first, second]) == own).all(), f"agent {agent}"
    # The whole batch leaves agent 1's decision at frame 5 open; an episode's end closes every one.
    last = transitions.open_decisions(whole)
    assert last[GROUP, "observation"][:, :, 0].tolist() == [[5.0, 105.0]]
    assert last[GROUP, "due"][:, :, 0].tolist() == [[0.0, 1.0]]
    assert len(transitions.open_decisions(whole[:5])) == 0


def test_every_decision_of_a_corridor_enters_the_replay_once():
    """Real collector batches of three signals, an episode's end among them, stitched as the
    learner does: each agent's transitions are those of all the batches taken as one."""
    from tensordict.nn import TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.modules import EGreedyModule

    torch.manual_seed(0)
    config = training.make_config("default", scenario="arterial-3-v0")
    env = training.env_factory(config)()
    policy = training.build_policy(env.observation_spec[GROUP, "observation"].shape[-1], (8,), None)
    explore = TensorDictSequential(policy, EGreedyModule(
        spec=env.full_action_spec[GROUP, "action"], eps_init=1.0, action_key=(GROUP, "action"),
        action_mask_key=(GROUP, "action_mask"),
    ))  # fmt: skip
    collector = Collector(create_env_fn=env, policy=explore, frames_per_batch=64, total_frames=64 * 20,
                          auto_register_policy_transforms=False)  # fmt: skip
    batches, stitched, open_tails, carried = [], [], {}, 0
    for batch in collector:
        stitched.append(transitions.batch_decisions(batch, open_tails, config))  # as the learner does
        batches.append(batch.select(*transitions.REPLAY_KEYS, (GROUP, "due"), ("next", GROUP, "due")))
        carried += sum(float(tail[GROUP, "due"].sum()) for tail in open_tails.values())
    collector.shutdown()
    whole = torch.cat(batches)
    assert whole["next", GROUP, "done"].any() and carried > 10  # episodes end; decisions cross batch ends
    for agent, own in enumerate(transitions.decision_transitions(whole)):
        assert (torch.cat([per_agent[agent] for per_agent in stitched]) == own).all(), f"agent {agent}"


def test_decision_transitions_of_a_batch_that_starts_mid_window():
    """Agent 0 is mid-change when the batch starts: the end of that change (frame 0) closes a decision
    taken in the previous batch and is skipped; it decides at frame 1. Agent 1 decides at frame 0
    and is not due again within the batch: no complete decision, an empty sequence, for n-step too."""
    batch = agent_steps(
        due=[[0, 1], [1, 0], [1, 0]], next_due=[[1, 0], [1, 0], [1, 0]], done=[False] * 3,
        reward=[[-5, 0], [-1, 0], [-2, 0]], steps=[[1, 1], [1, 1], [1, 1]],
    )  # fmt: skip
    first, second = transitions.decision_transitions(batch)
    assert first[GROUP, "observation"][:, 0, 0].tolist() == [1.0, 2.0]
    assert first["next", GROUP, "reward"].flatten().tolist() == [-1.0, -2.0]
    assert second.batch_size == (0,) and second[GROUP].batch_size == (0, 1)
    stored = torch.cat([transitions.n_step_returns(t, 3, 0.5) for t in (first, second)])
    assert stored["next", GROUP, "reward"].flatten().tolist() == [-1.0 + 0.5 * -2.0, -2.0]


def test_decision_transitions_of_one_agent_are_its_steps():
    batch = agent_steps(
        due=[[1]] * 4, next_due=[[1], [1], [0], [1]], done=[False, False, True, False],
        reward=[[-1], [-2], [-3], [-4]], steps=[[1], [5], [1], [1]],
    )  # fmt: skip
    (only,) = transitions.decision_transitions(batch)
    assert (only == batch.exclude((GROUP, "due"), ("next", GROUP, "due"))).all()
