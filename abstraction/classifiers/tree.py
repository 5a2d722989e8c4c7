"""Decision-tree classifier g (scikit-learn), as used for the blocks world (thesis 4.2).

Input rows are ``[state features, action encoding]``; the action is one-hot by default (lets the
tree test "is the action k" in one split), a single integer column, or the rows of a given
``(num_actions, F)`` feature table (e.g. source and target position of a blocks-world move,
which lets the tree generalise across actions). Scoring all actions of N
states is one ``predict_proba`` over ``N * num_actions`` rows. Classes the tree never saw get
probability 0 (sklearn only reports the classes present in the training labels).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from sklearn.tree import DecisionTreeClassifier

from abstraction.classifiers.base import ClassifierError, StateActionClassifier, state_features
from abstraction.transitions import StateBatch


class TreeClassifier(StateActionClassifier):
    """``DecisionTreeClassifier`` on concatenated state features and action encoding."""

    def __init__(
        self,
        num_actions: int,
        action_encoding: Literal["onehot", "integer"] | np.ndarray = "onehot",
        **tree_kwargs: Any,
    ) -> None:
        super().__init__(num_actions)
        if isinstance(action_encoding, str):
            if action_encoding not in ("onehot", "integer"):
                raise ClassifierError(
                    f"action_encoding must be 'onehot', 'integer' or an (A, F) array, "
                    f"got {action_encoding!r}"
                )
            table = (
                np.eye(num_actions, dtype=np.float32)
                if action_encoding == "onehot"
                else np.arange(num_actions, dtype=np.float32)[:, None]
            )
        else:
            table = np.asarray(action_encoding, dtype=np.float32)
            if table.ndim != 2 or table.shape[0] != num_actions:
                raise ClassifierError(
                    f"an action_encoding table must have shape ({num_actions}, F), got {table.shape}"
                )
        self.action_encoding = action_encoding
        self._action_table = table
        self.tree_kwargs = tree_kwargs
        self._tree: DecisionTreeClassifier | None = None

    def _rows(self, feats: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return np.concatenate([feats, self._action_table[actions]], axis=1)

    def _fit(
        self, states: StateBatch, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int
    ) -> None:
        self._tree = DecisionTreeClassifier(random_state=seed, **self.tree_kwargs)
        self._tree.fit(self._rows(state_features(states), actions), labels)

    def _predict_proba(self, states: StateBatch) -> np.ndarray:
        assert self._tree is not None and self.num_classes is not None
        feats = state_features(states)
        n, na = len(feats), self.num_actions
        rows = self._rows(np.repeat(feats, na, axis=0), np.tile(np.arange(na), n))
        p = self._tree.predict_proba(rows).astype(np.float32)
        out = np.zeros((n * na, self.num_classes), dtype=np.float32)
        out[:, self._tree.classes_.astype(np.int64)] = p
        return out.reshape(n, na, self.num_classes)
