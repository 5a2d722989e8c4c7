"""1-nearest-neighbour classifier over (state, action): the setting of the thesis's proof.

The metric on state-action pairs is Euclidean distance between flattened state features for
pairs with the *same* action, and infinite across actions; so a query ``(s, a)`` takes the label
of the closest stored state that was tried with action ``a``. In a finite MDP whose experience
covers every pair this is an exact lookup, which is what Theorem 3 needs. Exact matches are
found by sorted byte keys (fast); only the remaining queries go to a k-d tree. An action that
was never tried gets a uniform distribution (no evidence either way).
"""

from __future__ import annotations

import numpy as np
from sklearn.neighbors import NearestNeighbors

from abstraction.classifiers.base import StateActionClassifier, state_features
from abstraction.transitions import StateBatch


def _row_keys(x: np.ndarray) -> np.ndarray:
    """One opaque byte string per row, comparable with ``==`` and sortable."""
    x = np.ascontiguousarray(x)
    return x.view(np.dtype((np.void, x.dtype.itemsize * x.shape[1]))).ravel()


class NearestNeighborClassifier(StateActionClassifier):
    """1-NN over states, separately for every action."""

    def __init__(self, num_actions: int) -> None:
        super().__init__(num_actions)
        self._per_action: list[tuple[np.ndarray, np.ndarray, np.ndarray, NearestNeighbors | None]] = []

    def _fit(
        self, states: StateBatch, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int
    ) -> None:
        feats = state_features(states)
        self._per_action = []
        for a in range(self.num_actions):
            rows = np.flatnonzero(actions == a)
            f = feats[rows]
            keys = _row_keys(f)
            # Keep the first example of each distinct state: deterministic, and duplicates of a
            # pair share a label in OPI anyway (same state, action, reward and next state).
            uniq_keys, first = np.unique(keys, return_index=True)
            f_u = f[first]
            tree = NearestNeighbors(n_neighbors=1).fit(f_u) if len(f_u) else None
            self._per_action.append((uniq_keys, f_u, labels[rows][first], tree))

    def _predict_proba(self, states: StateBatch) -> np.ndarray:
        feats = state_features(states)
        n = len(feats)
        assert self.num_classes is not None
        out = np.zeros((n, self.num_actions, self.num_classes), dtype=np.float32)
        keys = _row_keys(feats) if n else np.zeros(0, dtype=np.void)
        for a, (uniq_keys, f_u, labs, tree) in enumerate(self._per_action):
            if tree is None:
                out[:, a, :] = 1.0 / self.num_classes
                continue
            pos = np.searchsorted(uniq_keys, keys)
            pos = np.minimum(pos, len(uniq_keys) - 1)
            exact = uniq_keys[pos] == keys
            pred = np.empty(n, dtype=np.int64)
            pred[exact] = labs[pos[exact]]
            miss = np.flatnonzero(~exact)
            if miss.size:
                idx = tree.kneighbors(feats[miss], return_distance=False)[:, 0]
                pred[miss] = labs[idx]
            out[np.arange(n), a, pred] = 1.0
        return out
