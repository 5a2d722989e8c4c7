"""The original grid-world DQN's network (:class:`BranchQNetwork`): a small CNN on the image and a
small MLP on the hand, joined by a fully connected layer.

It is ``models.branch_cnn_to_mlp(convs=[(16, 3, 2), (32, 3, 2)], hand_hiddens=[16, 32],
final_hiddens=[64])`` of ``ondrejbiza/aamas_19`` (``abstract/models/models.py`` 158-191, built by
``abstract/scripts/solve/puck_stack_n/dqn_branch.py``), read, not copied:

* image: conv (16, 3x3, stride 2) and conv (32, 3x3, stride 2), each with ReLU, flattened
  (R = 112: 56 x 56 then 28 x 28 x 32 = 25,088 features);
* hand: its one-hot (2) through fully connected layers of 16 and 32 units, ReLU;
* both concatenated, a fully connected layer of 64 units (ReLU), and a linear layer to the Q-values.

Two adaptations, both declared in REPRODUCTION.md: TF's ``SAME`` padding puts the odd pixel of a
stride-2 3x3 convolution on the bottom / right, PyTorch's ``padding=1`` on both sides (the same
output size, a half-pixel shift, as the FC-DQN's note on TF's resize); and the original's env has
2 x C*C actions (picks, then places; a pick while holding is a no-op), ours C*C cells whose
meaning the hand decides, so the last layer gives 2 x C*C values and the hand state selects its
C*C, as :class:`~agents.dqn.network.FCQNetwork` does. At 112 px it costs about 11.5 MFLOP a
forward pass against about 70 for the FC-DQN trunk.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from abstraction.compute import channels_last
from agents.dqn.config import DQNError
from agents.dqn.network import ActionSpec, init_weights
from sim.heights import HEIGHT_UNIT_M

IMAGE_CONVS = ((16, 3, 2), (32, 3, 2))
"""(channels, kernel, stride) of the image branch (the original's ``convs``)."""
HAND_HIDDENS = (16, 32)
"""Units of the hand branch (the original's ``hand_hiddens``)."""
FINAL_HIDDENS = (64,)
"""Units after the join (the original's ``final_hiddens``)."""


def _conv_side(side: int, kernel: int, stride: int) -> int:
    return (side + 2 * (kernel // 2) - kernel) // stride + 1


class BranchQNetwork(nn.Module):
    """The original grid DQN: Q-values (B, C*C) for grid actions from the image and the hand."""

    def __init__(self, spec: ActionSpec, height_scale: float, init: str = "default") -> None:
        super().__init__()
        if spec.grid_size is None:
            raise DQNError("the branch network is the grid world's; pixel actions use FCQNetwork "
                           "(set grid_network='trunk' or use a grid env)")
        self.spec = spec
        self.input_scale = float(height_scale) * HEIGHT_UNIT_M  # uint8 mm -> scaled input
        layers: list[nn.Module] = []
        channels, side = 1, spec.resolution
        for out, kernel, stride in IMAGE_CONVS:
            layers += [nn.Conv2d(channels, out, kernel, stride=stride, padding=kernel // 2), nn.ReLU()]
            channels, side = out, _conv_side(side, kernel, stride)
        self.image = nn.Sequential(*layers, nn.Flatten())
        hand: list[nn.Module] = []
        width = 2
        for units in HAND_HIDDENS:
            hand += [nn.Linear(width, units), nn.ReLU()]
            width = units
        self.hand = nn.Sequential(*hand)
        final: list[nn.Module] = []
        width += channels * side * side
        for units in FINAL_HIDDENS:
            final += [nn.Linear(width, units), nn.ReLU()]
            width = units
        self.final = nn.Sequential(*final, nn.Linear(width, 2 * spec.num_actions))
        init_weights(self, init)

    def forward(self, heightmap_mm: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        """Q-values (B, C*C) for uint8-mm height maps (B, R, R) and holding (B,)."""
        x = channels_last(heightmap_mm.unsqueeze(1).to(torch.float32) * self.input_scale)
        hand = holding.to(torch.long)
        joined = torch.cat([self.image(x), self.hand(F.one_hot(hand, 2).to(x.dtype))], dim=1)
        with torch.autocast(x.device.type, enabled=False):  # the head in fp32, as FCQNetwork's
            out = self.final(joined.float())
        batch = torch.arange(x.shape[0], device=x.device)
        return out.view(x.shape[0], 2, self.spec.num_actions)[batch, hand]

    def q_of_actions(self, heightmap_mm: torch.Tensor, holding: torch.Tensor,
                     actions: torch.Tensor) -> torch.Tensor:
        """``forward(...)[b, actions[b]]`` (B,) in float32."""
        return self.forward(heightmap_mm, holding).float().gather(1, actions[:, None]).squeeze(1)
