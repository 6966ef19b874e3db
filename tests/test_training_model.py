"""The Q-network: its observation scale, dueling head and mirror symmetries, by hand and through a
checkpoint."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from signal_marl import ConfigurationError, training
from signal_marl.observation import OBSERVATIONS, mirror_symmetries, observation_size
from signal_marl.training import environment, load_checkpoint, save_checkpoint

PAPER_SCALE = [60.0] * 4 + [10.0] * 4 + [1.0, 1.0] + [60.0]  # travel times, queues, phase, elapsed green


EXTRA_SCALE = {  # then per lane: presence, vehicles in the zone, and the layout's own readings
    "paper": [],
    "extended": [5.0] * 4 + [10.0] * 4,
    "timed": [5.0] * 4 + [10.0] * 4 + [10.0] * 4 + [60.0] * 4,  # the advance loop's gap, the oldest wait
    "radar": [5.0] * 4 + [10.0] * 4 + [3.0] * 24,  # six zones per lane
}


@pytest.mark.parametrize("kind", OBSERVATIONS)
def test_observation_scale_matches_each_layout(kind):
    scale = training.observation_scale(4, 2, kind)
    assert scale.shape == (observation_size(4, 2, kind),)
    assert scale.tolist() == PAPER_SCALE + EXTRA_SCALE[kind]


def test_dueling_head_by_hand_and_through_a_checkpoint(tmp_path):
    """Q = V + A - mean(A): with the streams' last weights zero, their biases alone set the values."""
    policy = training.build_policy(3, (4, 2), None, dueling=True)
    net = policy[0].module
    with torch.no_grad():
        for stream, bias in ((net.value, [2.0]), (net.advantage, [1.0, 5.0])):
            stream[-1].weight.zero_()
            stream[-1].bias.copy_(torch.tensor(bias))
    torch.testing.assert_close(net(torch.randn(5, 1, 3)), torch.tensor([0.0, 4.0]).expand(5, 1, 2))
    config = training.make_config("default", dueling=True, hidden=(4, 2))
    path = tmp_path / "dueling.pt"
    save_checkpoint(path, {"scenario": "douglas-70th-v0", "obs_dim": 3, "hidden": [4, 2],
                           "config": dataclasses.asdict(config), "policy": policy.state_dict()})  # fmt: skip
    loaded = training.policy_from_checkpoint(load_checkpoint(path))[0].module
    obs = torch.randn(7, 1, 3)
    torch.testing.assert_close(loaded(obs), net(obs))
    with pytest.raises(ValueError, match="dueling needs at least two hidden layers"):
        training.make_config("default", dueling=True, hidden=(32,))


def test_a_mirrored_network_values_mirror_images_alike_and_keeps_it_through_a_checkpoint(tmp_path):
    images = mirror_symmetries([(0, 2), (1, 3)], 4, "extended")
    obs = torch.rand(6, 1, 19) * 10
    plain = training.build_policy(19, (8, 4), None)[0].module
    mirrored_policy = training.build_policy(19, (8, 4), None, symmetries=images)
    mirrored = mirrored_policy[0].module
    mirrored.load_state_dict(plain.state_dict())  # the same weights: only the averaging differs
    for image in images[1:]:
        torch.testing.assert_close(mirrored(obs[..., image]), mirrored(obs))
        assert not torch.allclose(plain(obs[..., image]), plain(obs))
    by_hand = torch.stack([plain(obs[..., image]) for image in images]).mean(0)
    torch.testing.assert_close(mirrored(obs), by_hand)
    config = training.make_config("default", mirror=True, hidden=(8, 4))
    path = tmp_path / "mirror.pt"
    save_checkpoint(path, {"scenario": "douglas-70th-v0", "obs_dim": 19, "hidden": [8, 4],
                           "symmetries": images, "config": dataclasses.asdict(config),
                           "policy": mirrored_policy.state_dict()})  # fmt: skip
    loaded = training.policy_from_checkpoint(load_checkpoint(path))[0].module
    torch.testing.assert_close(loaded(obs), mirrored(obs))
    # one network for every signal: their phases must serve the same lanes of their observations
    assert (
        environment.shared_symmetries({"J1": ((0, 2), (1, 3)), "J2": ((0, 2), (1, 3))}, 4, "extended")
        == images
    )
    with pytest.raises(
        ConfigurationError, match="mirror needs every signal's phases to serve the same lanes"
    ):
        environment.shared_symmetries({"J1": ((0, 2), (1, 3)), "J2": ((0, 1), (2, 3))}, 4, "paper")
