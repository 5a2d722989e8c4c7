"""D4 augmentation of (state, action) -> block training pairs, in torch.

The table's symmetries (:mod:`sim.symmetry`) map a state, an action and its block onto a state,
action and block of the same task, so a fully convolutional g can be trained on transformed
copies of its pairs at no extra cost: the image goes through element ``k``, the per-pixel
logits come back through ``k``'s inverse, and the action and label stay as recorded. Beyond the
thesis (its g sees each pair as collected); ``TrainConfig.augment`` switches it on.
"""

from __future__ import annotations

import torch
from torch import nn

from abstraction.compute import channels_last
from sim import symmetry


def transform_images(images: torch.Tensor, k: int) -> torch.Tensor:
    """``images`` (..., R, R) under D4 element ``k``, the convention of
    :func:`sim.symmetry.transform_image` (reflect the columns, then ``k % 4`` quarter turns)."""
    reflect, turns = symmetry.decompose(k)
    out = torch.flip(images, dims=(-1,)) if reflect else images
    return torch.rot90(out, turns, dims=(-2, -1)) if turns else out


def restore_pixel_logits(logits: torch.Tensor, k: int, resolution: int) -> torch.Tensor:
    """Per-pixel logits ``(B, R*R, K)`` of images transformed by ``k``, back in the frame of
    the untransformed images (row-major pixels)."""
    b, n, c = logits.shape
    if n != resolution * resolution:
        raise ValueError(f"expected R*R = {resolution * resolution} pixel logits, got {n}")
    maps = logits.reshape(b, resolution, resolution, c).permute(0, 3, 1, 2)  # (B, K, R, R)
    back = transform_images(maps, symmetry.inverse(k))
    return back.permute(0, 2, 3, 1).reshape(b, n, c)


def forward_in_frame(model: nn.Module, images: torch.Tensor, holding: torch.Tensor, k: int) -> torch.Tensor:
    """``model``'s per-pixel logits ``(B, R*R, K)`` of ``images`` (B, 1, R, R) seen under D4
    element ``k``, read back in the images' own frame; ``k = 0`` is a plain forward pass."""
    if not k:
        return model(images, holding)
    logits = model(channels_last(transform_images(images, k).contiguous()), holding)
    return restore_pixel_logits(logits, k, int(images.shape[-1]))
