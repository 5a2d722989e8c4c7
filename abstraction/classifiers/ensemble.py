"""A small ensemble of classifiers g voting by averaged probabilities (beyond the thesis, issue 17).

Each member is trained on the same pairs from its own seed (``seed + i``: other initial weights,
batches and held-out split), and :meth:`EnsembleClassifier.predict_proba` returns the mean of the
members' calibrated probabilities. A confident-and-wrong pixel of one member is then only
confident if the others agree, which is what OPI's projection (T_c) and the quotient policy's
acting rules act on. The cost is ``len(members)`` fits and forward passes.
"""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator, Sequence

import numpy as np

from abstraction.classifiers.base import ClassifierError, StateActionClassifier
from abstraction.transitions import StateBatch


class EnsembleClassifier(StateActionClassifier):
    """Mean of ``members``' probabilities; every member must score the same actions."""

    def __init__(self, members: Sequence[StateActionClassifier]) -> None:
        members = list(members)
        if len(members) < 1:
            raise ClassifierError("an ensemble needs at least one member")
        sizes = {m.num_actions for m in members}
        if len(sizes) != 1:
            raise ClassifierError(f"ensemble members score different action counts: {sorted(sizes)}")
        super().__init__(sizes.pop())
        self.members = members

    @classmethod
    def of(cls, build: Callable[[], StateActionClassifier], size: int) -> "EnsembleClassifier":
        """``size`` members, each a fresh ``build()``."""
        if int(size) < 1:
            raise ClassifierError(f"ensemble size must be >= 1, got {size}")
        return cls([build() for _ in range(int(size))])

    def _fit(self, states: StateBatch, actions: np.ndarray, labels: np.ndarray, num_classes: int, *,
             seed: int) -> None:
        for i, member in enumerate(self.members):
            # Members fit from their own seeds, so their fits have distinct keys and share a stem.
            progress = self.fit_progress
            with member.resumable_fits(*progress) if progress is not None else contextlib.nullcontext():
                member.fit(states, actions, labels, num_classes, seed=seed + i)

    def _predict_proba(self, states: StateBatch) -> np.ndarray:
        total = self.members[0].predict_proba(states).astype(np.float64)
        for member in self.members[1:]:
            total += member.predict_proba(states)
        return (total / len(self.members)).astype(np.float32)

    @contextlib.contextmanager
    def inference_precision(self, precision: str | None) -> Iterator[None]:
        with contextlib.ExitStack() as stack:
            for member in self.members:
                stack.enter_context(member.inference_precision(precision))
            yield
