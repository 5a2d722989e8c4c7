"""Small convolutional classifier g for the C x C grid world (thesis 4.1, Figure 4.1-like).

Input: the ``28C x 28C`` height map (in puck levels). Three convolutions (stride 2, stride 2,
stride 1) reduce it to ``7C x 7C``; a fourth convolution whose kernel and stride equal one
cell's feature-map size summarises each cell; two fully connected layers then output
``2 * C*C * K`` logits: a block distribution for every cell action under both hand states, of
which the state's hand state selects one. So one forward pass scores all ``C*C`` actions. ReLU
follows every layer except the last.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from abstraction.classifiers.base import ClassifierError
from abstraction.classifiers.training import TorchClassifier, TrainConfig


class GridCNN(nn.Module):
    """``(images (B,1,R,R), holding (B,)) -> logits (B, C*C, K)``; needs ``R % (4C) == 0``."""

    def __init__(self, resolution: int, grid_size: int, num_classes: int,
                 channels: tuple[int, int, int, int] = (16, 32, 32, 16), hidden: int = 128) -> None:
        super().__init__()
        if resolution % (4 * grid_size) != 0:
            raise ClassifierError(
                f"GridCNN needs a resolution divisible by 4 * grid_size = {4 * grid_size}, "
                f"got {resolution}"
            )
        self.grid_size = grid_size
        self.num_classes = num_classes
        cell = resolution // (4 * grid_size)  # one cell's side on the 1/4 feature map
        c1, c2, c3, c4 = channels
        self.features = nn.Sequential(
            nn.Conv2d(1, c1, 4, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 4, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c2, c3, 3, stride=1, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c3, c4, cell, stride=cell), nn.ReLU(inplace=True),  # (B, c4, C, C)
        )
        a = grid_size * grid_size
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(c4 * a, hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, 2 * a * num_classes),
        )

    def forward(self, images: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        b = images.shape[0]
        a = self.grid_size * self.grid_size
        z = self.head(self.features(images)).view(b, 2, a, self.num_classes)
        return z[torch.arange(b, device=z.device), holding.long()]


class CNNClassifier(TorchClassifier):
    """Grid-world classifier g: :class:`GridCNN` trained by :func:`train_pairs`.

    Args:
        num_actions: ``C*C`` (a perfect square; C is the grid side).
        config: training settings (default :meth:`default_config`; the thesis settings are
            ``TrainConfig.thesis_cnn()``, or pass ``thesis_scale=True``).
        thesis_scale: use ``TrainConfig.thesis_cnn()`` when ``config`` is None.
        channels: output channels of the four convolutions.
        hidden: width of the hidden fully connected layer.
    """

    def __init__(self, num_actions: int, config: TrainConfig | None = None, *,
                 thesis_scale: bool = False, channels: tuple[int, int, int, int] = (16, 32, 32, 16),
                 hidden: int = 128) -> None:
        if config is None and thesis_scale:
            config = TrainConfig.thesis_cnn()
        super().__init__(num_actions, config)
        c = math.isqrt(self.num_actions)
        if c * c != self.num_actions:
            raise ClassifierError(
                f"CNNClassifier needs num_actions = C*C for a C x C grid, got {num_actions}"
            )
        self.grid_size = c
        if len(channels) != 4 or min(channels) < 1 or hidden < 1:
            raise ClassifierError(f"channels must be 4 positive ints and hidden >= 1, got {channels}, {hidden}")
        self.channels = tuple(int(x) for x in channels)
        self.hidden = int(hidden)

    @classmethod
    def default_config(cls) -> TrainConfig:
        return TrainConfig(steps=200, batch_size=32, optimizer="adam", learning_rate=1e-3, eval_every=50)

    def check_resolution(self, resolution: int) -> None:
        if resolution % (4 * self.grid_size) != 0:
            raise ClassifierError(
                f"a {self.grid_size}x{self.grid_size} grid needs a height map side divisible by "
                f"{4 * self.grid_size} (28 px per cell gives {28 * self.grid_size}), got {resolution}"
            )

    def build_model(self, resolution: int, num_classes: int) -> nn.Module:
        return GridCNN(resolution, self.grid_size, num_classes, self.channels, self.hidden)  # type: ignore[arg-type]
