"""The original grid DQN's network (``grid_network='branch'``) and the fingerprints that survive
a config field added after records were made."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from agents.dqn import ActionSpec, BranchQNetwork, CheckpointMismatchError, DQNAgent, DQNConfig, DQNError
from agents.dqn.config import GRID_NETWORKS
from experiments.campaign import fingerprint, jsonable
from sim.config_fields import OMIT_AT_DEFAULT, config_values


def test_branch_network_layers_follow_the_original() -> None:
    net = BranchQNetwork(ActionSpec(112, 16, 4), height_scale=50.0)
    convs = [m for m in net.image if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [(16, (3, 3), (2, 2)), (32, (3, 3), (2, 2))]
    hand = [m.out_features for m in net.hand if isinstance(m, torch.nn.Linear)]
    final = [m.out_features for m in net.final if isinstance(m, torch.nn.Linear)]
    assert hand == [16, 32] and final == [64, 2 * 16]
    assert net.final[0].in_features == 28 * 28 * 32 + 32  # 112 -> 56 -> 28, flattened, plus the hand


def test_branch_network_hand_selects_its_half_and_q_of_actions_agrees() -> None:
    torch.manual_seed(0)
    net = BranchQNetwork(ActionSpec(112, 16, 4), height_scale=50.0, init="xavier")
    hm = torch.zeros(4, 112, 112, dtype=torch.uint8)
    hm[:, 10:30, 10:30] = 20
    empty, full = torch.zeros(4, dtype=torch.long), torch.ones(4, dtype=torch.long)
    q_empty, q_full = net(hm, empty), net(hm, full)
    assert q_empty.shape == q_full.shape == (4, 16)
    assert not torch.allclose(q_empty, q_full)  # the hand is an input, not ignored
    hold = torch.tensor([0, 1, 0, 1])
    mixed = net(hm, hold)
    assert torch.allclose(mixed[hold == 0], q_empty[hold == 0]) and torch.allclose(mixed[hold == 1], q_full[hold == 1])
    actions = torch.tensor([0, 5, 15, 3])
    assert torch.allclose(net.q_of_actions(hm, hold, actions), mixed.gather(1, actions[:, None]).squeeze(1))


def test_branch_network_refuses_pixel_actions_and_bad_names() -> None:
    with pytest.raises(DQNError, match="grid world"):
        BranchQNetwork(ActionSpec(56, 56 * 56, None), height_scale=50.0)
    with pytest.raises(DQNError, match="grid_network must be one of"):
        DQNConfig(grid_network="resnet")
    with pytest.raises(DQNError, match="init must be one of"):
        DQNConfig(init="orthogonal")
    assert GRID_NETWORKS == ("trunk", "branch")


def test_thesis_grid_preset_uses_the_branch_network() -> None:
    config = DQNConfig.thesis_grid()
    assert (config.grid_network, config.init) == ("branch", "xavier")
    agent = DQNAgent(ActionSpec(112, 16, 4), dataclasses.replace(config, device="cpu"), seed=0)
    assert isinstance(agent.online, BranchQNetwork) and isinstance(agent.target, BranchQNetwork)
    trunk = DQNAgent(ActionSpec(112, 16, 4), DQNConfig(device="cpu"), seed=0)
    assert not isinstance(trunk.online, BranchQNetwork)


def test_weights_do_not_cross_between_networks(tmp_path: Path) -> None:
    branch = DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(grid_network="branch"), seed=0)
    trunk = DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(), seed=0)
    with pytest.raises(CheckpointMismatchError, match="grid_network is 'trunk' there but 'branch' here"):
        branch.copy_weights_from(trunk)
    # a checkpoint written before the field existed had the trunk
    path = tmp_path / "old.pt"
    trunk.save_checkpoint(path)
    ckpt = torch.load(path, weights_only=False)
    del ckpt["structure"]["grid_network"]
    torch.save(ckpt, path)
    DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(), seed=1).load_checkpoint(path)
    with pytest.raises(CheckpointMismatchError, match="grid_network is 'trunk' there"):
        DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(grid_network="branch"), seed=1).load_checkpoint(path)


def test_a_field_added_at_its_default_leaves_fingerprints_alone() -> None:
    @dataclasses.dataclass
    class Before:
        a: int = 1

    @dataclasses.dataclass
    class After:
        a: int = 1
        b: str = dataclasses.field(default="old", metadata={OMIT_AT_DEFAULT: True})

    assert fingerprint(jsonable(After())) == fingerprint(jsonable(Before()))
    assert fingerprint(jsonable(After(b="new"))) != fingerprint(jsonable(Before()))
    assert config_values({"x": (After(b="new"),)}) == {"x": ({"a": 1, "b": "new"},)}
    # the pixel DQN's config reads as it did before grid_network existed; a grid preset does not
    assert "grid_network" not in jsonable(DQNConfig.thesis_pixel())
    assert jsonable(DQNConfig.thesis_grid())["grid_network"] == "branch"
    later = ("grid_network", "fused_adam")  # fields added since, omitted at their defaults
    plain = {k: v for k, v in dataclasses.asdict(DQNConfig.thesis_pixel()).items() if k not in later}
    assert jsonable(DQNConfig.thesis_pixel()) == plain
