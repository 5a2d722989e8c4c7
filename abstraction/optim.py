"""The one optimiser builder of the project's networks (the classifiers g and the DQN).

Two optimisers, one name each: ``"sgd"`` (stochastic gradient descent with ``momentum``; the
thesis's "Momentum optimizer" at momentum 0.9) and ``"adam"``. It lives at the lowest layer that
trains a network, so the learners above use the same code.

Kernels: both run torch's per-tensor loop by default (one pass over each tensor per operation).
Adam's fused kernel (one pass) is about 5x faster per step on the grid DQN's 1.6M weights and
differs from the loop in the last bit, so a network trained with it drifts from the loop's run:
it is a switch (``fused_adam``), off by default, so records made with the loop stay
reproducible. SGD's fused kernel gives the loop's bits but is slower on the project's networks
(``benchmarks/optimizer_kernels.py``), so it is not used.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from abstraction.compute import ComputeError

OPTIMIZERS = ("sgd", "adam")
"""Names :func:`make_optimizer` accepts."""


def check_optimizer(name: str, learning_rate: float, momentum: float = 0.0, weight_decay: float = 0.0) -> None:
    """Raise :class:`ComputeError` naming the bad value, if any."""
    if name not in OPTIMIZERS:
        raise ComputeError(f"optimizer must be one of {OPTIMIZERS}, got {name!r}")
    if not (learning_rate > 0 and float(learning_rate) < float("inf")):
        raise ComputeError(f"learning_rate must be a positive number, got {learning_rate}")
    if not 0.0 <= momentum < 1.0:
        raise ComputeError(f"momentum must be in [0, 1), got {momentum}")
    if weight_decay < 0:
        raise ComputeError(f"weight_decay must be >= 0, got {weight_decay}")


FUSED_DEVICE_TYPES = ("cpu", "cuda")
"""Device types where torch's fused Adam kernel runs; elsewhere ``fused_adam`` falls back to the loop."""


def make_optimizer(params: Iterable[torch.nn.Parameter], name: str, learning_rate: float, *,
                   momentum: float = 0.9, weight_decay: float = 0.0,
                   fused_adam: bool = False) -> torch.optim.Optimizer:
    """``name`` over ``params``: SGD with ``momentum`` or Adam (``momentum`` ignored; torch's
    fused kernel if ``fused_adam`` and every parameter is on a device that has it)."""
    check_optimizer(name, learning_rate, momentum, weight_decay)
    params = list(params)
    if name == "sgd":
        return torch.optim.SGD(params, lr=learning_rate, momentum=momentum, weight_decay=weight_decay)
    fused = fused_adam and all(p.device.type in FUSED_DEVICE_TYPES for p in params)
    return torch.optim.Adam(params, lr=learning_rate, weight_decay=weight_decay, fused=fused or None)
