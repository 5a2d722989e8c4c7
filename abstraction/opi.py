"""Online Partition Iteration (thesis Algorithms 3-5) over a transition set and a classifier g.

Partition B of the *transitions* (= observed state-action pairs) as labels ``sa_labels[N]``:

1. SplitRewards: one block per distinct reward.
2. Repeat until no block splits: train g on ``(s_i, a_i) -> sa_labels[i]``; project every next
   state (Algorithm 4) by scoring all its admissible actions in one batched
   ``predict_proba`` call; then for each state block c, Split every block b by "next state in
   c" (Algorithm 5).

Decisions (thesis 3.3, as the project applies them):

- Split threshold T_a (``size_threshold``): b is split only if *both* parts have more than T_a
  transitions (T_a = 0 is the plain Algorithm 5). The part whose next state lies in c gets a
  new id (appended), the rest keeps b's id, so ids are stable.
- Confidence threshold T_c, applied per prediction: when building a state's block set, actions
  whose calibrated max-probability is below T_c are ignored (thesis: "exclude all predictions
  with confidence lower than T_c"). This replaces the original implementation's rule of
  thresholding the *minimum* confidence over all actions, which a single meaningless pixel
  could veto. Optionally (``confidence_percentile = q``) a state is used at all only if the
  q-th percentile of its admissible actions' max-probabilities reaches T_c, and a state whose
  every prediction was filtered is never used. An unused ("unreliable") next state gets block
  ``-1``: its transitions are not counted when deciding a split and stay in b's old id.
- Beyond the thesis, ``min_block_area = n > 1`` (robust projection) also ignores the blocks a
  state predicts on fewer than n of its kept actions: a few misclassified pixels then no longer
  create a phantom state block. The quotient policy applies the same rule when it acts.
- ``confidence_rule`` (:data:`CONFIDENCE_RULES`) chooses how T_c acts. ``"ours"`` is the rule
  above (T_c filters predictions out of a state's key; a state with no prediction left, or one
  failing the percentile test, is unreliable; a block splits when both parts have *more than*
  T_a reliable transitions). ``"original"`` is the original implementation's
  (``abstract/abstraction/partition_3.py`` ``evaluate_prediction`` 164-184 with
  ``exclude_blocks=False``, ``homomorphism_3.py`` ``split`` 217-232 with
  ``ignore_low_conf=False``, the flags of its documented commands): a state's key is the set of
  argmax blocks of *all* its admissible actions; its confidence is the minimum over those actions
  of the max-probability (the ``confidence_percentile``-th percentile when that is set); every
  transition keeps its next state's key and moves with its part when a block splits, but only
  transitions whose next state's confidence reaches T_c are *counted*, and b splits when both
  parts are non-empty and both have *at least* T_a counted transitions. Terminal next states
  count (the original gives them confidence 1). ``"original_exclude"`` is the original with
  ``--exclude-blocks``: the key keeps only predictions reaching T_c, counting as in
  ``"original"``. Under both original rules no next state is unreliable (``-1``); which were
  counted is :attr:`OPIResult.next_state_confident`. Remaining difference: the original visits
  state blocks goal first, then in order of first appearance; here in block-id order, which
  matters only where T_a makes a split depend on an earlier one of the same block.
- ``projection_precision`` runs the projection's forward passes in ``"fp32"``, ``"bf16"`` or
  ``"auto"`` (None: the classifier's own setting; see
  :meth:`~abstraction.classifiers.base.StateActionClassifier.inference_precision`); training is
  not affected.
- Terminal next states (``dones``) are not projected: they form one absorbing state block, as in
  :mod:`abstraction.exact` -- store time-limit truncations as ``done=False``.
- ``max_blocks`` caps the number of state-action blocks; splits beyond it are not applied (in
  block-id order) and the iteration stops.
- Beyond the thesis, ``merge_confused`` adds a merge step after every split and its refit:
  same-reward blocks that g tells apart with a pairwise balanced accuracy below ``merge_below``
  (scored on up to ``merge_sample`` of each block's pairs) are merged and g is refitted
  (:mod:`abstraction.merging`). A split that hits ``max_blocks`` then stops the iteration only
  when no merge follows it, and a merge that brings back an earlier partition stops it with
  ``stop_reason = "cycle"``.
- Beyond the thesis, ``prior_correction`` reads g's probabilities under the block frequencies of
  its fit's labels instead of the class-balanced training's
  (:func:`~abstraction.classifiers.base.correct_for_prior`): a rare block (the goal) is then no
  longer predicted wherever a pixel is ambiguous. It sets the classifier's
  ``prior_correction``, so the quotient policy and the options acting through the same g use it.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from abstraction.classifiers.base import StateActionClassifier, label_prior
from abstraction.classifiers.fit_checkpoint import remove_fit_progress
from abstraction.errors import AbstractionError
from abstraction.merging import merge_confused_blocks
from abstraction.opi_checkpoint import OPIState, load_opi_checkpoint, save_opi_checkpoint
from abstraction.partition import canonicalize
from abstraction.transitions import StateBatch, Transitions, num_states, take_states
from sim.config_fields import OMIT_AT_DEFAULT

log = logging.getLogger(__name__)

ActionMaskFn = Callable[[StateBatch], np.ndarray]


OPIError = AbstractionError
"""Bad OPI configuration or input: an :class:`~abstraction.errors.AbstractionError`."""


CONFIDENCE_RULES = ("ours", "original", "original_exclude")
"""Values of :attr:`OPIConfig.confidence_rule` (see the module docstring)."""
ORIGINAL_RULES = ("original", "original_exclude")
"""The rules that count confident transitions instead of dropping unreliable next states."""
PROJECTION_PRECISIONS = (None, "auto", "fp32", "bf16")
"""Values of :attr:`OPIConfig.projection_precision`."""


def check_confidence_rule(rule: str) -> None:
    if rule not in CONFIDENCE_RULES:
        raise OPIError(f"confidence_rule must be one of {CONFIDENCE_RULES}, got {rule!r}")


@dataclass(frozen=True)
class OPIConfig:
    """Thresholds and limits of Online Partition Iteration (see the module docstring)."""

    size_threshold: int = 0
    confidence_threshold: float = 0.0
    confidence_percentile: float | None = None
    max_blocks: int = 100
    max_iterations: int = 100
    batch_size: int = 1024
    reward_decimals: int | None = 6
    seed: int = 0
    min_block_area: int = 1
    confidence_rule: str = "ours"
    projection_precision: str | None = None
    merge_confused: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    merge_sample: int = field(default=256, metadata={OMIT_AT_DEFAULT: True})
    merge_below: float = field(default=0.75, metadata={OMIT_AT_DEFAULT: True})
    prior_correction: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})

    def __post_init__(self) -> None:
        if self.size_threshold < 0:
            raise OPIError(f"size_threshold (T_a) must be >= 0, got {self.size_threshold}")
        if not 0.0 <= self.confidence_threshold <= 1.0:
            raise OPIError(f"confidence_threshold (T_c) must be in [0, 1], got {self.confidence_threshold}")
        if self.confidence_percentile is not None and not 0.0 <= self.confidence_percentile <= 100.0:
            raise OPIError(f"confidence_percentile must be in [0, 100], got {self.confidence_percentile}")
        if self.max_blocks < 1:
            raise OPIError(f"max_blocks must be >= 1, got {self.max_blocks}")
        if self.max_iterations < 1:
            raise OPIError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.batch_size < 1:
            raise OPIError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.min_block_area < 1:
            raise OPIError(f"min_block_area must be >= 1, got {self.min_block_area}")
        check_confidence_rule(self.confidence_rule)
        if self.merge_sample < 1:
            raise OPIError(f"merge_sample must be >= 1, got {self.merge_sample}")
        if not 0.5 <= self.merge_below <= 1.0:
            raise OPIError(f"merge_below must be in [0.5, 1] (a pairwise balanced accuracy), got {self.merge_below}")
        if self.projection_precision not in PROJECTION_PRECISIONS:
            raise OPIError(f"projection_precision must be one of {PROJECTION_PRECISIONS}, got "
                           f"{self.projection_precision!r}")


@dataclass
class Projection:
    """State blocks of a batch of states (Algorithm 4).

    ``state_blocks[i]`` indexes the rows of ``membership`` / ``terminal`` (``-1`` = unreliable);
    ``membership[m, k]`` says whether state block m contains state-action block k.
    ``confident[i]`` (original confidence rules only, else None): state i counts toward T_a.
    """

    state_blocks: np.ndarray
    membership: np.ndarray
    terminal: np.ndarray
    confident: np.ndarray | None = None


@dataclass
class OPIResult:
    """Output of :func:`online_partition_iteration`.

    ``sa_labels[i]``: state-action block of transition i; ``next_state_blocks[i]``: state block
    of its next state (row of ``membership``; ``-1`` = unreliable); ``membership`` (M, K) and
    ``terminal`` (M,) describe the state blocks; ``classifier`` is g fitted on the final labels.
    ``stop_reason`` is ``"converged"``, ``"max_blocks"``, ``"max_iterations"`` or (``merge_confused``
    only) ``"cycle"``; ``merges`` counts the merge steps that changed the partition.
    """

    sa_labels: np.ndarray
    num_sa_blocks: int
    next_state_blocks: np.ndarray
    membership: np.ndarray
    terminal: np.ndarray
    classifier: StateActionClassifier
    iterations: int
    stop_reason: str
    next_state_confident: np.ndarray | None = None
    """Original confidence rules: whether transition i's next state counted toward T_a (None
    under ``"ours"``, where the uncounted ones have ``next_state_blocks == -1``)."""
    merges: int = 0
    """Merge steps that changed the partition (``merge_confused`` only)."""
    earlier_core_seconds: float = 0.0
    """CPU time [s] that the sessions before a resume from a checkpoint spent on this run, its
    fits' parts before they resumed from their progress files included (0 for an uninterrupted
    one), so that a cost can count the whole run."""
    earlier_wall_seconds: float = 0.0
    """Wall-clock time [s] of those sessions, likewise."""
    fits: int = 0
    """Fits of g the run made (after the reward fit a caller passed in with ``fitted_on_rewards``)."""
    reused_fits: int = 0
    """Of those, the fits taken from the fit cache instead of trained (``fit_cache``)."""

    @property
    def num_state_blocks(self) -> int:
        return len(self.membership)


def split_rewards(rewards: np.ndarray, decimals: int | None = 6) -> tuple[np.ndarray, int]:
    """SplitRewards: one block per distinct (optionally rounded) reward, ids in reward order."""
    r = np.asarray(rewards, dtype=np.float64)
    if decimals is not None:
        r = np.round(r, decimals)  # float noise in logged rewards must not create blocks
    uniq, labels = np.unique(r, return_inverse=True)
    return labels.astype(np.int64).ravel(), len(uniq)


def confident_predictions(
    proba: np.ndarray,
    action_mask: np.ndarray | None = None,
    confidence_threshold: float = 0.0,
    min_block_area: int = 1,
    confidence_rule: str = "ours",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The predictions of ``proba[N, A, K]`` a state's block set is made of.

    Returns ``pred[N, A]`` (predicted block), ``conf[N, A]`` (its probability), ``keep[N, A]``
    (admissible, confidence >= T_c -- not tested under ``confidence_rule="original"``, whose key
    takes every prediction -- and its block predicted for at least ``min_block_area`` kept
    actions of the state) and ``mask[N, A]`` (admissible). ``min_block_area = 1`` is the
    thesis's rule; a larger area ignores blocks a state predicts on only a handful of actions
    (pixels), the "one misclassified action out of 12,544" failure the thesis names.
    """
    n, num_a, k = proba.shape
    if min_block_area < 1:
        raise OPIError(f"min_block_area must be >= 1, got {min_block_area}")
    check_confidence_rule(confidence_rule)
    if confidence_rule == "original":
        confidence_threshold = 0.0
    pred = proba.argmax(axis=-1)
    conf = proba.max(axis=-1)
    mask = np.ones((n, num_a), dtype=bool) if action_mask is None else np.asarray(action_mask, bool)
    if mask.shape != (n, num_a):
        raise OPIError(f"action mask has shape {mask.shape}, expected {(n, num_a)}")
    keep = mask & (conf >= confidence_threshold)
    if min_block_area > 1:
        counts = np.zeros((n, k), dtype=np.int64)
        rows, cols = np.nonzero(keep)
        np.add.at(counts, (rows, pred[rows, cols]), 1)
        keep &= np.take_along_axis(counts, pred, axis=1) >= min_block_area
    return pred, conf, keep, mask


def state_confidence(conf: np.ndarray, mask: np.ndarray,
                     confidence_percentile: float | None = None) -> np.ndarray:
    """``(N,)`` confidence of each state: the minimum (or the ``confidence_percentile``-th
    percentile) over its admissible actions of ``conf[N, A]``; NaN for a state without any."""
    masked = np.where(mask, conf, np.nan)
    with np.errstate(all="ignore"), _quiet_nanwarnings():
        if confidence_percentile is None:
            return np.nanmin(masked, axis=1)
        return np.nanpercentile(masked, confidence_percentile, axis=1)


def block_sets(
    proba: np.ndarray,
    action_mask: np.ndarray | None = None,
    confidence_threshold: float = 0.0,
    confidence_percentile: float | None = None,
    min_block_area: int = 1,
    confidence_rule: str = "ours",
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted block set of each state from ``proba[N, A, K]``.

    Returns ``membership[N, K]`` (block k predicted for some kept action, see
    :func:`confident_predictions`) and ``reliable[N]``: under ``"ours"`` whether the state has
    a usable key, under the original rules whether it counts toward T_a (its
    :func:`state_confidence` reaches T_c; a state without admissible actions counts). See the
    module docstring for the rules.
    """
    n, num_a, k = proba.shape
    pred, conf, keep, mask = confident_predictions(proba, action_mask, confidence_threshold, min_block_area,
                                                   confidence_rule)
    membership = np.zeros((n, k), dtype=bool)
    rows, cols = np.nonzero(keep)
    membership[rows, pred[rows, cols]] = True
    if confidence_rule in ORIGINAL_RULES:
        agg = state_confidence(conf, mask, confidence_percentile)
        return membership, ~(agg < confidence_threshold)  # NaN (no admissible action) counts
    # A state with admissible actions whose every prediction was filtered has no usable key.
    reliable = keep.any(axis=1) | ~mask.any(axis=1)
    if confidence_percentile is not None:
        pct = state_confidence(conf, mask, confidence_percentile)
        reliable &= ~(pct < confidence_threshold)
    return membership, reliable


class _quiet_nanwarnings:
    """Silence numpy's 'All-NaN slice' warning (states without admissible actions)."""

    def __enter__(self) -> None:
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc: object) -> None:
        self._ctx.__exit__(*exc)


def project(
    classifier: StateActionClassifier,
    states: StateBatch,
    terminal: np.ndarray,
    *,
    action_mask_fn: ActionMaskFn | None = None,
    confidence_threshold: float = 0.0,
    confidence_percentile: float | None = None,
    batch_size: int = 1024,
    min_block_area: int = 1,
    confidence_rule: str = "ours",
    precision: str | None = None,
) -> Projection:
    """State Projection (Algorithm 4) of ``states``; ``terminal[i]`` states are not scored.

    ``precision`` (None: the classifier's) is the forward passes' numeric precision."""
    check_confidence_rule(confidence_rule)
    n = num_states(states)
    k = classifier.num_classes
    if k is None:
        classifier.predict_proba(take_states(states, slice(0, 0)))  # raises NotFittedError
        raise AssertionError("unreachable")
    # Block sets are kept bit-packed (N x K/8 bytes), never as a dense N x K matrix.
    packed = np.zeros((n, (k + 7) // 8), dtype=np.uint8)
    reliable = np.ones(n, dtype=bool)
    todo = np.flatnonzero(~terminal)
    with classifier.inference_precision(precision):
        for start in range(0, len(todo), batch_size):
            idx = todo[start : start + batch_size]
            batch = take_states(states, idx)
            proba = classifier.predict_proba(batch)  # ONE call scores every action of the batch
            mask = None if action_mask_fn is None else action_mask_fn(batch)
            members, reliable[idx] = block_sets(proba, mask, confidence_threshold, confidence_percentile,
                                                min_block_area, confidence_rule)
            packed[idx] = np.packbits(members, axis=1)
    key = np.concatenate([terminal[:, None].astype(np.uint8), packed], axis=1)
    state_blocks = np.full(n, -1, dtype=np.int64)
    confident = None
    if confidence_rule in ORIGINAL_RULES:  # every state keeps its key; `reliable` = counted
        confident = reliable
        reliable = np.ones(n, dtype=bool)
    ok = np.flatnonzero(reliable)
    if ok.size == 0:
        return Projection(state_blocks, np.zeros((0, k), dtype=bool), np.zeros(0, dtype=bool), confident)
    _, first, inv = np.unique(key[ok], axis=0, return_index=True, return_inverse=True)
    state_blocks[ok] = inv.ravel()
    rep = ok[first]
    membership = np.unpackbits(packed[rep], axis=1, count=k).astype(bool)
    return Projection(state_blocks, membership, terminal[rep].astype(bool), confident)


def split_all(
    labels: np.ndarray,
    num_blocks: int,
    state_blocks: np.ndarray,
    num_state_blocks: int,
    size_threshold: int,
    max_blocks: int,
    *,
    counted: np.ndarray | None = None,
    at_least: bool = False,
) -> tuple[np.ndarray, int, bool]:
    """Apply Split(b, c, B) for every state block c (in id order) and every b (Algorithms 3, 5).

    Equivalent to the nested loop "for c: for b: split b by next-state-in-c", computed on the
    (b, c) groups instead of scanning all transitions once per c: after b is split by c, the
    part in c is never split again, and the rest of b ("remaining") shrinks by that part, so
    group (b, c) splits off iff it and b's remaining reliable transitions outside c both exceed
    T_a. New ids are handed out in (c, b) order, the order of the nested loop.

    The original confidence rules pass ``counted[N]`` (transition i counts toward T_a) and
    ``at_least=True``: group (b, c) then splits off iff it and the rest of b are both non-empty
    and both have at least T_a counted transitions; uncounted transitions move with their group.
    Returns (labels, num_blocks, hit_block_limit).
    """
    labels = labels.copy()
    known = np.flatnonzero(state_blocks >= 0)
    if known.size == 0:
        return labels, num_blocks, False
    key = state_blocks[known] * num_blocks + labels[known]  # sorted by (c, b)
    groups, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    group_b = groups % num_blocks
    remaining = np.bincount(labels[known], minlength=num_blocks)
    if counted is None:
        counts_c, remaining_c = counts, remaining.copy()
    else:
        weight = np.asarray(counted, bool)[known].astype(np.int64)
        counts_c = np.bincount(inverse.ravel(), weights=weight, minlength=len(groups)).astype(np.int64)
        remaining_c = np.bincount(labels[known], weights=weight, minlength=num_blocks).astype(np.int64)
    new_label = np.full(len(groups), -1, dtype=np.int64)
    hit_limit = False

    def enough(n: int) -> bool:
        return n >= size_threshold if at_least else n > size_threshold

    # One Python step per (b, c) group -- far fewer than transitions -- because whether a group
    # splits depends on the splits of the same b before it.
    for g, (b, cnt, cnt_c) in enumerate(zip(group_b.tolist(), counts.tolist(), counts_c.tolist())):
        if remaining[b] - cnt > 0 and enough(cnt_c) and enough(remaining_c[b] - cnt_c):
            if num_blocks >= max_blocks:
                hit_limit = True
                break
            new_label[g] = num_blocks
            num_blocks += 1
            remaining[b] -= cnt
            remaining_c[b] -= cnt_c
    moved = new_label[inverse.ravel()]
    labels[known] = np.where(moved >= 0, moved, labels[known])
    return labels, num_blocks, hit_limit


def _reward_labels(transitions: Transitions, classifier: StateActionClassifier,
                   config: OPIConfig) -> tuple[np.ndarray, int]:
    if len(transitions) == 0:
        raise OPIError("OPI needs at least one transition")
    if transitions.actions.max() >= classifier.num_actions:
        raise OPIError(
            f"transitions contain action {int(transitions.actions.max())} but the classifier "
            f"has num_actions={classifier.num_actions}"
        )
    labels, k = split_rewards(transitions.rewards, config.reward_decimals)
    if k > config.max_blocks:
        raise OPIError(f"{k} distinct rewards already exceed max_blocks={config.max_blocks}")
    return labels, k


def fit_on_rewards(transitions: Transitions, classifier: StateActionClassifier,
                   config: OPIConfig = OPIConfig()) -> StateActionClassifier:
    """OPI's first fit: g trained on the SplitRewards partition with ``config.seed``.

    It depends on neither threshold, so a grid of (T_a, T_c) cells on one dataset can fit once
    and pass copies to :func:`online_partition_iteration` with ``fitted_on_rewards=True``; the
    result is the same as letting every cell fit.
    """
    labels, k = _reward_labels(transitions, classifier, config)
    classifier.fit(transitions.states, transitions.actions, labels, k, seed=config.seed)
    return classifier


def online_partition_iteration(
    transitions: Transitions,
    classifier: StateActionClassifier,
    config: OPIConfig = OPIConfig(),
    *,
    action_mask_fn: ActionMaskFn | None = None,
    fitted_on_rewards: bool = False,
    checkpoint_path: str | os.PathLike[str] | None = None,
    fit_cache: str | os.PathLike[str] | None = None,
) -> OPIResult:
    """Run OPI (Algorithm 3); ``action_mask_fn(states) -> (N, A) bool`` gives admissible actions
    (default: all ``classifier.num_actions`` actions). With ``fitted_on_rewards`` the classifier
    comes from :func:`fit_on_rewards` on these transitions and the first fit is skipped.

    With ``checkpoint_path`` the state after every fit is written there atomically
    (:mod:`abstraction.opi_checkpoint`), a run finding a checkpoint there continues from it (g
    then takes the saved weights; a checkpoint of other transitions, another config or another
    classifier type raises :class:`~abstraction.opi_checkpoint.OPICheckpointError`), and the file
    is removed once OPI returns. g's fits save their progress beside it while they run
    (:meth:`~abstraction.classifiers.base.StateActionClassifier.resumable_fits`, files
    ``{checkpoint_path}.fit-<key>``), so an interruption loses at most a minute of a fit. A resumed
    run returns what the uninterrupted run would have. With ``fit_cache`` as well (a folder, which
    runs on the same data may share) every finished fit of g is kept there and a fit another run
    already made is taken instead of trained again, with the same result (the cache is only read
    and written with ``checkpoint_path``).
    """
    if checkpoint_path is None:
        return _iterate(transitions, classifier, config, action_mask_fn, fitted_on_rewards, None)
    with classifier.resumable_fits(checkpoint_path, cache=fit_cache):
        result = _iterate(transitions, classifier, config, action_mask_fn, fitted_on_rewards,
                          checkpoint_path)
    remove_fit_progress(checkpoint_path)
    return result


def _iterate(
    transitions: Transitions,
    classifier: StateActionClassifier,
    config: OPIConfig,
    action_mask_fn: ActionMaskFn | None,
    fitted_on_rewards: bool,
    checkpoint_path: str | os.PathLike[str] | None,
) -> OPIResult:
    """The loop of :func:`online_partition_iteration`."""
    labels, k = _reward_labels(transitions, classifier, config)
    if fitted_on_rewards and classifier.num_classes != k:
        raise OPIError(
            f"fitted_on_rewards: the classifier has {classifier.num_classes} classes but the "
            f"transitions have {k} distinct rewards; fit it with fit_on_rewards on the same data"
        )
    classifier.prior_correction = config.prior_correction
    if fitted_on_rewards and getattr(classifier, "class_prior", None) is None:  # a fit pickled before priors were kept
        classifier.class_prior = label_prior(labels, k)
    terminal = transitions.dones.astype(bool)

    def project_next_states() -> Projection:
        return project(
            classifier,
            transitions.next_states,
            terminal,
            action_mask_fn=action_mask_fn,
            confidence_threshold=config.confidence_threshold,
            confidence_percentile=config.confidence_percentile,
            batch_size=config.batch_size,
            min_block_area=config.min_block_area,
            confidence_rule=config.confidence_rule,
            precision=config.projection_precision,
        )

    fits = [0, 0]  # made, of which reused: kept in the state so that a resumed run counts them all

    def fit_and_project(lab: np.ndarray, num: int) -> Projection:
        nonlocal earlier_core_s, earlier_wall_s
        classifier.fit(transitions.states, transitions.actions, lab, num, seed=config.seed)
        report = getattr(classifier, "train_report", None)
        reused = bool(getattr(report, "reused", False))
        fits[0] += 1
        fits[1] += int(reused)
        if not reused:  # a fit resumed from its progress file ran partly in sessions before this one
            earlier_core_s += float(getattr(report, "earlier_core_seconds", 0.0))
            earlier_wall_s += float(getattr(report, "earlier_seconds", 0.0))
        return project_next_states()

    cpu0, wall0 = time.process_time(), time.perf_counter()
    earlier_core_s = earlier_wall_s = 0.0

    def save(state: OPIState) -> None:
        if checkpoint_path is not None:
            state.core_seconds = earlier_core_s + time.process_time() - cpu0
            state.wall_seconds = earlier_wall_s + time.perf_counter() - wall0
            state.fits, state.reused_fits = fits
            save_opi_checkpoint(checkpoint_path, state, config, transitions)

    reward_labels = labels.copy()
    stop_reason = "max_iterations"
    if checkpoint_path is not None and Path(checkpoint_path).exists():
        state = load_opi_checkpoint(checkpoint_path, config, transitions, classifier)
        # The caller's object becomes the saved g, so references to it stay valid.
        vars(classifier).update(vars(state.classifier))
        state.classifier = classifier
        classifier.prior_correction = config.prior_correction
        earlier_core_s, earlier_wall_s = state.core_seconds, state.wall_seconds
        fits[:] = [state.fits, state.reused_fits]
        log.info("OPI resumed from %s after %d iterations (%d blocks)", checkpoint_path,
                 state.iterations, state.num_blocks)
    else:
        proj = project_next_states() if fitted_on_rewards else fit_and_project(labels, k)
        state = OPIState(labels, k, proj, classifier)
        save(state)
    while state.iterations < config.max_iterations:
        state.iterations += 1
        labels, k, proj = state.labels, state.num_blocks, state.projection
        new_labels, new_k, hit_limit = split_all(
            labels, k, proj.state_blocks, len(proj.membership), config.size_threshold, config.max_blocks,
            counted=proj.confident, at_least=config.confidence_rule in ORIGINAL_RULES,
        )
        log.debug("OPI iteration %d: %d -> %d blocks", state.iterations, k, new_k)
        changed = new_k != k
        if changed:
            labels, k = new_labels, new_k
            proj = fit_and_project(labels, k)  # keep g and the projection in step with labels
        merged = False
        if config.merge_confused and changed:
            merged_labels, merged_k = merge_confused_blocks(
                classifier, transitions.states, transitions.actions, labels, k, reward_labels,
                max_pair_accuracy=config.merge_below, per_block=config.merge_sample,
                batch_size=min(config.batch_size, 256), seed=config.seed + state.iterations)
            if merged_k < k:
                log.debug("OPI iteration %d: merged %d -> %d blocks", state.iterations, k, merged_k)
                labels, k, merged = merged_labels, merged_k, True
                state.merges += 1
                proj = fit_and_project(labels, k)
                signature = canonicalize(labels)[0].tobytes()
                if signature in state.seen_after_merge:
                    state.labels, state.num_blocks, state.projection = labels, k, proj
                    stop_reason = "cycle"
                    break
                state.seen_after_merge.add(signature)
        state.labels, state.num_blocks, state.projection = labels, k, proj
        if hit_limit and not merged:
            stop_reason = "max_blocks"
            break
        if not changed:
            stop_reason = "converged"
            break
        save(state)
    if checkpoint_path is not None:
        Path(checkpoint_path).unlink(missing_ok=True)
    proj = state.projection
    return OPIResult(
        sa_labels=state.labels,
        num_sa_blocks=state.num_blocks,
        next_state_blocks=proj.state_blocks,
        membership=proj.membership,
        terminal=proj.terminal,
        classifier=classifier,
        iterations=state.iterations,
        stop_reason=stop_reason,
        next_state_confident=proj.confident,
        merges=state.merges,
        earlier_core_seconds=earlier_core_s,
        earlier_wall_seconds=earlier_wall_s,
        fits=fits[0],
        reused_fits=fits[1],
    )
