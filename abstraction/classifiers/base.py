"""The one interface for state-action block classifiers g (thesis Algorithm 4).

A classifier maps a *state* and an action to a distribution over state-action blocks. States
are whatever :class:`abstraction.transitions.Transitions` stores: one array ``(N, ...)`` or a
dict of equal-length arrays (for pucks ``{'heightmap': (N, R, R), 'holding': (N,)}``).

``predict_proba(states)`` scores **every** action of each state in one call and returns
``(N, num_actions, num_classes)`` probabilities -- a fully-convolutional net does that in one
forward pass, a tree in one batched ``predict_proba`` over ``N * num_actions`` rows. OPI's
state projection and the quotient policy only ever use this batched form.

Subclasses (the torch CNN/DRN included) implement :meth:`_fit` and :meth:`_predict_proba`;
the public methods validate inputs, record ``num_classes`` and raise :class:`NotFittedError`.
"""

from __future__ import annotations

import contextlib
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np

from abstraction.errors import AbstractionError
from abstraction.partition import LabelOutOfRangeError
from abstraction.transitions import LengthMismatchError, StateBatch, num_states
from sim.errors import UsageError


ClassifierError = AbstractionError
"""Bad input to a classifier: an :class:`~abstraction.errors.AbstractionError`."""

ActionOutOfRangeError = AbstractionError
"""An action index outside ``[0, num_actions)``: an :class:`~abstraction.errors.AbstractionError`."""

NotFittedError = UsageError
"""``predict_proba`` called before ``fit``: a :class:`~sim.errors.UsageError`."""


def state_features(states: StateBatch) -> np.ndarray:
    """Flatten a state batch to ``(N, F)`` float32 features (dict entries in sorted key order)."""
    if isinstance(states, Mapping):
        n = num_states(states)
        parts = [np.asarray(states[k]).reshape(n, -1) for k in sorted(states)]
        return np.concatenate(parts, axis=1).astype(np.float32, copy=False)
    arr = np.asarray(states)
    return arr.reshape(len(arr), -1).astype(np.float32, copy=False)


def label_prior(labels: np.ndarray, num_classes: int) -> np.ndarray:
    """``(num_classes,)`` float64 frequencies of ``labels`` (each class's share of the pairs)."""
    counts = np.bincount(np.asarray(labels, dtype=np.int64), minlength=num_classes).astype(np.float64)
    return counts / max(counts.sum(), 1.0)


def correct_for_prior(proba: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Probabilities of a classifier trained on class-balanced batches, moved to the class
    frequencies ``prior`` of its data: ``p'(k) = p(k) prior(k) / sum_j p(j) prior(j)``.

    Balanced batches make the network estimate ``p(k | x) / prior(k)`` up to a constant (every
    class drawn equally often), so a rare block is predicted wherever a pixel is ambiguous; this
    undoes that (Saerens et al. 2002, "Adjusting the outputs of a classifier to new a priori
    probabilities"). A uniform prior leaves ``proba`` as it is; a class of prior 0 gets 0.
    Computed in float64, returned as ``proba``'s dtype."""
    p = np.asarray(proba, dtype=np.float64) * np.asarray(prior, dtype=np.float64)
    total = p.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(total > 0, p / np.where(total > 0, total, 1.0), np.asarray(proba, np.float64))
    return out.astype(np.asarray(proba).dtype, copy=False)


class StateActionClassifier(ABC):
    """Classifier g over (state, action) pairs into ``num_classes`` state-action blocks."""

    num_actions: int
    num_classes: int | None
    class_prior: np.ndarray | None = None
    """Block frequencies of the last fit's labels (:func:`label_prior`); None before a fit."""
    prior_correction: bool = False
    """Beyond the thesis: :meth:`predict_proba` returns probabilities under ``class_prior``
    (:func:`correct_for_prior`) instead of the balanced training's; one rule for OPI's projection,
    the quotient policy and the options, since all of them read g through ``predict_proba``."""

    def __init__(self, num_actions: int) -> None:
        if int(num_actions) < 1:
            raise ClassifierError(f"num_actions must be >= 1, got {num_actions}")
        self.num_actions = int(num_actions)
        self.num_classes = None

    @property
    def is_fitted(self) -> bool:
        return self.num_classes is not None

    def fit(
        self,
        states: StateBatch,
        actions: np.ndarray,
        labels: np.ndarray,
        num_classes: int,
        *,
        seed: int = 0,
    ) -> None:
        """Train on pairs ``(states[i], actions[i]) -> labels[i]`` (labels in ``[0, num_classes)``).

        Refitting replaces the previous model (OPI refits every iteration with more classes).
        """
        actions, labels = self.check_fit_inputs(states, actions, labels, num_classes)
        self._fit(states, actions, labels, int(num_classes), seed=seed)
        self.num_classes = int(num_classes)
        self.class_prior = label_prior(labels, int(num_classes))

    def predict_proba(self, states: StateBatch) -> np.ndarray:
        """``(N, num_actions, num_classes)`` probabilities; each ``[i, a, :]`` sums to 1."""
        if not self.is_fitted:
            raise NotFittedError(
                f"{type(self).__name__}.predict_proba called before fit; train it first"
            )
        num_states(states)
        proba = self._predict_proba(states)
        if not self.prior_correction:
            return proba
        prior = getattr(self, "class_prior", None)
        if prior is None or len(prior) != self.num_classes:
            raise ClassifierError(
                f"{type(self).__name__} has prior_correction on but no class prior for its "
                f"{self.num_classes} classes (fitted before priors were kept); set class_prior "
                f"with label_prior(labels, num_classes) of its fit's labels"
            )
        return correct_for_prior(proba, prior)

    @contextlib.contextmanager
    def inference_precision(self, precision: str | None) -> Iterator[None]:
        """Run the ``predict_proba`` calls of a block in ``precision`` (``"fp32"``, ``"bf16"``,
        ``"auto"``; None: unchanged). Classifiers without a numeric precision (tree, nearest
        neighbour) ignore it; the torch ones override it (:class:`~abstraction.classifiers.
        training.TorchClassifier`)."""
        yield

    @contextlib.contextmanager
    def resumable_fits(self, stem: str | os.PathLike[str], every_seconds: float = 60.0,
                       cache: str | os.PathLike[str] | None = None) -> Iterator[None]:
        """Inside the block, fits save their progress to files named ``{stem}.fit-<key>`` every
        ``every_seconds`` and a fit that finds its own file resumes from it; with ``cache`` (a
        folder) finished fits are kept there and a fit with the key of one kept takes it instead
        of training (:mod:`abstraction.classifiers.fit_checkpoint`). The setting is
        :attr:`fit_progress`: the torch classifiers and the ensemble read it; classifiers whose
        fits are quick (tree, nearest neighbour) ignore it."""
        before = self.fit_progress
        self._fit_progress = (Path(stem), float(every_seconds), None if cache is None else Path(cache))
        try:
            yield
        finally:
            self._fit_progress = before

    @property
    def fit_progress(self) -> tuple[Path, float, Path | None] | None:
        """``(stem, every_seconds, cache)`` of the enclosing :meth:`resumable_fits` block (the
        fields of :class:`~abstraction.classifiers.fit_checkpoint.FitCheckpointing`); None outside."""
        return getattr(self, "_fit_progress", None)

    def __getstate__(self) -> dict[str, object]:
        # Where this process saves fit progress is not part of the fitted classifier.
        state = self.__dict__.copy()
        state.pop("_fit_progress", None)
        return state

    def predict(self, states: StateBatch, actions: np.ndarray) -> np.ndarray:
        """Most likely block of each given pair (convenience; scores all actions internally)."""
        actions = np.asarray(actions, dtype=np.int64)
        proba = self.predict_proba(states)
        return proba[np.arange(len(actions)), actions].argmax(axis=-1)

    # ------------------------------------------------------------------ for subclasses
    @abstractmethod
    def _fit(
        self, states: StateBatch, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int
    ) -> None:
        """Train; inputs are already validated."""

    @abstractmethod
    def _predict_proba(self, states: StateBatch) -> np.ndarray:
        """Return ``(N, num_actions, num_classes)`` probabilities; fitted state guaranteed."""

    def check_fit_inputs(
        self, states: StateBatch, actions: np.ndarray, labels: np.ndarray, num_classes: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Validate lengths and ranges; return actions and labels as int64."""
        n = num_states(states)
        actions = np.asarray(actions)
        labels = np.asarray(labels)
        if len(actions) != n or len(labels) != n:
            raise LengthMismatchError(
                f"fit got {n} states, {len(actions)} actions and {len(labels)} labels"
            )
        if n == 0:
            raise ClassifierError("fit needs at least one example")
        if int(num_classes) < 1:
            raise ClassifierError(f"num_classes must be >= 1, got {num_classes}")
        actions = actions.astype(np.int64, copy=False)
        labels = labels.astype(np.int64, copy=False)
        bad_a = (actions < 0) | (actions >= self.num_actions)
        if np.any(bad_a):
            i = int(np.flatnonzero(bad_a)[0])
            raise ActionOutOfRangeError(
                f"action {int(actions[i])} at index {i} is outside [0, {self.num_actions})"
            )
        bad_l = (labels < 0) | (labels >= num_classes)
        if np.any(bad_l):
            i = int(np.flatnonzero(bad_l)[0])
            raise LabelOutOfRangeError(
                f"label {int(labels[i])} at index {i} is outside [0, {num_classes})"
            )
        return actions, labels
