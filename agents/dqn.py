"""Fully convolutional DQN (thesis 4.3) with prioritized replay, checkpoints and a training loop.

Networks (input: height map [m] times ``height_scale``, one channel):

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

Learning: Huber loss weighted by importance weights, target network copied every
``target_update_interval`` env steps, optional double DQN, epsilon linear from
``epsilon_start`` to ``epsilon_end`` over ``exploration_steps`` env steps, beta linear from
``beta_start`` to 1 over ``beta_anneal_steps``. By default time-limit truncation bootstraps
and only goal termination is absorbing (``timeout_terminal`` makes timeouts absorbing too).

Presets: :meth:`DQNConfig.thesis_pixel` is the original FC-DQN's learning rule
(``ondrejbiza/aamas_19``, ``abstract/agents/dqn_fc.py``): momentum SGD 1e-4 on the *summed*
importance-weighted Huber losses, He initialisation, no gradient clipping, greedy ties broken by
``U[0, 0.01)`` noise, timeouts terminal, learning from step 60. :meth:`DQNConfig.thesis_grid` is
the original grid-world DQN's (``abstract/agents/dqn_branch.py``): Adam 1e-4, summed loss,
per-variable clipping at 1, uniform replay. REPRODUCTION.md ("DQN") lists what each piece does.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from abstraction.compute import (
    ComputeError,
    autocast,
    channels_last,
    check_precision,
    resolve_device,
    resolve_precision,
)
from abstraction.optim import OptimizerError, check_optimizer, make_optimizer
from agents.episodes import EpisodeLog, EpisodeRecord, play_episode, play_episodes_lockstep
from agents.replay import PrioritizedReplay
from sim.atomic import atomic_path
from sim.errors import PucksError
from sim.heights import HEIGHT_UNIT_M, to_millimetres
from sim.seeding import episode_seed

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "fcdqn-checkpoint"
CHECKPOINT_VERSION = 1


class DQNError(PucksError, ValueError):
    """A bad DQN setting, or an input that does not fit the network (names the bad value)."""


class CheckpointError(DQNError):
    """A checkpoint file that is missing, corrupt, or not an FC-DQN checkpoint."""


class CheckpointMismatchError(CheckpointError):
    """A checkpoint made for a different network or buffer layout than the agent loading it."""


# ---------------------------------------------------------------------------------- config
@dataclass
class DQNConfig:
    """FC-DQN hyperparameters; defaults follow the thesis's continuous pucks world (4.3)."""

    gamma: float = 0.9
    """Discount factor."""
    learning_rate: float = 1e-4
    """Optimiser step size."""
    optimizer: str = "sgd"
    """'sgd' (with ``momentum``: the thesis's 'Momentum optimizer') or 'adam' (abstraction.optim)."""
    momentum: float = 0.9
    """Momentum of 'sgd' (ignored by Adam)."""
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
    """'default' (PyTorch's) or 'he': truncated-normal He/MSRA kernels (variance scaling, factor 2,
    fan-in, as the original's ``variance_scaling_initializer(2.0, 'FAN_IN', uniform=False)``) and
    zero biases."""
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
    """Hidden units of the grid-world head."""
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
        except (OptimizerError, ComputeError) as exc:
            raise DQNError(str(exc)) from None
        if self.loss_reduction not in ("mean", "sum"):
            raise DQNError(f"loss_reduction must be 'mean' or 'sum', got {self.loss_reduction!r}")
        if self.init not in ("default", "he"):
            raise DQNError(f"init must be 'default' or 'he', got {self.init!r}")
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
        """The original grid-world DQN's learning rule: Adam 1e-4 on the summed Huber loss,
        per-tensor gradient clip 1.0, U[0, 0.01) tie-break, timeouts terminal, learning from step
        60, uniform replay (alpha 0), epsilon over 5,000 steps (thesis 4.1)."""
        base = cls.grid(optimizer="adam", loss_reduction="sum", max_grad_norm=1.0, clip_per_tensor=True,
                        tie_break_noise=0.01, timeout_terminal=True, learning_starts=60, priority_alpha=0.0)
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


# ---------------------------------------------------------------------------------- spec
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


# ---------------------------------------------------------------------------------- network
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
        if init == "he":
            self.apply(_he_init)
        elif init != "default":
            raise DQNError(f"init must be 'default' or 'he', got {init!r}")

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


# ---------------------------------------------------------------------------------- agent
class DQNAgent:
    """FC-DQN agent: acting, replay, learning, weight transfer and checkpoints.

    Args:
        spec: the action layout (use :meth:`for_env`).
        config: hyperparameters.
        seed: seeds network initialisation (torch, locally) and the agent's numpy generator
            (exploration and replay sampling).
    """

    def __init__(self, spec: ActionSpec, config: DQNConfig, *, seed: int) -> None:
        self.spec = spec
        self.config = config
        try:
            self.device = resolve_device(config.device)
        except ComputeError as exc:
            raise DQNError(str(exc)) from None
        self.precision = resolve_precision(config.precision, self.device)
        with torch.random.fork_rng(devices=[]):  # initialise without touching global RNG state
            torch.manual_seed(seed)
            self.online = FCQNetwork(spec, config.height_scale, config.grid_hidden, config.init)
        self.online.to(self.device, memory_format=torch.channels_last)
        self.target = FCQNetwork(spec, config.height_scale, config.grid_hidden).to(
            self.device, memory_format=torch.channels_last)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = make_optimizer(self.online.parameters(), config.optimizer, config.learning_rate,
                                        momentum=config.momentum, weight_decay=config.weight_decay)
        self.replay = PrioritizedReplay(
            config.replay_capacity, spec.resolution, alpha=config.priority_alpha,
            frames_per_transition=config.frames_per_transition, priority_eps=config.priority_eps,
        )
        self.rng = np.random.default_rng(seed)
        self.env_steps = 0
        self.grad_steps = 0
        self.episodes = 0
        self.history = EpisodeLog()
        self.last_loss: float | None = None

    @classmethod
    def for_env(cls, env: Any, config: DQNConfig, *, seed: int) -> DQNAgent:
        """An agent shaped for ``env``'s observation and action spaces."""
        return cls(ActionSpec.from_env(env), config, seed=seed)

    # ------------------------------------------------------------------ schedules
    def epsilon(self, step: int | None = None) -> float:
        """Scheduled exploration rate at env step ``step`` (default: the current step)."""
        c = self.config
        t = self.env_steps if step is None else step
        frac = 1.0 if c.exploration_steps == 0 else min(1.0, t / c.exploration_steps)
        return c.epsilon_start + frac * (c.epsilon_end - c.epsilon_start)

    def beta(self, step: int | None = None) -> float:
        """Scheduled importance-sampling exponent at env step ``step``."""
        c = self.config
        t = self.env_steps if step is None else step
        frac = 1.0 if c.beta_anneal_steps == 0 else min(1.0, t / c.beta_anneal_steps)
        return c.beta_start + frac * (1.0 - c.beta_start)

    # ------------------------------------------------------------------ acting
    def q_values(self, obs: dict[str, Any]) -> np.ndarray:
        """Online-network Q-values of every action, float32 (num_actions,).

        The height map is quantised exactly as in replay, so acting and learning see the same
        input.
        """
        return self.q_values_batch([obs])[0]

    @torch.no_grad()
    def q_values_batch(self, observations: list[dict[str, Any]]) -> np.ndarray:
        """Online-network Q-values ``(N, num_actions)`` of several observations, one forward pass."""
        maps = np.stack([to_millimetres(o["heightmap"]) for o in observations])
        if maps.shape[1:] != (self.spec.resolution, self.spec.resolution):
            raise DQNError(f"height map shape {maps.shape[1:]} does not match the network's "
                           f"{(self.spec.resolution, self.spec.resolution)}")
        hm = torch.from_numpy(maps).to(self.device)
        hold = torch.tensor([int(o["holding"]) for o in observations], device=self.device)
        with autocast(self.precision, self.device):
            q = self.online(hm, hold)
        return q.float().cpu().numpy()

    def act_batch(self, observations: list[dict[str, Any]], epsilon: float = 0.0) -> list[int]:
        """Epsilon-greedy actions for several observations (one forward pass for the greedy ones)."""
        explore = self.rng.random(len(observations)) < epsilon
        actions = [int(self.rng.integers(self.spec.num_actions)) if e else -1 for e in explore]
        greedy = [i for i, e in enumerate(explore) if not e]
        if greedy:
            best = self._break_ties(self.q_values_batch([observations[i] for i in greedy])).argmax(axis=1)
            for i, a in zip(greedy, best):
                actions[i] = int(a)
        return actions

    def act(self, obs: dict[str, Any], epsilon: float | None = None) -> int:
        """Epsilon-greedy action (``epsilon`` None: the scheduled value); ties go to the first."""
        eps = self.epsilon() if epsilon is None else float(epsilon)
        if self.rng.random() < eps:
            return int(self.rng.integers(self.spec.num_actions))
        return int(np.argmax(self._break_ties(self.q_values(obs))))

    def _break_ties(self, q: np.ndarray) -> np.ndarray:
        """``q`` plus ``U[0, tie_break_noise)`` (unchanged without noise: ties go to the first)."""
        noise = self.config.tie_break_noise
        return q + noise * self.rng.random(q.shape, dtype=np.float32) if noise > 0.0 else q

    # ------------------------------------------------------------------ experience
    def push(self, obs: dict[str, Any], action: int, reward: float, next_obs: dict[str, Any],
             terminated: bool, truncated: bool = False) -> None:
        """Store a transition without learning (e.g. option steps as ordinary actions)."""
        if not 0 <= int(action) < self.spec.num_actions:
            raise DQNError(f"action {action} outside Discrete({self.spec.num_actions})")
        self.replay.push(obs["heightmap"], int(obs["holding"]), int(action), float(reward),
                         next_obs["heightmap"], int(next_obs["holding"]), terminated, truncated)

    def observe(self, obs: dict[str, Any], action: int, reward: float, next_obs: dict[str, Any],
                terminated: bool, truncated: bool = False) -> float | None:
        """Store a transition, count one env step, and learn / sync on schedule.

        Use this for every env step the agent should count (its own and option steps).
        Returns the loss of the update made at this step, or None.
        """
        self.push(obs, action, reward, next_obs, terminated, truncated)
        self.env_steps += 1
        c = self.config
        loss = None
        if self.env_steps >= c.learning_starts and self.env_steps % c.train_frequency == 0:
            loss = self.learn_step()
        if self.env_steps % c.target_update_interval == 0:
            self.sync_target()
        return loss

    def observe_step(self, obs: dict[str, Any], action: int, reward: float, next_obs: dict[str, Any],
                     terminated: bool, truncated: bool, info: dict[str, Any] | None = None) -> None:
        """:meth:`observe` in the shape of an episode loop's step callback (``info`` unused)."""
        self.observe(obs, action, reward, next_obs, terminated, truncated)

    def last_transitions(self, n: int) -> dict[str, Any]:
        """The newest ``n`` stored transitions as plain arrays (see PrioritizedReplay)."""
        return self.replay.last_transitions(n)

    # ------------------------------------------------------------------ learning
    def sync_target(self) -> None:
        """Copy the online weights into the target network."""
        self.target.load_state_dict(self.online.state_dict())

    def learn_step(self) -> float | None:
        """One prioritized gradient update; None while the buffer has fewer than a batch."""
        c = self.config
        if len(self.replay) < c.batch_size:
            return None
        batch = self.replay.sample(c.batch_size, self.beta(), self.rng)
        dev = self.device
        obs = torch.from_numpy(batch.heightmaps).to(dev)
        nxt = torch.from_numpy(batch.next_heightmaps).to(dev)
        hold = torch.from_numpy(batch.holding).to(dev)
        next_hold = torch.from_numpy(batch.next_holding).to(dev)
        actions = torch.from_numpy(batch.actions).to(dev)
        rewards = torch.from_numpy(batch.rewards).to(dev)
        done = batch.terminated | batch.truncated if c.timeout_terminal else batch.terminated
        not_done = torch.from_numpy(~done).to(dev, torch.float32)
        weights = torch.from_numpy(batch.weights).to(dev)
        with autocast(self.precision, self.device):
            q = self.online.q_of_actions(obs, hold, actions)
            with torch.no_grad():
                q_next = self.target(nxt, next_hold).float()
                if c.double_dqn:
                    best = self.online(nxt, next_hold).argmax(1, keepdim=True)
                    bootstrap = q_next.gather(1, best).squeeze(1)
                else:
                    bootstrap = q_next.max(1).values
        target = rewards + c.gamma * not_done * bootstrap
        td = q - target
        per_sample = weights * F.huber_loss(q, target, reduction="none", delta=c.huber_delta)
        loss = per_sample.sum() if c.loss_reduction == "sum" else per_sample.mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if c.max_grad_norm is not None:
            if c.clip_per_tensor:
                for p in self.online.parameters():
                    if p.grad is not None:
                        nn.utils.clip_grad_norm_([p], c.max_grad_norm)
            else:
                nn.utils.clip_grad_norm_(self.online.parameters(), c.max_grad_norm)
        self.optimizer.step()
        self.replay.update_priorities(batch.indices, td.detach().cpu().numpy())
        self.grad_steps += 1
        self.last_loss = float(loss.detach())
        return self.last_loss

    # ------------------------------------------------------------------ transfer
    def copy_weights_from(self, other: DQNAgent | dict[str, Any] | str | os.PathLike[str]) -> None:
        """Load online (and target) weights from another agent, a :meth:`weights_state`, or a
        checkpoint or weights file.

        Optimiser, replay and counters are left as they are (the 'shared weights' baseline).
        Raises :class:`CheckpointMismatchError` when the layouts differ.
        """
        if isinstance(other, DQNAgent):
            _check_compatible(self, _spec_dict(other.spec), _structural(other.config), "agent")
            state = other.online.state_dict()
        elif isinstance(other, dict):  # a weights_state() already in memory
            _check_compatible(self, other["spec"], other["structure"], "weights")
            state = other["online"]
        else:
            ckpt = _read_checkpoint(other)
            _check_compatible(self, ckpt["spec"], ckpt["structure"], str(other))
            state = ckpt["online"]
        self.online.load_state_dict(state)
        self.sync_target()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly (networks, optimiser, replay, counters, RNGs)."""
        rng_state: dict[str, Any] = {
            "numpy": self.rng.bit_generator.state,
            "torch": torch.get_rng_state(),
        }
        if self.device.type == "cuda":
            rng_state["cuda"] = torch.cuda.get_rng_state(self.device)
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "spec": _spec_dict(self.spec),
            "structure": _structural(self.config),
            "config": dataclasses.asdict(self.config),
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "replay": self.replay.state_dict(),
            "counters": {"env_steps": self.env_steps, "grad_steps": self.grad_steps,
                         "episodes": self.episodes},
            "history": self.history.to_dict(),
            "rng": rng_state,
        }

    def weights_state(self) -> dict[str, Any]:
        """Only the online network with its layout: what :meth:`copy_weights_from` reads from a
        file, without the replay a full checkpoint carries (``torch.save`` it)."""
        return {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "spec": _spec_dict(self.spec),
                "structure": _structural(self.config), "online": self.online.state_dict()}

    def save_weights(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`weights_state` atomically."""
        with atomic_path(path) as tmp:
            torch.save(self.weights_state(), tmp)

    def save_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`state_dict` atomically (temporary file, fsync, ``os.replace``)."""
        with atomic_path(path) as tmp:
            torch.save(self.state_dict(), tmp)

    def load_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Restore a checkpoint written by :meth:`save_checkpoint`.

        Raises :class:`CheckpointMismatchError` naming the field when the checkpoint's
        resolution, action count, grid/pixel kind or buffer layout differ from this agent's;
        other hyperparameters are taken from this agent's config.
        """
        ckpt = _read_checkpoint(path)
        _check_compatible(self, ckpt["spec"], ckpt["structure"], str(path))
        self.online.load_state_dict(ckpt["online"])
        self.target.load_state_dict(ckpt["target"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.replay.load_state_dict(ckpt["replay"])
        counters = ckpt["counters"]
        self.env_steps = int(counters["env_steps"])
        self.grad_steps = int(counters["grad_steps"])
        self.episodes = int(counters["episodes"])
        self.history = EpisodeLog.from_dict(ckpt["history"])
        self.rng.bit_generator.state = ckpt["rng"]["numpy"]
        torch.set_rng_state(ckpt["rng"]["torch"])
        if "cuda" in ckpt["rng"] and self.device.type == "cuda":
            torch.cuda.set_rng_state(ckpt["rng"]["cuda"], self.device)


def _spec_dict(spec: ActionSpec) -> dict[str, Any]:
    return {"kind": spec.kind, "resolution": spec.resolution, "num_actions": spec.num_actions,
            "grid_size": spec.grid_size}


_STRUCTURAL_FIELDS = ("grid_hidden", "replay_capacity", "frames_per_transition", "priority_alpha",
                      "optimizer")
"""Config fields that shape the saved tensors; a checkpoint must agree on them."""


def _structural(config: DQNConfig) -> dict[str, Any]:
    return {name: getattr(config, name) for name in _STRUCTURAL_FIELDS}


def _read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        # Always to CPU: replay arrays and RNG states must be CPU tensors; module and optimiser
        # loading moves weights to the agent's device.
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        raise CheckpointError(f"checkpoint {path} could not be read: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not an FC-DQN checkpoint")
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path} has checkpoint version {ckpt.get('version')}, "
                              f"this code reads version {CHECKPOINT_VERSION}")
    return ckpt


def _check_compatible(agent: DQNAgent, spec: dict[str, Any], structure: dict[str, Any],
                      source: str) -> None:
    mine = _spec_dict(agent.spec)
    for key in ("kind", "resolution", "num_actions", "grid_size"):
        if spec.get(key) != mine[key]:
            raise CheckpointMismatchError(
                f"checkpoint {source} is incompatible: {key} is {spec.get(key)!r} there but "
                f"{mine[key]!r} here ({spec.get('kind')} {spec.get('resolution')} px, "
                f"{spec.get('num_actions')} actions vs {mine['kind']} {mine['resolution']} px, "
                f"{mine['num_actions']} actions)"
            )
    here = _structural(agent.config)
    for key in _STRUCTURAL_FIELDS:
        if structure.get(key) != here[key]:
            raise CheckpointMismatchError(
                f"checkpoint {source} is incompatible: config.{key} is {structure.get(key)!r} "
                f"there but {here[key]!r} here"
            )


# ---------------------------------------------------------------------------------- training
@dataclass(frozen=True)
class EpisodeStats:
    """What the training callback sees at the end of each episode.

    Attributes:
        episode: index of the finished episode (0-based).
        env_steps: env steps taken so far (all episodes).
        episode_return: undiscounted return of the episode.
        length: env steps in the episode.
        success: whether the episode reached the goal.
        epsilon: exploration rate used for the episode's last step.
        loss: the most recent update's loss (None before learning starts).
    """

    episode: int
    env_steps: int
    episode_return: float
    length: int
    success: bool
    epsilon: float
    loss: float | None


@dataclass
class DQNResult:
    """Outcome of :func:`train_dqn`.

    Attributes:
        agent: the trained agent (weights, replay, counters).
        history: per-episode returns, lengths, successes and end steps (whole run, including
            any part before a resume).
        env_steps: env steps taken in total.
        stopped_early: True when the callback asked to stop.
    """

    agent: DQNAgent
    history: EpisodeLog
    env_steps: int
    stopped_early: bool

    def success_rate(self, last: int = 50) -> float:
        """Fraction of the last ``last`` episodes that reached the goal (0 with none)."""
        return self.history.recent_success_rate(last)


def train_dqn(
    env: Any,
    config: DQNConfig,
    *,
    seed: int,
    steps: int,
    checkpoint_path: str | os.PathLike[str] | None = None,
    callback: Callable[[EpisodeStats], bool | None] | None = None,
    agent: DQNAgent | None = None,
) -> DQNResult:
    """Train an FC-DQN on ``env`` for ``steps`` env steps (the last episode is completed).

    Each episode ``e`` starts with ``env.reset(seed=episode_seed(seed, e))``, so a run is a
    function of ``seed`` alone and needs no env state in its checkpoints. With
    ``checkpoint_path``: an existing checkpoint there is loaded and the run continues from it;
    a checkpoint is written at the first episode end after every ``config.checkpoint_interval``
    steps and at the end. A resumed run ends exactly as an uninterrupted one.

    Args:
        env: a gymnasium env with the puck-world observation dict.
        config: hyperparameters.
        seed: run seed (network init, exploration, replay sampling, episode starts).
        steps: total env-step budget of the run (including steps before a resume).
        checkpoint_path: file to resume from / write to.
        callback: called with :class:`EpisodeStats` after every episode; returning True stops.
        agent: an agent to continue training (e.g. with copied weights); default: a fresh one.
    """
    if steps < 0:
        raise DQNError(f"steps must be >= 0, got {steps}")
    if agent is None:
        agent = DQNAgent.for_env(env, config, seed=seed)
    elif agent.config != config:
        # The optimiser and replay were built from the agent's config; silently swapping it
        # would leave them inconsistent.
        diff = [f.name for f in dataclasses.fields(config)
                if getattr(config, f.name) != getattr(agent.config, f.name)]
        raise DQNError(f"agent was built with a different config (fields {diff}); pass its config")
    if checkpoint_path is not None and Path(checkpoint_path).is_file():
        agent.load_checkpoint(checkpoint_path)
        log.info("resumed from %s at step %d", checkpoint_path, agent.env_steps)
    next_checkpoint = (agent.env_steps // config.checkpoint_interval + 1) * config.checkpoint_interval
    stopped = False
    while agent.env_steps < steps and not stopped:
        record = play_training_episode(env, agent, reset_seed=episode_seed(seed, agent.episodes))
        agent.history.add(record)
        stats = EpisodeStats(agent.episodes, agent.env_steps, record.reward, record.length, record.success,
                             agent.epsilon(), agent.last_loss)
        agent.episodes += 1
        if checkpoint_path is not None and (agent.env_steps >= next_checkpoint
                                            or agent.env_steps >= steps):
            agent.save_checkpoint(checkpoint_path)
            next_checkpoint = (agent.env_steps // config.checkpoint_interval + 1) * config.checkpoint_interval
        if callback is not None and callback(stats) is True:
            stopped = True
            if checkpoint_path is not None:
                agent.save_checkpoint(checkpoint_path)
    return DQNResult(agent, agent.history, agent.env_steps, stopped)


def play_training_episode(env: Any, agent: DQNAgent, *, reset_seed: int,
                          act: Callable[[dict[str, Any]], int] | None = None) -> EpisodeRecord:
    """One episode from ``env.reset(seed=reset_seed)`` in which every step goes through
    ``agent.observe`` (replay + learning on schedule).

    Actions come from ``act(obs)`` (default: the agent's scheduled epsilon-greedy policy), so
    scripted or option steps train the DQN like its own. The record's ``end_step`` is the
    agent's step count at the end.
    """
    return play_episode(env, act or agent.act, reset_seed=reset_seed, on_step=agent.observe_step,
                        end_step=lambda: agent.env_steps)


def evaluate(agent: DQNAgent, env: Any, *, episodes: int, seed: int, epsilon: float = 0.0,
             lockstep_envs: list[Any] | None = None) -> EpisodeLog:
    """``episodes`` epsilon-greedy episodes (success rate, mean return and length on the log).

    With ``lockstep_envs`` (copies of ``env``'s task) the episodes run in lockstep over them,
    one batched forward pass a step. Uses a separate generator for exploration so that
    evaluation leaves the agent's RNG (and hence a resumed training run) untouched.
    """
    saved = agent.rng
    agent.rng = np.random.default_rng(np.random.SeedSequence([seed, 2**31 - 1]))
    seeds = [episode_seed(seed, 1_000_000 + e) for e in range(episodes)]
    try:
        if lockstep_envs:
            return play_episodes_lockstep(list(lockstep_envs), lambda obs: agent.act_batch(obs, epsilon), seeds)
        log_ = EpisodeLog()
        for reset_seed in seeds:
            log_.add(play_episode(env, lambda obs: agent.act(obs, epsilon), reset_seed=reset_seed))
        return log_
    finally:
        agent.rng = saved
