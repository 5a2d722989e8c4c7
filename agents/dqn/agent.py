"""The FC-DQN agent: epsilon-greedy acting, prioritized replay, and the TD update.

Learning: Huber loss weighted by importance weights, target network copied every
``target_update_interval`` env steps, optional double DQN, epsilon linear from
``epsilon_start`` to ``epsilon_end`` over ``exploration_steps`` env steps, beta linear from
``beta_start`` to 1 over ``beta_anneal_steps``. By default time-limit truncation bootstraps
and only goal termination is absorbing (``timeout_terminal`` makes timeouts absorbing too).

The network is :mod:`agents.dqn.network`, the checkpoint format :mod:`agents.dqn.checkpoint`
(the agent's ``save_checkpoint`` / ``load_checkpoint`` / ``copy_weights_from`` go through it),
the training loop :mod:`agents.dqn.train`.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from abstraction.compute import ComputeError, autocast, resolve_device, resolve_precision
from abstraction.optim import make_optimizer
from agents.dqn import checkpoint
from agents.dqn.config import DQNConfig, DQNError
from agents.dqn.branch_network import BranchQNetwork
from agents.dqn.network import ActionSpec, FCQNetwork
from agents.episodes import EpisodeLog
from agents.replay import PrioritizedReplay
from sim.heights import to_millimetres


def q_network(spec: ActionSpec, config: DQNConfig, init: str = "default") -> nn.Module:
    """The network ``config`` asks for, initialised with ``init``: the original grid DQN's
    :class:`BranchQNetwork` for ``grid_network='branch'``, else :class:`FCQNetwork`."""
    if config.grid_network == "branch":
        return BranchQNetwork(spec, config.height_scale, init)
    return FCQNetwork(spec, config.height_scale, config.grid_hidden, init)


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
            self.online = q_network(spec, config, config.init)
        self.online.to(self.device, memory_format=torch.channels_last)
        self.target = q_network(spec, config).to(self.device, memory_format=torch.channels_last)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = make_optimizer(self.online.parameters(), config.optimizer, config.learning_rate,
                                        momentum=config.momentum, weight_decay=config.weight_decay,
                                        fused_adam=config.fused_adam)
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
        self.spent_before: dict[str, float] | None = {"core_s": 0.0, "wall_s": 0.0}
        """CPU and wall-clock seconds [s] the sessions before this one spent on this agent, as its
        checkpoint said (zeros for a new agent; None when restored from a checkpoint that did not say)."""
        self.restart_clock()

    def restart_clock(self) -> None:
        """Start this session's part of :meth:`spent_seconds` now (at creation and on a restore)."""
        self._clock = (time.process_time(), time.perf_counter())

    def spent_seconds(self) -> dict[str, float] | None:
        """``{"core_s", "wall_s"}`` spent on this agent so far [s], over every session its
        checkpoints carried it through (this process's CPU time since the agent was made or
        restored, plus :attr:`spent_before`); None where an earlier session's part is not known."""
        if self.spent_before is None:
            return None
        return {"core_s": self.spent_before["core_s"] + time.process_time() - self._clock[0],
                "wall_s": self.spent_before["wall_s"] + time.perf_counter() - self._clock[1]}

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
        """Epsilon-greedy action (``epsilon`` None: the scheduled value).

        The greedy action is the argmax of ``q + U[0, tie_break_noise)``: with the noise (the
        thesis presets) near-ties break at random; without it (the default) ties go to the first.
        """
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
                terminated: bool, truncated: bool = False, store: bool = True) -> float | None:
        """Store a transition (unless ``store`` is False), count one env step, and learn / sync
        on schedule.

        Use this for every env step the agent should count (its own and option steps).
        Returns the loss of the update made at this step, or None.
        """
        if store:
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

    # ------------------------------------------------------------------ transfer and checkpoints
    def copy_weights_from(self, other: DQNAgent | dict[str, Any] | str | os.PathLike[str]) -> None:
        """Load online (and target) weights from another agent, a :meth:`weights_state`, or a
        checkpoint or weights file.

        Optimiser, replay and counters are left as they are (the 'shared weights' baseline), so
        only the network's layout must agree (a source trained with a smaller replay is fine).
        Raises :class:`CheckpointMismatchError` when the layouts differ.
        """
        if isinstance(other, DQNAgent):
            checkpoint.check_compatible(self, checkpoint.spec_dict(other.spec),
                                        checkpoint.structural(other.config), "agent", checkpoint.NETWORK_FIELDS)
            state = other.online.state_dict()
        elif isinstance(other, dict):  # a weights_state() already in memory
            checkpoint.check_compatible(self, other["spec"], other["structure"], "weights", checkpoint.NETWORK_FIELDS)
            state = other["online"]
        else:
            ckpt = checkpoint.read(other)
            checkpoint.check_compatible(self, ckpt["spec"], ckpt["structure"], str(other), checkpoint.NETWORK_FIELDS)
            state = ckpt["online"]
        self.online.load_state_dict(state)
        self.sync_target()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly (networks, optimiser, replay, counters, RNGs)."""
        return checkpoint.agent_state(self)

    def weights_state(self) -> dict[str, Any]:
        """Only the online network with its layout: what :meth:`copy_weights_from` reads from a
        file, without the replay a full checkpoint carries (``torch.save`` it)."""
        return checkpoint.weights_state(self)

    def save_weights(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`weights_state` atomically."""
        checkpoint.save(self.weights_state(), path)

    def save_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`state_dict` atomically (temporary file, fsync, ``os.replace``)."""
        checkpoint.save(self.state_dict(), path)

    def load_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Restore a checkpoint written by :meth:`save_checkpoint`.

        Raises :class:`CheckpointMismatchError` naming the field when the checkpoint's
        resolution, action count, grid/pixel kind or buffer layout differ from this agent's;
        other hyperparameters are taken from this agent's config.
        """
        checkpoint.restore(self, checkpoint.read(path), str(path))
