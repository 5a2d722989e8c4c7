"""A quotient-MDP agent: acts in the ground puck world through an OPI partition (thesis 3.2).

Each step the classifier g scores **every** action of the observation in one
``predict_proba`` call; :class:`~abstraction.quotient.QuotientPolicy` takes the block with the
highest quotient Q-value and samples one of its actions in proportion to g's confidence.

    agent = QuotientAgent.from_opi(result, transitions.rewards, gamma=0.9)
    stats = evaluate_quotient_agent(agent, env, episodes=50, seed=0)
    stats.success_rate, stats.mean_reward
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from abstraction.classifiers.base import StateActionClassifier
from abstraction.opi import OPIResult
from abstraction.quotient import QuotientError, QuotientMDP, QuotientPolicy, QuotientValues
from agents.episodes import EpisodeLog, play_episode, play_episodes_lockstep
from sim.heights import to_millimetres
from sim.seeding import episode_seed, make_rng

StepHook = Callable[[int, dict[str, Any], int, np.ndarray, np.ndarray], None]
"""``hook(step, obs, action, proba[A, K], q_map[A])`` called before every env step (e.g. a
recorder); ``q_map`` is the quotient Q-value of each action's predicted block."""


def obs_batch(observations: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Observations as a compact state batch (uint16 millimetres), as datasets store them."""
    return {
        "heightmap": to_millimetres(np.stack([o["heightmap"] for o in observations]), np.uint16),
        "holding": np.array([int(o["holding"]) for o in observations], dtype=np.int8),
    }


@dataclass
class QuotientAgent:
    """Acts greedily in a solved quotient MDP through classifier ``classifier``.

    Attributes:
        classifier: g, fitted by OPI on the final partition.
        quotient: the quotient MDP built from the partition.
        values: its value-iteration solution.
        confidence_threshold: predictions below this confidence are ignored (T_c).
        seed: seeds the sampling of an action within the chosen block.
        min_block_area: blocks a state predicts on fewer actions are ignored (1: the thesis).
        confidence_rule: OPI's T_c rule the partition was made with (``ours``, ``original``,
            ``original_exclude``; see :mod:`abstraction.opi`): the policy projects and acts by it.
        acting_rule: how an action of the chosen block is picked (:data:`abstraction.quotient.ACTING_RULES`).
        acting_confidence_rule: the T_c rule the policy chooses its block by (None: ``confidence_rule``;
            ``original`` under an ``ours`` partition: T_c projects and does not gate acting).
    """

    classifier: StateActionClassifier
    quotient: QuotientMDP
    values: QuotientValues
    confidence_threshold: float = 0.0
    seed: int = 0
    min_block_area: int = 1
    confidence_rule: str = "ours"
    acting_rule: str = "proportional"
    acting_confidence_rule: str | None = None
    policy: QuotientPolicy = field(init=False)
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.policy = QuotientPolicy(self.quotient, self.values, self.confidence_threshold, self.min_block_area,
                                     self.confidence_rule, self.acting_rule, self.acting_confidence_rule)
        self.rng = make_rng(self.seed)

    @classmethod
    def from_opi(cls, result: OPIResult, rewards: np.ndarray, *, gamma: float = 0.9,
                 confidence_threshold: float = 0.0, seed: int = 0, min_block_area: int = 1,
                 confidence_rule: str = "ours", acting_rule: str = "proportional",
                 acting_confidence_rule: str | None = None) -> "QuotientAgent":
        """Quotient of ``result`` (``rewards`` of the partitioned transitions), solved with ``gamma``."""
        quotient = QuotientMDP.from_opi(result, rewards)
        values = quotient.value_iteration(gamma)
        return cls(result.classifier, quotient, values, confidence_threshold, seed, min_block_area, confidence_rule,
                   acting_rule, acting_confidence_rule)

    def proba(self, obs: dict[str, Any]) -> np.ndarray:
        """``(A, K)`` block probabilities of every action of ``obs`` (one classifier call)."""
        return self.classifier.predict_proba(obs_batch([obs]))[0]

    def act_from_proba(self, proba: np.ndarray) -> int:
        """The quotient policy's action given ``proba[A, K]``."""
        return int(self.policy.act(proba[None], self.rng)[0])

    def act(self, obs: dict[str, Any]) -> int:
        """The quotient policy's action in ``obs``."""
        return self.act_from_proba(self.proba(obs))

    def act_batch(self, observations: list[dict[str, Any]]) -> list[int]:
        """The quotient policy's actions in several states: one classifier call for all."""
        proba = self.classifier.predict_proba(obs_batch(observations))
        return [int(a) for a in self.policy.act(proba, self.rng)]

    def action_q(self, proba: np.ndarray) -> np.ndarray:
        """Quotient Q-value of every action: ``Q'(predicted block)`` (a "Q-map", shape (A,))."""
        return self.values.block_q[proba.argmax(axis=-1)]


def evaluation_seeds(seed: int, episodes: int) -> list[int]:
    """Reset seeds of the ``episodes`` evaluation episodes of run ``seed`` (shared by every policy
    scored on them: the quotient policy and the reference policies)."""
    return [episode_seed(seed, 2_000_000 + e) for e in range(episodes)]


def evaluate_quotient_agent(agent: QuotientAgent, env: Any, *, episodes: int, seed: int,
                            hook: StepHook | None = None,
                            progress: Callable[[], None] | None = None,
                            lockstep_envs: list[Any] | None = None) -> EpisodeLog:
    """Run ``episodes`` episodes (reset seeds from ``seed``); ``hook`` sees every step.

    With ``lockstep_envs`` (copies of ``env``'s task) and no hook, the episodes run in lockstep
    over those envs with one classifier call per step for all of them (the same episodes, the
    same seeds; the within-block sampling draws in another order, so individual results differ
    from a sequential run). The log's :meth:`~agents.episodes.EpisodeLog.evaluation_summary` is
    the evaluation's JSON.
    """
    if episodes < 1:
        raise QuotientError(f"episodes must be >= 1, got {episodes}")
    agent.rng = make_rng(seed)
    seeds = evaluation_seeds(seed, episodes)
    if lockstep_envs and hook is None:
        log = play_episodes_lockstep(list(lockstep_envs), agent.act_batch, seeds)
        if progress is not None:
            for _ in range(episodes):
                progress()
        return log
    log = EpisodeLog()
    step = 0

    def policy(obs: dict[str, Any]) -> int:
        nonlocal step
        proba = agent.proba(obs)
        action = agent.act_from_proba(proba)
        if hook is not None:
            hook(step, obs, action, proba, agent.action_q(proba))
        step += 1
        return action

    for reset_seed in seeds:
        log.add(play_episode(env, policy, reset_seed=reset_seed))
        if progress is not None:
            progress()
    return log
