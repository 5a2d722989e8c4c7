"""Beyond the thesis: merging state-action blocks that g cannot tell apart.

OPI (:mod:`abstraction.opi`) only ever splits. When a projection is noisy -- the same kind of
next state projects to two state blocks, say because T_c drops a prediction in one and keeps it
in the other -- a split can put *the same world transitions* in two blocks. g, trained on those
labels, then cannot tell the two apart: its probability mass is shared between them, so fewer of
its predictions reach T_c, more keys fragment, and the partition runs to ``max_blocks`` with
duplicates (traced in ``benchmarks/results/opi_trace/stack_s4_100_0.9_scripted_epsilon_0.2.json``).

:func:`merge_confused_blocks` is the repair: score g on (a sample of) each block's own pairs and
merge two blocks of the same reward (blocks of different rewards never merge) when g tells them
apart little better than chance: their pairwise balanced accuracy is below ``max_pair_accuracy``
(0.75 by default, halfway from chance to perfect). Blocks g cannot tell apart are, to g, one
block; no projection could show the difference. A genuine block that
g merely finds hard is re-split by the next iteration if its next states really differ, so OPI
stops when a merge brings back a partition it has seen.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from abstraction.classifiers.base import StateActionClassifier
from abstraction.errors import AbstractionError
from abstraction.transitions import StateBatch, take_states


def confusion_counts(classifier: StateActionClassifier, states: StateBatch, actions: np.ndarray,
                     labels: np.ndarray, num_blocks: int, *, per_block: int = 256, batch_size: int = 256,
                     seed: int = 0) -> np.ndarray:
    """``C[b, j]``: how many of (at most ``per_block``, drawn with ``seed``) pairs of block b g
    predicts as block j (argmax of its probabilities at the pair's action)."""
    rng = np.random.default_rng(seed)
    picked = []
    for b in range(num_blocks):
        members = np.flatnonzero(labels == b)
        if len(members) > per_block:
            members = rng.choice(members, per_block, replace=False)
        picked.append(members)
    idx = np.sort(np.concatenate(picked)) if picked else np.zeros(0, dtype=np.int64)
    counts = np.zeros((num_blocks, num_blocks), dtype=np.int64)
    for start in range(0, len(idx), batch_size):
        rows = idx[start : start + batch_size]
        proba = classifier.predict_proba(take_states(states, rows))  # (B, A, K)
        pred = proba[np.arange(len(rows)), np.asarray(actions)[rows]].argmax(axis=-1)
        np.add.at(counts, (labels[rows], pred), 1)
    return counts


def pair_accuracy(counts: np.ndarray) -> np.ndarray:
    """``acc[b, j]``: g's balanced accuracy at telling blocks b and j apart, from confusion
    ``counts``: the mean over the two of the share of its pairs predicted as itself among those
    predicted as b or j (0.5 is chance, 1 perfect; NaN where a block has no such pair)."""
    counts = np.asarray(counts, dtype=np.float64)
    own = np.diag(counts)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = own / (own + counts)  # recall[b, j] of b against j
        acc = (recall + recall.T) / 2
    np.fill_diagonal(acc, 1.0)
    return acc


def merge_map(counts: np.ndarray, block_rewards: np.ndarray, max_pair_accuracy: float = 0.75) -> np.ndarray:
    """``target[b]``: the block b merges into (itself where it stays), from confusion ``counts``.

    Two blocks of the same reward merge when g tells them apart with a balanced accuracy below
    ``max_pair_accuracy`` (:func:`pair_accuracy`); merges chain (b ~ j ~ l is one block), and a
    group keeps its smallest id."""
    k = len(counts)
    acc = pair_accuracy(counts)
    rewards = np.asarray(block_rewards)
    same = (rewards[:, None] == rewards[None, :]) & (acc < max_pair_accuracy)  # NaN compares False
    _, group = connected_components(csr_matrix(same), directed=False)
    smallest = np.full(k, k, dtype=np.int64)
    np.minimum.at(smallest, group, np.arange(k))
    return smallest[group]


def merge_confused_blocks(classifier: StateActionClassifier, states: StateBatch, actions: np.ndarray,
                          labels: np.ndarray, num_blocks: int, reward_labels: np.ndarray, *,
                          max_pair_accuracy: float = 0.75, per_block: int = 256, batch_size: int = 256,
                          seed: int = 0) -> tuple[np.ndarray, int]:
    """Merge the same-reward blocks g confuses (see the module docstring).

    ``labels[N]`` are the transitions' blocks (ids ``0..num_blocks-1``, every id used),
    ``reward_labels[N]`` their reward classes; g must be fitted on ``labels``. Returns the new
    labels, renumbered ``0..k-1`` keeping the order of the surviving ids, and k (``num_blocks``
    when nothing merges)."""
    labels = np.asarray(labels, dtype=np.int64)
    reward_labels = np.asarray(reward_labels, dtype=np.int64)
    present, first = np.unique(labels, return_index=True)
    if not np.array_equal(present, np.arange(num_blocks)):
        raise AbstractionError(f"labels must use every block id 0..{num_blocks - 1}, got ids {present.tolist()}")
    block_rewards = reward_labels[first]
    counts = confusion_counts(classifier, states, actions, labels, num_blocks, per_block=per_block,
                              batch_size=batch_size, seed=seed)
    target = merge_map(counts, block_rewards, max_pair_accuracy)
    if (target == np.arange(num_blocks)).all():
        return labels, num_blocks
    survivors, renumbered = np.unique(target, return_inverse=True)
    return renumbered.ravel()[labels].astype(np.int64), len(survivors)
