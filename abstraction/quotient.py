"""Quotient MDP (thesis Definition 7), value iteration, and acting in the ground MDP with it.

Abstract states are state blocks (each a *set* of state-action blocks, plus an absorbing
terminal block); the abstract actions of a state are the blocks in its set. Under an SSP
partition every pair of block b leads to the same state block, so the quotient's transition
and reward depend on b only: ``block_next[b]`` is the majority vote over b's transitions of
their next state's block, ``block_reward[b]`` the mean reward of b (all equal when the partition
is reward respecting). Consequently ``Q'(c, b) = R(b) + gamma * V'(block_next[b])`` for every
abstract state c containing b, and ``V'(c) = max_{b in c} Q'(b)``: one value per block.

Acting (:class:`QuotientPolicy`): the classifier scores every action of the state; each
confident admissible action is mapped to its predicted block; the block with the highest Q'
wins (ties: lowest id) and one of its actions is sampled in proportion to the classifier's
confidence. Because Q' depends on the block only, an *unseen* block set needs no special case
for choosing actions; only a state whose admissible predictions are all below T_c falls back
to a uniformly random admissible action. Under the original confidence rules
(``confidence_rule="original"`` or ``"original_exclude"``, :mod:`abstraction.opi`) the policy
acts as the original's ``QuotientMDPAgent`` with proportional selection: T_c is not applied, every
admissible action's argmax block competes. ``acting_confidence_rule`` acts by another rule than the
partition's: ``"original"`` under a partition made with ``"ours"`` keeps T_c for projecting a
state (:meth:`QuotientPolicy.abstract_states`) and drops it for choosing the block (beyond the
thesis). :meth:`QuotientPolicy.abstract_states` (for options) maps an
unseen block set to the known abstract state with the highest Jaccard similarity (ties: lowest
id), terminal states excluded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from abstraction.errors import AbstractionError
from abstraction.exact import MinimizationResult, _validate
from abstraction.opi import (
    ORIGINAL_RULES,
    OPIResult,
    block_sets,
    check_confidence_rule,
    confident_predictions,
)


QuotientError = AbstractionError
"""Inconsistent quotient inputs: an :class:`~abstraction.errors.AbstractionError`."""


@dataclass
class QuotientValues:
    """Solution of a quotient MDP: ``state_values[M]`` and ``block_q[K]`` (= Q'(., b))."""

    state_values: np.ndarray
    block_q: np.ndarray
    iterations: int


@dataclass
class QuotientMDP:
    """Deterministic quotient MDP over M abstract states and K blocks (abstract actions)."""

    membership: np.ndarray  # (M, K) bool: block k is an action of abstract state m
    terminal: np.ndarray  # (M,) bool
    block_next: np.ndarray  # (K,) int: abstract next state; -1 = no evidence (value 0 after)
    block_reward: np.ndarray  # (K,) float

    def __post_init__(self) -> None:
        m, k = self.membership.shape
        if self.terminal.shape != (m,):
            raise QuotientError(f"terminal has shape {self.terminal.shape}, expected ({m},)")
        if self.block_next.shape != (k,) or self.block_reward.shape != (k,):
            raise QuotientError(
                f"block_next {self.block_next.shape} / block_reward {self.block_reward.shape} "
                f"must both have shape ({k},)"
            )
        if np.any((self.block_next < -1) | (self.block_next >= m)):
            bad = int(self.block_next[(self.block_next < -1) | (self.block_next >= m)][0])
            raise QuotientError(f"block_next contains {bad}, not an abstract state in [0, {m})")

    @property
    def num_states(self) -> int:
        return len(self.membership)

    @property
    def num_blocks(self) -> int:
        return len(self.block_next)

    @classmethod
    def from_labels(
        cls,
        sa_labels: np.ndarray,
        num_blocks: int,
        rewards: np.ndarray,
        next_state_blocks: np.ndarray,
        membership: np.ndarray,
        terminal: np.ndarray,
    ) -> "QuotientMDP":
        """Build from labelled transitions (``next_state_blocks`` -1 = unknown, not voted)."""
        sa_labels = np.asarray(sa_labels, dtype=np.int64)
        nsb = np.asarray(next_state_blocks, dtype=np.int64)
        rewards = np.asarray(rewards, dtype=np.float64)
        if not (len(sa_labels) == len(nsb) == len(rewards)):
            raise QuotientError(
                f"lengths differ: {len(sa_labels)} labels, {len(rewards)} rewards, "
                f"{len(nsb)} next-state blocks"
            )
        m = len(membership)
        counts = np.bincount(sa_labels, minlength=num_blocks)
        block_reward = np.bincount(sa_labels, weights=rewards, minlength=num_blocks) / np.maximum(counts, 1)
        known = nsb >= 0
        votes = np.zeros((num_blocks, max(m, 1)), dtype=np.int64)
        np.add.at(votes, (sa_labels[known], nsb[known]), 1)
        block_next = np.where(votes.sum(axis=1) > 0, votes.argmax(axis=1), -1)  # majority vote
        return cls(np.asarray(membership, bool), np.asarray(terminal, bool), block_next, block_reward)

    @classmethod
    def from_opi(cls, result: OPIResult, rewards: np.ndarray) -> "QuotientMDP":
        """Quotient of an OPI partition (``rewards`` of the same transitions)."""
        return cls.from_labels(
            result.sa_labels,
            result.num_sa_blocks,
            rewards,
            result.next_state_blocks,
            result.membership,
            result.terminal,
        )

    @classmethod
    def from_minimization(
        cls,
        next_state: np.ndarray,
        reward: np.ndarray,
        result: MinimizationResult,
        terminal: np.ndarray | None = None,
    ) -> "QuotientMDP":
        """Quotient of a finite MDP under its exact minimisation (abstract states = state blocks)."""
        next_state, reward, term = _validate(next_state, reward, terminal)
        sa = result.sa_blocks
        adm = sa >= 0
        membership = np.zeros((result.num_state_blocks, result.num_sa_blocks), dtype=bool)
        membership[np.broadcast_to(result.state_blocks[:, None], sa.shape)[adm], sa[adm]] = True
        tmask = np.zeros(result.num_state_blocks, dtype=bool)
        tmask[result.state_blocks[term]] = True
        return cls.from_labels(
            sa[adm],
            result.num_sa_blocks,
            reward[adm],
            result.state_blocks[next_state[adm]],
            membership,
            tmask,
        )

    def value_iteration(
        self,
        gamma: float = 0.9,
        *,
        block_reward: np.ndarray | None = None,
        tol: float = 1e-10,
        max_iterations: int = 100_000,
    ) -> QuotientValues:
        """Optimal values; ``block_reward`` overrides R' (e.g. options' reach-a-state rewards)."""
        if not 0.0 <= gamma < 1.0:
            raise QuotientError(f"gamma must be in [0, 1), got {gamma}")
        r = self.block_reward if block_reward is None else np.asarray(block_reward, dtype=np.float64)
        if r.shape != (self.num_blocks,):
            raise QuotientError(f"block_reward has shape {r.shape}, expected ({self.num_blocks},)")
        has_next = self.block_next >= 0
        nxt = np.where(has_next, self.block_next, 0)
        live = ~self.terminal
        has_action = self.membership.any(axis=1)
        v = np.zeros(self.num_states)
        q = r.copy()
        for it in range(1, max_iterations + 1):
            q = r + gamma * np.where(has_next, v[nxt] if self.num_states else 0.0, 0.0)
            best = np.where(self.membership, q[None, :], -np.inf).max(axis=1, initial=-np.inf)
            new_v = np.where(live & has_action, best, 0.0)
            if np.max(np.abs(new_v - v), initial=0.0) < tol:
                v = new_v
                break
            v = new_v
        q = r + gamma * np.where(has_next, v[nxt] if self.num_states else 0.0, 0.0)
        return QuotientValues(v, q, it)


def finite_q_values(
    next_state: np.ndarray,
    reward: np.ndarray,
    gamma: float = 0.9,
    terminal: np.ndarray | None = None,
    *,
    tol: float = 1e-10,
    max_iterations: int = 100_000,
) -> np.ndarray:
    """Optimal ``Q[S, A]`` of a finite deterministic MDP (``nan`` where inadmissible/terminal)."""
    next_state, reward, term = _validate(next_state, reward, terminal)
    if not 0.0 <= gamma < 1.0:
        raise QuotientError(f"gamma must be in [0, 1), got {gamma}")
    adm = (next_state >= 0) & ~term[:, None]
    nxt = np.where(adm, next_state, 0)
    v = np.zeros(len(next_state))
    for _ in range(max_iterations):
        q = np.where(adm, reward + gamma * v[nxt], -np.inf)
        new_v = np.where(adm.any(axis=1), q.max(axis=1), 0.0)
        done = np.max(np.abs(new_v - v), initial=0.0) < tol
        v = new_v
        if done:
            break
    return np.where(adm, reward + gamma * v[nxt], np.nan)


ACTING_RULES = ("proportional", "most_confident", "region_centre", "neighbour_agreement", "deepest")
"""How the quotient policy picks an action of its chosen block: ``proportional`` samples the
block's (confident) actions in proportion to confidence (this project's rule); ``most_confident``
takes the most confident one (the original's default ``select_action``); ``region_centre``
(beyond the thesis; pixel actions) takes the pixel of the block's largest 4-connected region of
confident pixels nearest that region's centroid, so a few stray confident-and-wrong pixels are
never chosen; ``neighbour_agreement`` (beyond the thesis; pixel actions) samples, in proportion to
confidence, among the block's pixels whose 3 x 3 neighbourhood holds the most pixels of the same
block, so the action lies inside the block where g agrees with itself; ``deepest`` (beyond the
thesis; pixel actions) samples, in proportion to confidence, among the block's pixels farthest
(Euclidean, in pixels) from any pixel outside the block, so the action keeps away from the block's
boundary, where g's errors lie, on discs (a puck: its centre) and rings (a place beside a puck:
the middle of the ring) alike."""

PIXEL_RULES = ("region_centre", "neighbour_agreement", "deepest")
"""The acting rules that read the block's pixels as an image (pixel actions only)."""

NEIGHBOURHOOD = 3
"""Side in pixels of the window ``neighbour_agreement`` counts agreeing pixels in."""


class QuotientPolicy:
    """Acts in the ground MDP from classifier probabilities via a solved quotient MDP."""

    def __init__(
        self, quotient: QuotientMDP, values: QuotientValues, confidence_threshold: float = 0.0,
        min_block_area: int = 1, confidence_rule: str = "ours", acting_rule: str = "proportional",
        acting_confidence_rule: str | None = None,
    ) -> None:
        if acting_rule not in ACTING_RULES:
            raise QuotientError(f"acting_rule must be one of {ACTING_RULES}, got {acting_rule!r}")
        self.acting_rule = acting_rule
        if values.block_q.shape != (quotient.num_blocks,):
            raise QuotientError(
                f"values have {values.block_q.shape[0]} blocks, quotient has {quotient.num_blocks}"
            )
        if min_block_area < 1:
            raise QuotientError(f"min_block_area must be >= 1, got {min_block_area}")
        check_confidence_rule(confidence_rule)
        if acting_confidence_rule is not None:
            check_confidence_rule(acting_confidence_rule)
        self.quotient = quotient
        self.values = values
        self.confidence_threshold = confidence_threshold
        self.min_block_area = min_block_area
        self.confidence_rule = confidence_rule
        self.acting_confidence_rule = confidence_rule if acting_confidence_rule is None else acting_confidence_rule

    def _check(self, proba: np.ndarray, action_mask: np.ndarray | None) -> np.ndarray:
        proba = np.asarray(proba)
        if proba.ndim != 3 or proba.shape[2] != self.quotient.num_blocks:
            raise QuotientError(
                f"proba must have shape (N, A, {self.quotient.num_blocks}), got {proba.shape}"
            )
        n, a, _ = proba.shape
        mask = np.ones((n, a), dtype=bool) if action_mask is None else np.asarray(action_mask, bool)
        if mask.shape != (n, a):
            raise QuotientError(f"action_mask has shape {mask.shape}, expected {(n, a)}")
        return mask

    def act(
        self, proba: np.ndarray, rng: np.random.Generator, action_mask: np.ndarray | None = None
    ) -> np.ndarray:
        """One action per state from ``proba[N, A, K]`` (see the module docstring)."""
        mask = self._check(proba, action_mask)
        n, num_a, _ = proba.shape
        threshold = 0.0 if self.acting_confidence_rule in ORIGINAL_RULES else self.confidence_threshold
        pred, conf, valid, _ = confident_predictions(proba, mask, threshold, self.min_block_area)
        q_of_action = np.where(valid, self.values.block_q[pred], -np.inf)
        best_q = q_of_action.max(axis=1)
        # Lowest block id among the top-Q blocks, so ties are broken deterministically.
        best_block = np.where(valid & (q_of_action == best_q[:, None]), pred, np.iinfo(np.int64).max).min(axis=1)
        chosen = valid & (pred == best_block[:, None])
        weights = np.where(chosen, conf, 0.0).astype(np.float64)
        fallback = ~valid.any(axis=1)
        weights[fallback] = mask[fallback].astype(np.float64)
        empty = weights.sum(axis=1) <= 0  # no admissible action at all: any action
        weights[empty] = 1.0
        cum = np.cumsum(weights, axis=1)
        u = rng.random(n) * cum[:, -1]
        sampled = np.minimum((cum <= u[:, None]).sum(axis=1), num_a - 1).astype(np.int64)
        if self.acting_rule == "most_confident":
            return np.where(chosen.any(axis=1), np.where(chosen, conf, -1.0).argmax(axis=1), sampled).astype(np.int64)
        side = int(round(np.sqrt(num_a)))
        if self.acting_rule in PIXEL_RULES and side * side == num_a:
            for i in np.flatnonzero(chosen.any(axis=1)):
                block_pixels = chosen[i].reshape(side, side)
                if self.acting_rule == "region_centre":
                    sampled[i] = region_centre(block_pixels)
                elif self.acting_rule == "neighbour_agreement":
                    sampled[i] = agreeing_pixel(block_pixels, conf[i].reshape(side, side), rng)
                else:
                    sampled[i] = deepest_pixel(block_pixels, conf[i].reshape(side, side), rng)
        return sampled

    def abstract_states(self, proba: np.ndarray, action_mask: np.ndarray | None = None) -> np.ndarray:
        """Abstract state of each state: exact block-set match, else nearest by Jaccard."""
        mask = self._check(proba, action_mask)
        sets, _ = block_sets(proba, mask, self.confidence_threshold, min_block_area=self.min_block_area,
                             confidence_rule=self.confidence_rule)
        known = self.quotient.membership.astype(np.float64)
        inter = sets.astype(np.float64) @ known.T
        union = sets.sum(axis=1)[:, None] + known.sum(axis=1)[None, :] - inter
        sim = np.where(union > 0, inter / np.maximum(union, 1), 1.0)
        sim[:, self.quotient.terminal] = -1.0
        return sim.argmax(axis=1).astype(np.int64)


def region_centre(pixels: np.ndarray) -> int:
    """The row-major index of the pixel of ``pixels`` (R, R) bool's largest 4-connected region
    nearest that region's centroid (ties: the first)."""
    from scipy import ndimage

    labels, count = ndimage.label(pixels)
    if count == 0:
        raise QuotientError("region_centre needs at least one pixel")
    sizes = np.bincount(labels.ravel())[1:]
    rows, cols = np.nonzero(labels == 1 + int(sizes.argmax()))
    d2 = (rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2
    k = int(d2.argmin())
    return int(rows[k] * pixels.shape[1] + cols[k])


def agreeing_pixel(pixels: np.ndarray, confidence: np.ndarray, rng: np.random.Generator,
                   window: int = NEIGHBOURHOOD) -> int:
    """The row-major index of a pixel of ``pixels`` (R, R) bool whose ``window`` x ``window``
    neighbourhood holds the most pixels of ``pixels``, drawn among those in proportion to
    ``confidence`` (R, R)."""
    from scipy import ndimage

    if not pixels.any():
        raise QuotientError("agreeing_pixel needs at least one pixel")
    counts = ndimage.uniform_filter(pixels.astype(np.float64), size=window, mode="constant") * window * window
    counts = np.where(pixels, np.rint(counts), -1.0)
    best = counts == counts.max()
    return _draw_by_confidence(best, confidence, rng)


def deepest_pixel(pixels: np.ndarray, confidence: np.ndarray, rng: np.random.Generator) -> int:
    """The row-major index of a pixel of ``pixels`` (R, R) bool at the largest Euclidean distance
    [px] from every pixel outside ``pixels`` (beyond the image's edge counts as outside), drawn
    among the deepest in proportion to ``confidence`` (R, R)."""
    from scipy import ndimage

    if not pixels.any():
        raise QuotientError("deepest_pixel needs at least one pixel")
    depth = ndimage.distance_transform_edt(np.pad(pixels, 1))[1:-1, 1:-1]
    best = pixels & (depth == depth.max())
    return _draw_by_confidence(best, confidence, rng)


def _draw_by_confidence(candidates: np.ndarray, confidence: np.ndarray, rng: np.random.Generator) -> int:
    """The row-major index of one of ``candidates`` (R, R) bool, drawn in proportion to
    ``confidence`` (R, R; uniformly where none of them has any)."""
    weights = np.where(candidates, np.maximum(confidence, 0.0), 0.0).ravel()
    if weights.sum() <= 0:
        weights = candidates.ravel().astype(np.float64)
    return int(rng.choice(weights.size, p=weights / weights.sum()))
