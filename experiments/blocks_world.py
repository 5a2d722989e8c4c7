"""Thesis 4.2 blocks-world experiment (Figure 4.3): OPI with a decision tree on growing experience."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from abstraction.classifiers.tree import TreeClassifier
from abstraction.opi import OPIConfig, online_partition_iteration
from abstraction.quotient import QuotientMDP, QuotientPolicy
from abstraction.transitions import Transitions
from envs.blocks_world import NUM_ACTIONS, NUM_POSITIONS, BlocksWorldEnv, BlocksWorldError


def action_features() -> np.ndarray:
    """``(16, 10)`` features of each move for a classifier: source, target, and both one-hot."""
    src, dst = np.divmod(np.arange(NUM_ACTIONS), NUM_POSITIONS)
    eye = np.eye(NUM_POSITIONS)
    return np.concatenate([src[:, None], dst[:, None], eye[src], eye[dst]], axis=1).astype(np.float32)


# ---------------------------------------------------------------------- thesis 4.2 experiment
@dataclass(frozen=True)
class TrialConfig:
    """One run of the thesis's blocks-world experiment (Figure 4.3).

    Act uniformly at random until the first rebuild; every ``rebuild_every`` steps run OPI with a
    decision tree on all experience so far, rebuild the quotient MDP and act with its policy
    (epsilon-greedy, so experience keeps covering the state-action space).
    """

    steps: int = 15_000
    rebuild_every: int = 3_000
    epsilon: float = 0.1
    gamma: float = 0.95
    max_blocks: int = 100
    failure_prob: float = 0.0
    dedupe: bool = True

    def __post_init__(self) -> None:
        if self.steps < 1 or self.rebuild_every < 1:
            raise BlocksWorldError(f"steps and rebuild_every must be >= 1, got {self.steps}, {self.rebuild_every}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise BlocksWorldError(f"epsilon must be in [0, 1], got {self.epsilon}")


@dataclass
class TrialResult:
    rewards: np.ndarray  # (steps,) reward of every time step
    num_sa_blocks: list[int]  # at each rebuild
    optimal_reward_per_step: float


def run_trial(task: int, config: TrialConfig, seed: int) -> TrialResult:
    """Run one task for ``config.steps`` time steps (see :class:`TrialConfig`)."""
    rng = np.random.default_rng(seed)
    env = BlocksWorldEnv(task, failure_prob=config.failure_prob)
    mdp = env.mdp
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    s_idx = np.empty(config.steps, dtype=np.int64)
    acts = np.empty(config.steps, dtype=np.int64)
    rews = np.empty(config.steps, dtype=np.float64)
    n_idx = np.empty(config.steps, dtype=np.int64)
    dones = np.empty(config.steps, dtype=bool)
    policy: QuotientPolicy | None = None
    policy_actions: np.ndarray | None = None  # per-state action distribution cache
    blocks: list[int] = []
    for t in range(config.steps):
        s = env.state_index
        if policy_actions is None or rng.random() < config.epsilon:
            a = int(rng.integers(NUM_ACTIONS))
        else:
            a = int(policy.act(policy_actions[s : s + 1], rng)[0])
        _, r, terminated, _, info = env.step(a)
        s_idx[t], acts[t], rews[t], n_idx[t], dones[t] = s, a, r, info["state_index"], terminated
        if terminated:
            env.reset()
        if (t + 1) % config.rebuild_every == 0 and t + 1 < config.steps:
            rows = np.stack([s_idx[: t + 1], acts[: t + 1], rews[: t + 1], n_idx[: t + 1], dones[: t + 1]], axis=1)
            if config.dedupe:  # identical transitions carry no new information for a tree
                rows = np.unique(rows, axis=0)
            si, ai, ni = (rows[:, k].astype(np.int64) for k in (0, 1, 3))
            data = Transitions(mdp.features[si], ai, rows[:, 2], mdp.features[ni], rows[:, 4] > 0)
            result = online_partition_iteration(
                data, TreeClassifier(NUM_ACTIONS), OPIConfig(max_blocks=config.max_blocks, seed=seed)
            )
            quotient = QuotientMDP.from_opi(result, data.rewards)
            policy = QuotientPolicy(quotient, quotient.value_iteration(config.gamma))
            # The world is finite: scoring all 120 observations once per rebuild is the same as
            # scoring each visited state, and far cheaper than a classifier call per step.
            policy_actions = result.classifier.predict_proba(mdp.features)
            blocks.append(result.num_sa_blocks)
    return TrialResult(rews, blocks, mdp.optimal_reward_per_step(config.failure_prob))
