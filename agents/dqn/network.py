"""The FC-DQN's network (:class:`FCQNetwork`, thesis 4.3) and the action layout it fits (:class:`ActionSpec`).

Input: the height map [m] times ``height_scale``, one channel.

* pixel actions (``Discrete(R*R)``): conv (32, 8, 4, pad 2), (64, 8, 2, pad 3), (64, 3, 1, pad 1),
  (32, 1, 1), each with ReLU, then a 1x1 conv to two Q-maps (hand empty, hand full) at R/8
  (14 x 14 for 112 px). The hand state selects a map, which is upsampled bilinearly to R x R and
  flattened row-major, so output ``r * R + c`` is the Q-value of pixel (r, c). Selecting before
  upsampling is exact (interpolation is linear) and halves the upsampling work.
* grid actions (``Discrete(C*C)``, R = 28 C): the same conv trunk, adaptive average pooling of
  the 32 feature maps to C x C (one feature vector per cell), then a fully connected layer
  (``grid_hidden`` units, ReLU) and a linear layer to 2 x C*C Q-values. The pooled cells keep the
  trunk's spatial inductive bias; the fully connected layer gives every cell's value a view of
  the whole board, which a receptive field of 52 px does not (3-puck stacks need it). This is
  the thesis's grid-world design (a small CNN with fully connected layers) on the shared trunk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from abstraction.compute import channels_last
from agents.dqn.config import INITS, DQNError
from sim.heights import HEIGHT_UNIT_M


@dataclass(frozen=True)
class ActionSpec:
    """What the network must fit: image side, action count, and grid or pixel actions.

    Attributes:
        resolution: height-map side R [px].
        num_actions: R*R for pixel actions, C*C for a grid world.
        grid_size: C for a grid world, None for pixel actions.
    """

    resolution: int
    num_actions: int
    grid_size: int | None

    def __post_init__(self) -> None:
        if self.resolution < 8:
            raise DQNError(f"resolution must be >= 8 px, got {self.resolution}")
        if self.grid_size is None:
            if self.num_actions != self.resolution**2:
                raise DQNError(f"pixel actions need num_actions = R*R = {self.resolution**2}, "
                                 f"got {self.num_actions}")
        elif self.num_actions != self.grid_size**2:
            raise DQNError(f"grid actions need num_actions = C*C = {self.grid_size**2}, "
                             f"got {self.num_actions}")

    @property
    def kind(self) -> str:
        return "pixel" if self.grid_size is None else "grid"

    @classmethod
    def from_env(cls, env: Any) -> ActionSpec:
        """Read R and the action count from ``env``'s spaces; a non-R*R count means a grid."""
        shape = env.observation_space["heightmap"].shape
        if len(shape) != 2 or shape[0] != shape[1]:
            raise DQNError(f"expected a square (R, R) height map, got shape {shape}")
        resolution, n = int(shape[0]), int(env.action_space.n)
        if n == resolution * resolution:
            return cls(resolution, n, None)
        side = math.isqrt(n)
        if side * side != n:
            raise DQNError(f"{n} actions is neither R*R = {resolution**2} nor a square grid")
        return cls(resolution, n, side)


class FCQNetwork(nn.Module):
    """The FC-DQN: conv trunk + pixel Q-maps (grid_size None) or per-cell Q-values."""

    def __init__(self, spec: ActionSpec, height_scale: float, grid_hidden: int = 256,
                 init: str = "default") -> None:
        super().__init__()
        self.spec = spec
        self.input_scale = float(height_scale) * HEIGHT_UNIT_M  # uint8 mm -> scaled input
        # Padding chosen so that R = 112 gives 28 then 14 (R/8) feature maps.
        self.trunk = nn.Sequential(
            nn.Conv2d(1, 32, 8, stride=4, padding=2), nn.ReLU(),
            nn.Conv2d(32, 64, 8, stride=2, padding=3), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1, padding=1), nn.ReLU(),
            nn.Conv2d(64, 32, 1), nn.ReLU(),
        )
        if spec.grid_size is None:
            self.head: nn.Module = nn.Conv2d(32, 2, 1)
        else:
            c = spec.grid_size
            self.head = nn.Sequential(
                nn.AdaptiveAvgPool2d((c, c)), nn.Flatten(),
                nn.Linear(32 * c * c, grid_hidden), nn.ReLU(),
                nn.Linear(grid_hidden, 2 * c * c),
            )
        init_weights(self, init)

    def _selected(self, heightmap_mm: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        """The hand state's coarse Q-map (B, R/8, R/8) for pixels, or its Q-values (B, C*C)."""
        x = channels_last(heightmap_mm.unsqueeze(1).to(torch.float32) * self.input_scale)
        features = self.trunk(x)
        batch = torch.arange(x.shape[0], device=x.device)
        hand = holding.to(torch.long)
        # The head runs in fp32 even under bf16 autocast: bf16 keeps about 3 significant digits
        # (steps of 0.008 near Q = 1), coarser than the gaps a greedy argmax and the 0.01
        # tie-break noise must resolve; the head is a sliver of the network's compute.
        with torch.autocast(x.device.type, enabled=False):
            out = self.head(features.float())
        if self.spec.grid_size is None:
            return out[batch, hand]  # (B, R/8, R/8)
        return out.view(x.shape[0], 2, self.spec.num_actions)[batch, hand]

    def forward(self, heightmap_mm: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        """Q-values (B, num_actions) for uint8-mm height maps (B, R, R) and holding (B,)."""
        q = self._selected(heightmap_mm, holding)
        if self.spec.grid_size is not None:
            return q
        r = self.spec.resolution
        up = F.interpolate(q.unsqueeze(1), size=(r, r), mode="bilinear", align_corners=False)
        return up.reshape(q.shape[0], r * r)

    def q_of_actions(self, heightmap_mm: torch.Tensor, holding: torch.Tensor,
                     actions: torch.Tensor) -> torch.Tensor:
        """``forward(...)[b, actions[b]]`` (B,) in float32, without upsampling the whole map.

        A bilinearly upsampled pixel is a fixed weighted sum of (at most four) coarse cells, so
        the Q-value of one pixel per sample is a row of the upsampling matrix times the coarse
        map: the update's gradient skips the full R x R upsampling and its backward pass.
        """
        q = self._selected(heightmap_mm, holding).float()
        if self.spec.grid_size is not None:
            return q.gather(1, actions[:, None]).squeeze(1)
        weights = self._upsampling_rows(q.shape[-2], q.shape[-1], q.device)[actions]  # (B, h*w)
        return (weights * q.flatten(1)).sum(1)

    def _upsampling_rows(self, h: int, w: int, device: torch.device) -> torch.Tensor:
        """(R*R, h*w) matrix of F.interpolate(bilinear, align_corners=False) from h x w to R x R."""
        key = (h, w, str(device))
        cache = self.__dict__.setdefault("_upsampling_cache", {})
        if key not in cache:
            r = self.spec.resolution
            basis = torch.eye(h * w, device=device).view(h * w, 1, h, w)
            up = F.interpolate(basis, size=(r, r), mode="bilinear", align_corners=False)
            cache[key] = up.reshape(h * w, r * r).T.contiguous()
        return cache[key]


def init_weights(network: nn.Module, init: str) -> None:
    """Initialise ``network``'s conv and linear layers: 'default' leaves PyTorch's, 'he' is
    :func:`_he_init`, 'xavier' :func:`_xavier_init`."""
    if init == "he":
        network.apply(_he_init)
    elif init == "xavier":
        network.apply(_xavier_init)
    elif init != "default":
        raise DQNError(f"init must be one of {INITS}, got {init!r}")


def _xavier_init(module: nn.Module) -> None:
    """Glorot-uniform kernels and zero biases: ``tf.contrib.layers``' defaults
    (``xavier_initializer()``), which the original grid DQN's layers use."""
    if isinstance(module, (nn.Conv2d, nn.Linear)):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


def _he_init(module: nn.Module) -> None:
    """He/MSRA init of conv and linear layers as ``variance_scaling_initializer(2.0, 'FAN_IN',
    uniform=False)``: a normal truncated at 2 std with std sqrt(1.3 * 2 / fan_in), so that the
    truncated variance is about 2 / fan_in; zero biases."""
    if isinstance(module, (nn.Conv2d, nn.Linear)):
        fan_in = module.weight[0].numel()
        std = math.sqrt(1.3 * 2.0 / fan_in)
        nn.init.trunc_normal_(module.weight, std=std, a=-2.0 * std, b=2.0 * std)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
