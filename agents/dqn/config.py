"""FC-DQN hyperparameters (:class:`DQNConfig`, its presets) and the DQN's error names.

Presets: :meth:`DQNConfig.thesis_pixel` is the original FC-DQN's learning rule
(``ondrejbiza/aamas_19``, ``abstract/agents/dqn_fc.py``): momentum SGD 1e-4 on the *summed*
importance-weighted Huber losses, He initialisation, no gradient clipping, greedy ties broken by
``U[0, 0.01)`` noise, timeouts terminal, learning from step 60. :meth:`DQNConfig.thesis_grid` is
the original grid-world DQN's (``abstract/agents/dqn_branch.py``): Adam 1e-4, summed loss,
per-variable clipping at 1, uniform replay. REPRODUCTION.md ("DQN") lists what each piece does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from abstraction.compute import ComputeError, check_precision
from abstraction.optim import check_optimizer
from agents.errors import AgentError
from sim.config_fields import OMIT_AT_DEFAULT

INITS = ("default", "he", "xavier")
"""Weight initialisations: PyTorch's, He (the original FC-DQN's), Xavier (the original grid DQN's)."""
GRID_NETWORKS = ("trunk", "branch")
"""Grid-world networks: the FC-DQN trunk with a pooled head, or the original grid DQN's."""


DQNError = AgentError
"""A bad DQN setting, an input that does not fit the network, or a checkpoint file that is
missing, corrupt, or not an FC-DQN checkpoint: the learners' :class:`~agents.errors.AgentError`
(no caller told it apart; the name stays importable)."""

CheckpointError = AgentError
"""The old name of a checkpoint that cannot be read: the same :class:`~agents.errors.AgentError`."""


class CheckpointMismatchError(AgentError):
    """A checkpoint made for a different network or buffer layout than the agent loading it."""


@dataclass
class DQNConfig:
    """FC-DQN hyperparameters.

    The defaults are the project's earlier preset, kept for comparison (REPRODUCTION.md, "DQN"),
    not the thesis's rule: they differ from the original FC-DQN's (:meth:`thesis_pixel`) in six
    fields: ``loss_reduction`` 'mean' (original: 'sum'), ``init`` 'default' (PyTorch's;
    original: 'he'), ``max_grad_norm`` 10.0 (original: None, no clipping), ``tie_break_noise``
    0.0 (ties to the first action; original: 0.01), ``timeout_terminal`` False (original: True)
    and ``learning_starts`` 1,000 (original: 60). :meth:`thesis_pixel` and :meth:`thesis_grid`
    (both through :meth:`thesis`) are the original's rule.
    """

    gamma: float = 0.9
    """Discount factor."""
    learning_rate: float = 1e-4
    """Optimiser step size."""
    optimizer: str = "sgd"
    """'sgd' (with ``momentum``: the thesis's 'Momentum optimizer') or 'adam' (abstraction.optim)."""
    momentum: float = 0.9
    """Momentum of 'sgd' (ignored by Adam)."""
    fused_adam: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    """Adam on torch's fused kernel (about 5x faster optimiser steps, 1.2x the grid DQN's
    updates; last-bit differences from the per-tensor loop, so a run drifts from the loop's);
    ignored by SGD (abstraction.optim, benchmarks/optimizer_kernels.py)."""
    weight_decay: float = 0.0
    """L2 weight decay of the optimiser."""
    max_grad_norm: float | None = 10.0
    """Gradient-norm clip per update (None: no clipping)."""
    clip_per_tensor: bool = False
    """Clip each parameter tensor's gradient to ``max_grad_norm`` on its own (the original grid
    DQN's ``tf.clip_by_norm`` per variable) instead of the global norm of all of them."""
    loss_reduction: str = "mean"
    """'mean' or 'sum' of the importance-weighted per-sample Huber losses. The original TF code
    minimises the vector of per-sample losses, i.e. their sum (batch_size x the mean's step)."""
    huber_delta: float = 1.0
    """Huber loss threshold (the original's: 1.0)."""
    init: str = "default"
    """'default' (PyTorch's), 'he': truncated-normal He/MSRA kernels (variance scaling, factor 2,
    fan-in, as the original FC-DQN's ``variance_scaling_initializer(2.0, 'FAN_IN', uniform=False)``)
    and zero biases, or 'xavier': Glorot-uniform kernels and zero biases (``tf.contrib.layers``'
    defaults, as the original grid DQN's)."""
    tie_break_noise: float = 0.0
    """Greedy actions take argmax(q + U[0, tie_break_noise)); the original adds U[0, 0.01) so that
    near-ties (an untrained, flat, upsampled Q-map) break at random, not always to the first pixel."""
    timeout_terminal: bool = False
    """Treat time-limit truncation as terminal in the TD target (the original: done at the step
    limit). False bootstraps through truncation."""
    batch_size: int = 32
    """Transitions per gradient update."""
    replay_capacity: int = 10_000
    """Transitions the replay holds (thesis: 10,000)."""
    frames_per_transition: float = 1.5
    """Replay frame-ring size as a multiple of replay_capacity (see agents.replay)."""
    learning_starts: int = 1_000
    """Env steps collected before the first gradient update."""
    train_frequency: int = 1
    """Env steps per gradient update."""
    target_update_interval: int = 100
    """Env steps between copies of the online network into the target network."""
    double_dqn: bool = False
    """Choose the bootstrap action with the online network (van Hasselt et al. 2016)."""
    epsilon_start: float = 1.0
    """Exploration rate at step 0."""
    epsilon_end: float = 0.1
    """Exploration rate after exploration_steps."""
    exploration_steps: int = 40_000
    """Env steps over which epsilon falls linearly (thesis: 40,000 pixels, 5,000 grid)."""
    priority_alpha: float = 0.6
    """Prioritized replay exponent alpha."""
    beta_start: float = 0.4
    """Initial importance-sampling exponent beta (annealed linearly to 1)."""
    beta_anneal_steps: int = 100_000
    """Env steps over which beta rises from beta_start to 1."""
    priority_eps: float = 1e-6
    """Added to |TD error| to form a priority."""
    height_scale: float = 50.0
    """Network input = height [m] * height_scale (50 /m: one 2 cm puck layer -> 1.0)."""
    grid_hidden: int = 256
    """Hidden units of the grid-world head of the 'trunk' network."""
    grid_network: str = field(default="trunk", metadata={OMIT_AT_DEFAULT: True})
    """Grid actions only: 'trunk' (the FC-DQN's conv trunk, 4 x 4 pooling, ``grid_hidden`` units)
    or 'branch' (the original grid DQN's small CNN + hand MLP, :class:`~agents.dqn.BranchQNetwork`;
    about a sixth of the trunk's compute at 112 px)."""
    device: str = "auto"
    """'auto' (cuda when available), 'cpu', 'cuda' or 'cuda:N'."""
    precision: str = "auto"
    """Forward passes in 'bf16' (autocast; fp32 weights, optimiser and loss), 'fp32', or 'auto'
    (bf16 where the CPU or GPU has bf16 matrix units; see abstraction.compute)."""
    checkpoint_interval: int = 1_000
    """Env steps between checkpoints (written at the next episode end) when a path is given."""

    def __post_init__(self) -> None:
        try:
            check_optimizer(self.optimizer, self.learning_rate, self.momentum, self.weight_decay)
            check_precision(self.precision)
        except ComputeError as exc:
            raise DQNError(str(exc)) from None
        if self.loss_reduction not in ("mean", "sum"):
            raise DQNError(f"loss_reduction must be 'mean' or 'sum', got {self.loss_reduction!r}")
        if self.init not in INITS:
            raise DQNError(f"init must be one of {INITS}, got {self.init!r}")
        if self.grid_network not in GRID_NETWORKS:
            raise DQNError(f"grid_network must be one of {GRID_NETWORKS}, got {self.grid_network!r}")
        if self.tie_break_noise < 0.0:
            raise DQNError(f"tie_break_noise must be >= 0, got {self.tie_break_noise}")
        if self.huber_delta <= 0.0:
            raise DQNError(f"huber_delta must be > 0, got {self.huber_delta}")
        if self.max_grad_norm is not None and self.max_grad_norm <= 0.0:
            raise DQNError(f"max_grad_norm must be > 0 or None, got {self.max_grad_norm}")
        if not 0.0 <= self.gamma <= 1.0:
            raise DQNError(f"gamma must lie in [0, 1], got {self.gamma}")
        for name in ("batch_size", "replay_capacity", "train_frequency", "target_update_interval",
                     "grid_hidden", "checkpoint_interval"):
            if getattr(self, name) < 1:
                raise DQNError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("learning_starts", "exploration_steps", "beta_anneal_steps"):
            if getattr(self, name) < 0:
                raise DQNError(f"{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def grid(cls, **overrides: Any) -> DQNConfig:
        """Thesis 4.1 grid-world settings (lr 1e-4, epsilon over 5,000 steps, 10k replay)."""
        return dataclasses.replace(cls(exploration_steps=5_000, beta_anneal_steps=20_000), **overrides)

    @classmethod
    def thesis_pixel(cls, **overrides: Any) -> DQNConfig:
        """The original FC-DQN's learning rule: momentum SGD 1e-4 on the summed Huber loss, He
        init, no clipping, U[0, 0.01) tie-break, timeouts terminal, learning from step 60. Set
        ``exploration_steps`` (and ``beta_anneal_steps``) for the run: the original's source
        collection anneals epsilon over half of a 2-puck run, its transfer runs over all of it."""
        base = cls(loss_reduction="sum", init="he", max_grad_norm=None, tie_break_noise=0.01,
                   timeout_terminal=True, learning_starts=60)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def thesis_grid(cls, **overrides: Any) -> DQNConfig:
        """The original grid-world DQN: its network (``grid_network='branch'``, Xavier init) and
        its learning rule: Adam 1e-4 on the summed Huber loss, per-tensor gradient clip 1.0,
        U[0, 0.01) tie-break, timeouts terminal, learning from step 60, uniform replay (alpha 0),
        epsilon over 5,000 steps (thesis 4.1). ``grid_network='trunk', init='default'`` is the
        network this preset had before 2026-12-18."""
        base = cls.grid(optimizer="adam", loss_reduction="sum", max_grad_norm=1.0, clip_per_tensor=True,
                        tie_break_noise=0.01, timeout_terminal=True, learning_starts=60, priority_alpha=0.0,
                        grid_network="branch", init="xavier")
        return dataclasses.replace(base, **overrides)

    @classmethod
    def thesis(cls, grid: bool, **overrides: Any) -> DQNConfig:
        """:meth:`thesis_grid` for grid actions, :meth:`thesis_pixel` for pixel actions."""
        return cls.thesis_grid(**overrides) if grid else cls.thesis_pixel(**overrides)

    @classmethod
    def tiny(cls, **overrides: Any) -> DQNConfig:
        """Small, fast settings for tests (Adam, short schedules, small buffer)."""
        base = cls(
            learning_rate=1e-3,
            optimizer="adam",
            replay_capacity=2_000,
            learning_starts=200,
            train_frequency=1,
            exploration_steps=1_000,
            beta_anneal_steps=2_000,
            grid_hidden=64,
            double_dqn=True,
            checkpoint_interval=200,
            device="cpu",
        )
        return dataclasses.replace(base, **overrides)
