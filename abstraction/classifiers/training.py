"""Shared torch machinery of the neural classifiers g (CNN for the grid world, DRN for pucks).

* :class:`TrainConfig` -- every knob of the training loop, tiny CPU-friendly defaults, and the
  thesis settings one call away (:meth:`TrainConfig.thesis_drn`, :meth:`TrainConfig.thesis_cnn`).
* :func:`oversample_indices` -- class balancing: every minority class is over-sampled (with
  replacement) to exactly the size of the majority class (thesis 3.3).
* :func:`stratified_holdout` -- the 20% held-out split, stratified so rare blocks appear in it.
* :func:`deduplicate_pairs` -- the original's ``--deduplicate``: one copy of each distinct
  (state, action, block) training pair.
* :func:`train_pairs` -- the loop: balanced mini-batches, momentum SGD or Adam with weight decay,
  a step-wise learning-rate schedule, held-out balanced accuracy every ``eval_every`` steps, the
  best weights kept (``selection``: ours, or the original's).
* :class:`TorchClassifier` -- the :class:`StateActionClassifier` both nets share: input
  conversion, state de-duplication, training, temperature calibration
  (:mod:`abstraction.classifiers.calibration`) fitted on the held-out logits, and batched
  scoring of all actions of a state in one forward pass.

A network used here maps ``(images (B, 1, R, R), holding (B,))`` to logits ``(B, A, K)`` for all
``A`` actions of every state (the hand state selects which of its two heads is used), so a
training pair ``(s, a)`` costs one forward pass of ``s`` shared by all pairs of ``s`` in the batch.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import time
from abc import abstractmethod
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Iterator, Mapping

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from abstraction.classifiers.augment import forward_in_frame
from abstraction.classifiers.base import ClassifierError, StateActionClassifier
from abstraction.classifiers.calibration import fit_temperature
from abstraction.classifiers.fit_checkpoint import (
    FinishedFit,
    FitCheckpointing,
    FitProgress,
    fit_key,
    load_finished_fit,
    load_fit_progress,
    save_finished_fit,
    save_fit_progress,
)
from abstraction.compute import (
    ComputeError,
    autocast,
    channels_last,
    check_precision,
    resolve_device,
    resolve_precision,
)
from abstraction.optim import check_optimizer, make_optimizer
from abstraction.transitions import StateBatch, num_states
from sim.config_fields import OMIT_AT_DEFAULT
from sim.heights import to_metres
from sim.seeding import make_rng
from sim.symmetry import D4
from sim.workspace import PUCK_HEIGHT


TrainingError = ClassifierError
"""Bad training configuration or data: an :class:`~abstraction.errors.AbstractionError`."""

SELECTIONS = ("ours", "original")
"""Values of :attr:`TrainConfig.selection`."""
AUGMENTATIONS = ("none", "d4")
"""Values of :attr:`TrainConfig.augment`."""


@dataclass(frozen=True)
class TrainConfig:
    """Settings of :func:`train_pairs` (defaults: a short run that finishes on a CPU)."""

    steps: int = 300
    """Optimiser steps (mini-batches) per fit."""
    batch_size: int = 32
    """State-action pairs per mini-batch."""
    optimizer: str = "adam"
    """``"adam"`` or ``"sgd"`` (SGD with ``momentum``)."""
    learning_rate: float = 1e-3
    """Initial learning rate."""
    momentum: float = 0.9
    """Momentum of SGD (ignored by Adam)."""
    weight_decay: float = 1e-4
    """L2 weight decay on all parameters."""
    lr_milestones: tuple[int, ...] = ()
    """Steps at which the learning rate is multiplied by ``lr_gamma``."""
    lr_gamma: float = 0.1
    """Learning-rate factor at each milestone."""
    holdout_fraction: float = 0.2
    """Fraction of the pairs held out (stratified) for model selection and calibration."""
    balance: bool = True
    """Over-sample minority blocks to the majority block's size."""
    calibrate: bool = True
    """Fit a softmax temperature on the held-out logits after training."""
    eval_every: int = 50
    """Evaluate held-out balanced accuracy every this many steps (when, and which evaluation wins:
    ``selection``)."""
    patience: int | None = None
    """Stop after this many steps without a held-out improvement (None: run all steps)."""
    max_eval_pairs: int | None = 2000
    """Cap on held-out pairs used for model selection (a fixed random subset; all for calibration);
    None: the whole held-out split, as the original validates."""
    eval_batch_states: int = 64
    """States per forward pass when evaluating or predicting."""
    device: str | None = None
    """Torch device (``"cpu"``, ``"cuda"``, ...); None picks CUDA when available."""
    precision: str = "auto"
    """Forward passes in ``"bf16"`` (autocast; fp32 weights, optimiser and loss), ``"fp32"``, or
    ``"auto"`` (bf16 where the hardware has bf16 matrix units; see abstraction.compute)."""
    deduplicate: bool = True
    """Drop repeated training pairs before the held-out split: of the pairs with the same state
    (exact height-map bytes and hand state), the same action and the same block label, only the
    first is kept (:func:`deduplicate_pairs`). A pair whose (state, action) occurs with two labels
    keeps one copy per label. OPI's T_a counts are not affected (they count transitions, not
    training pairs). True is the original's ``--deduplicate`` (``abstract/abstraction/
    homomorphism_3.py`` 141-142 with ``utils.deduplicate``, used by its documented commands);
    False trains on every pair as given (this project's behaviour before the switch)."""
    selection: str = "ours"
    """Which held-out evaluations pick the weights kept (:data:`SELECTIONS`). ``"ours"``: after
    every ``eval_every``-th step and after the last step, ties to the later step. ``"original"``
    (``abstract/models/dilated_resnet_fc.py``: ``step_idx > 0 and step_idx % validation_frequency
    == 0``, ``balanced_accuracy > best``): after steps ``1 + k * eval_every`` (k >= 1; the
    original counts steps from 0 and validates after the step), not after the last step unless it
    falls there, ties to the earlier step; a run too short for any evaluation keeps its last
    weights."""
    augment: str = "none"
    """Beyond the thesis: ``"d4"`` shows each mini-batch's states under one of the table's eight
    symmetries (:mod:`sim.symmetry`; drawn per step) and reads the pixel logits back in the
    recorded frame, so one pair teaches its eight images; model selection and calibration see
    the pairs as recorded. ``"none"``: the pairs as collected (the thesis). Pixel-action
    classifiers only (the logits must be an R x R map)."""
    focal_gamma: float = field(default=0.0, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: the focal loss's focusing exponent (Lin et al. 2017): each pair's cross
    entropy is weighted by ``(1 - p)^gamma``, ``p`` its true block's probability, so the pairs g
    already gets right weigh less and the ones near a block's boundary more; 0: plain cross
    entropy (the thesis)."""
    warm_steps: int | None = None
    """Beyond the thesis: a refit of a classifier that was fitted before (OPI's next iteration)
    starts from its weights (every tensor whose shape still fits: the head is new when the number
    of blocks changed) and trains ``warm_steps`` steps on the same schedule shape; None: every fit
    starts fresh (the thesis)."""

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise TrainingError(f"steps must be >= 1, got {self.steps}")
        if not self.focal_gamma >= 0:
            raise TrainingError(f"focal_gamma must be >= 0, got {self.focal_gamma!r}")
        if self.batch_size < 1:
            raise TrainingError(f"batch_size must be >= 1, got {self.batch_size}")
        try:
            check_optimizer(self.optimizer, self.learning_rate, self.momentum, self.weight_decay)
            check_precision(self.precision)
        except ComputeError as exc:
            raise TrainingError(str(exc)) from None
        if self.weight_decay < 0:
            raise TrainingError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise TrainingError(f"holdout_fraction must be in [0, 1), got {self.holdout_fraction}")
        if self.eval_every < 1:
            raise TrainingError(f"eval_every must be >= 1, got {self.eval_every}")
        if self.patience is not None and self.patience < 1:
            raise TrainingError(f"patience must be >= 1 or None, got {self.patience}")
        if (self.max_eval_pairs is not None and self.max_eval_pairs < 1) or self.eval_batch_states < 1:
            raise TrainingError(
                f"max_eval_pairs (>= 1 or None) and eval_batch_states (>= 1) got "
                f"{self.max_eval_pairs} and {self.eval_batch_states}"
            )
        if self.selection not in SELECTIONS:
            raise TrainingError(f"selection must be one of {SELECTIONS}, got {self.selection!r}")
        if self.augment not in AUGMENTATIONS:
            raise TrainingError(f"augment must be one of {AUGMENTATIONS}, got {self.augment!r}")
        if self.warm_steps is not None and self.warm_steps < 1:
            raise TrainingError(f"warm_steps must be >= 1 or None, got {self.warm_steps}")
        if list(self.lr_milestones) != sorted(self.lr_milestones):
            raise TrainingError(f"lr_milestones must be increasing, got {self.lr_milestones}")

    @classmethod
    def thesis_drn(cls, steps: int = 1500, lr_drops: tuple[float, ...] | None = None,
                   **overrides: Any) -> "TrainConfig":
        """Thesis 4.3: 1500 steps, batch 64, momentum 0.9, weight decay 1e-4, lr 0.1 divided by 10
        at one third and two thirds of the run (500 and 1000). A shorter ``steps`` keeps the
        schedule's shape: the milestones move to ``steps // 3`` and ``2 * steps // 3``.

        ``lr_drops`` (beyond the thesis): the fractions of the run at which the rate drops
        instead, e.g. ``(2/3, 5/6)`` for a longer first stage at 0.1 (each milestone
        ``round(fraction * steps)``); None: the thesis's thirds."""
        if steps < 3:
            raise TrainingError(f"the thesis DRN schedule needs steps >= 3, got {steps}")
        milestones = (steps // 3, 2 * steps // 3) if lr_drops is None else lr_drop_steps(lr_drops, steps)
        base = cls(steps=steps, batch_size=64, optimizer="sgd", learning_rate=0.1, momentum=0.9,
                   weight_decay=1e-4, lr_milestones=milestones, lr_gamma=0.1,
                   eval_every=max(1, min(100, steps // 3)))
        return replace(base, **overrides)

    @classmethod
    def original_drn(cls, steps: int = 1500, lr_drops: tuple[float, ...] | None = None,
                     **overrides: Any) -> "TrainConfig":
        """:meth:`thesis_drn` with the original's model selection: validation every 100 steps on
        the whole 20% held-out split, the earliest best kept (``selection="original"``), and the
        training pairs deduplicated."""
        base = cls.thesis_drn(steps, lr_drops, eval_every=100, max_eval_pairs=None, selection="original",
                              deduplicate=True)
        return replace(base, **overrides)

    @classmethod
    def thesis_cnn(cls, **overrides: Any) -> "TrainConfig":
        """Thesis 4.1: lr 0.001, batch 32, weight decay 1e-4, early stopping after 1000 steps."""
        base = cls(steps=10000, batch_size=32, optimizer="adam", learning_rate=1e-3, weight_decay=1e-4,
                   eval_every=100, patience=1000)
        return replace(base, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for logs)."""
        return asdict(self)

    def warm(self) -> "TrainConfig":
        """The settings of a warm refit: ``warm_steps`` steps, the milestones and evaluation
        period scaled to them."""
        if self.warm_steps is None:
            return self
        n = self.warm_steps
        return replace(self, steps=n, lr_milestones=tuple(sorted({max(1, m * n // self.steps) for m in self.lr_milestones})),
                       eval_every=max(1, min(self.eval_every, n // 3 or 1)))


def lr_drop_steps(fractions: tuple[float, ...], steps: int) -> tuple[int, ...]:
    """The milestones (steps) of learning-rate drops at ``fractions`` of a ``steps``-step run.

    Raises :class:`TrainingError` unless the fractions are increasing, inside (0, 1), and land on
    distinct steps in [1, steps - 1].
    """
    fractions = tuple(float(f) for f in fractions)
    if not fractions or any(not 0.0 < f < 1.0 for f in fractions) or list(fractions) != sorted(set(fractions)):
        raise TrainingError(f"lr_drops must be increasing fractions inside (0, 1), got {fractions}")
    milestones = tuple(int(round(f * steps)) for f in fractions)
    if milestones[0] < 1 or milestones[-1] > steps - 1 or len(set(milestones)) != len(milestones):
        raise TrainingError(f"lr_drops {fractions} of a {steps}-step run give milestones {milestones}: "
                            f"need distinct steps in [1, {steps - 1}]")
    return milestones


# ---------------------------------------------------------------------- data helpers
def oversample_indices(labels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices into ``labels`` in which every present class occurs exactly ``max count`` times.

    Each class keeps all of its examples once and draws the shortfall with replacement; the
    result is shuffled.
    """
    labels = np.asarray(labels)
    if labels.ndim != 1:
        raise TrainingError(f"labels must be 1-D, got shape {labels.shape}")
    if len(labels) == 0:
        return np.zeros(0, dtype=np.int64)
    classes, counts = np.unique(labels, return_counts=True)
    target = int(counts.max())
    parts = []
    for c, n in zip(classes, counts):
        members = np.flatnonzero(labels == c)
        extra = rng.choice(members, size=target - int(n), replace=True) if n < target else members[:0]
        parts.append(np.concatenate([members, extra]))
    out = np.concatenate(parts).astype(np.int64)
    rng.shuffle(out)
    return out


def stratified_holdout(
    labels: np.ndarray, fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``(train, held_out)`` index arrays; each class with >= 2 examples gives
    ``max(1, round(fraction * n))`` of them (never all) to the held-out part."""
    labels = np.asarray(labels)
    if not 0.0 <= fraction < 1.0:
        raise TrainingError(f"holdout fraction must be in [0, 1), got {fraction}")
    train, held = [], []
    for c in np.unique(labels):
        members = rng.permutation(np.flatnonzero(labels == c))
        k = 0 if (fraction == 0.0 or len(members) < 2) else min(
            len(members) - 1, max(1, int(round(fraction * len(members))))
        )
        held.append(members[:k])
        train.append(members[k:])
    return _sorted_concat(train), _sorted_concat(held)


def _sorted_concat(parts: list[np.ndarray]) -> np.ndarray:
    return np.sort(np.concatenate(parts)).astype(np.int64) if parts else np.zeros(0, np.int64)


def balanced_accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean per-class recall over the classes present in ``y_true`` (1.0 for an empty set)."""
    y_true = np.asarray(y_true)
    y_pred = np.asarray(y_pred)
    if y_true.shape != y_pred.shape:
        raise TrainingError(f"y_true {y_true.shape} and y_pred {y_pred.shape} differ in shape")
    if len(y_true) == 0:
        return 1.0
    recalls = [float(np.mean(y_pred[y_true == c] == c)) for c in np.unique(y_true)]
    return float(np.mean(recalls))


def unpack_states(states: StateBatch) -> tuple[np.ndarray, np.ndarray]:
    """``(heightmaps (N, R, R) float32 metres, holding (N,) int64 in {0, 1})`` of a state dict."""
    if not isinstance(states, Mapping) or "heightmap" not in states or "holding" not in states:
        got = sorted(states) if isinstance(states, Mapping) else type(states).__name__
        raise ClassifierError(
            f"neural classifiers need states as a dict with 'heightmap' and 'holding', got {got}"
        )
    n = num_states(states)
    h = to_metres(states["heightmap"])
    if h.ndim != 3 or h.shape[1] != h.shape[2]:
        raise ClassifierError(f"heightmap must be (N, R, R), got shape {h.shape}")
    hold = np.asarray(states["holding"]).reshape(n).astype(np.int64)
    if np.any((hold != 0) & (hold != 1)):
        bad = int(hold[(hold != 0) & (hold != 1)][0])
        raise ClassifierError(f"holding must be 0 or 1, got {bad}")
    return h, hold


def deduplicate_states(heightmaps: np.ndarray, holding: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(first, inverse)``: index of one representative per distinct state, and for every
    state the position of its representative in ``first`` (exact bytes, 128-bit digests)."""
    keys = np.empty(len(heightmaps), dtype="S16")
    for i in range(len(heightmaps)):
        d = hashlib.blake2b(np.ascontiguousarray(heightmaps[i]).tobytes(), digest_size=15)
        keys[i] = d.digest() + bytes([int(holding[i])])
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first.astype(np.int64), inverse.astype(np.int64).reshape(-1)


def deduplicate_pairs(state_index: np.ndarray, actions: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Sorted indices of the first occurrence of each distinct ``(state_index, action, label)``
    triple (``state_index`` identifies states exactly, as :func:`deduplicate_states` gives it):
    the original's per-block ``utils.deduplicate`` keyed by (state bytes, hand state, action)."""
    keys = np.stack([np.asarray(state_index, np.int64), np.asarray(actions, np.int64),
                     np.asarray(labels, np.int64)], axis=1)
    if len(keys) == 0:
        return np.zeros(0, dtype=np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first).astype(np.int64)


def evaluation_due(step: int, config: TrainConfig) -> bool:
    """Whether :func:`train_pairs` evaluates on the held-out pairs after ``step`` (1-based)."""
    if config.selection == "original":
        return step > 1 and (step - 1) % config.eval_every == 0
    return step % config.eval_every == 0 or step == config.steps


# ---------------------------------------------------------------------- the loop
@dataclass
class TrainReport:
    """What one :func:`train_pairs` run did."""

    steps_run: int
    best_step: int
    best_balanced_accuracy: float
    seconds: float
    num_train: int
    num_heldout: int
    history: list[tuple[int, float, float]] = field(default_factory=list)
    """(step, held-out balanced accuracy, mean training loss since the last evaluation)."""
    num_duplicates: int = 0
    """Training pairs dropped as duplicates (``TrainConfig.deduplicate``) before the split."""
    core_seconds: float = float("nan")
    """CPU time of the fit [s], all of the process's threads (``time.process_time``; NaN in a
    report pickled before it was kept)."""
    reused: bool = False
    """The fit was not run: its result came from a cache of finished fits (seconds and
    core_seconds are then the original fit's; :mod:`abstraction.classifiers.fit_checkpoint`)."""
    earlier_seconds: float = 0.0
    """Of ``seconds``, those of the sessions before a resumed fit's last (0: not resumed)."""
    earlier_core_seconds: float = 0.0
    """Of ``core_seconds``, those of the sessions before a resumed fit's last (0: not resumed)."""


def pair_logits(
    model: nn.Module,
    images: torch.Tensor,
    holding: torch.Tensor,
    state_index: torch.Tensor,
    actions: torch.Tensor,
    symmetry: int = 0,
) -> torch.Tensor:
    """Logits ``(B, K)`` of pairs ``(images[state_index[i]], actions[i])``; one forward per
    distinct state in the batch. ``symmetry`` (a D4 element, :mod:`sim.symmetry`): the model
    sees the images under it and its pixel logits are read back in the original frame."""
    uniq, inv = torch.unique(state_index, return_inverse=True)
    all_logits = forward_in_frame(model, images[uniq], holding[uniq], symmetry)  # (U, A, K)
    return all_logits[inv, actions]


@torch.no_grad()
def eval_logits(
    model: nn.Module,
    images: torch.Tensor,
    holding: torch.Tensor,
    state_index: np.ndarray,
    actions: np.ndarray,
    batch_states: int,
    precision: str = "fp32",
) -> np.ndarray:
    """Logits ``(M, K)`` of many pairs, grouped by state, ``batch_states`` states per forward
    (under :func:`~abstraction.compute.autocast` of the resolved ``precision``)."""
    was_training = model.training
    model.eval()
    device = images.device
    uniq, inv = np.unique(state_index, return_inverse=True)
    out: np.ndarray | None = None
    for start in range(0, len(uniq), batch_states):
        sel = np.flatnonzero((inv >= start) & (inv < start + batch_states))
        s = torch.as_tensor(uniq[start : start + batch_states], device=device)
        with autocast(precision, device):
            logits = model(images[s], holding[s])
        rows = torch.as_tensor(inv[sel] - start, device=device)
        acts = torch.as_tensor(actions[sel], device=device)
        got = logits[rows, acts].float().cpu().numpy()
        if out is None:
            out = np.empty((len(state_index), got.shape[1]), dtype=np.float32)
        out[sel] = got
    model.train(was_training)
    return out if out is not None else np.zeros((0, 0), dtype=np.float32)


def copy_fitting_weights(source: nn.Module, target: nn.Module) -> int:
    """Copy into ``target`` every parameter and buffer of ``source`` with the same name and
    shape (a warm start); returns how many tensors were copied."""
    theirs = source.state_dict()
    mine = target.state_dict()
    fitting = {k: v for k, v in theirs.items() if k in mine and mine[k].shape == v.shape}
    target.load_state_dict({**mine, **fitting})
    return len(fitting)


def pair_loss(logits: torch.Tensor, labels: torch.Tensor, focal_gamma: float = 0.0) -> torch.Tensor:
    """Mean cross entropy of ``(B, K)`` logits, each term weighted by ``(1 - p_true)^focal_gamma``
    (the focal loss; 0: plain cross entropy)."""
    if focal_gamma == 0:
        return F.cross_entropy(logits, labels)
    ce = F.cross_entropy(logits, labels, reduction="none")
    return ((1.0 - torch.exp(-ce)).pow(focal_gamma) * ce).mean()


def train_pairs(
    model: nn.Module,
    images: torch.Tensor,
    holding: torch.Tensor,
    state_index: np.ndarray,
    actions: np.ndarray,
    labels: np.ndarray,
    config: TrainConfig,
    *,
    seed: int = 0,
    checkpointing: FitCheckpointing | None = None,
) -> tuple[TrainReport, np.ndarray, np.ndarray]:
    """Train ``model`` in place on pairs ``(images[state_index[i]], actions[i]) -> labels[i]``.

    Returns ``(report, held-out logits, held-out labels)`` computed with the best weights (by
    held-out balanced accuracy; when evaluations happen and which of equal ones wins:
    ``config.selection``), which are left loaded in ``model``. Without a held-out set (too little
    data) or without an evaluation the last weights are kept (and the logits are empty without a
    held-out set). With ``config.deduplicate`` repeated (state, action, label) pairs are dropped
    first (:func:`deduplicate_pairs`); ``state_index``, ``actions`` and ``labels`` are then those
    of the kept pairs.
    """
    rng = make_rng(seed)
    torch.manual_seed(seed)
    device = images.device
    precision = resolve_precision(config.precision, device)
    labels = np.asarray(labels, dtype=np.int64)
    num_duplicates = 0
    if config.deduplicate:
        keep = deduplicate_pairs(state_index, actions, labels)
        num_duplicates = len(labels) - len(keep)
        if num_duplicates:
            state_index = np.asarray(state_index)[keep]
            actions = np.asarray(actions)[keep]
            labels = labels[keep]
    train_idx, held_idx = stratified_holdout(labels, config.holdout_fraction, rng)
    pool = train_idx[oversample_indices(labels[train_idx], rng)] if config.balance else train_idx
    select_idx = held_idx
    if config.max_eval_pairs is not None and len(select_idx) > config.max_eval_pairs:
        select_idx = np.sort(rng.choice(held_idx, size=config.max_eval_pairs, replace=False))

    params = [p for p in model.parameters() if p.requires_grad]
    opt = make_optimizer(params, config.optimizer, config.learning_rate, momentum=config.momentum,
                         weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, list(config.lr_milestones), config.lr_gamma)

    key = progress_path = finished_path = None
    if checkpointing is not None:
        key = fit_key(model, images, holding, state_index, actions, labels, config, seed)
        progress_path, finished_path = checkpointing.path(key), checkpointing.finished_path(key)
        finished = load_finished_fit(finished_path, key)
        if finished is not None:  # this very fit ran before: leave what it left
            model.load_state_dict(finished.model)
            torch.set_rng_state(finished.torch_rng)
            model.eval()
            return replace(finished.report, reused=True), finished.held_logits, finished.held_labels
    t0, cpu0 = time.perf_counter(), time.process_time()
    earlier_s = earlier_core_s = 0.0
    st_all = torch.as_tensor(state_index, device=device)
    act_all = torch.as_tensor(actions, device=device)
    lab_all = torch.as_tensor(labels, device=device)
    best_acc, best_step, best_state = -1.0, 0, None
    history: list[tuple[int, float, float]] = []
    losses: list[float] = []
    order = rng.permutation(len(pool))
    cursor = 0
    step = 0
    progress = load_fit_progress(progress_path, key) if progress_path is not None else None
    if progress is not None:
        model.load_state_dict(progress.model)
        opt.load_state_dict(progress.optimizer)
        sched.load_state_dict(progress.scheduler)
        rng.bit_generator.state = progress.numpy_rng
        torch.set_rng_state(progress.torch_rng)
        order, cursor, step = progress.order, progress.cursor, progress.step
        best_acc, best_step, best_state = progress.best_accuracy, progress.best_step, progress.best_state
        history, losses = list(progress.history), list(progress.losses)
        earlier_s, earlier_core_s = progress.seconds, progress.core_seconds
    last_save = time.perf_counter()
    model.train()
    for step in range(step + 1, config.steps + 1):
        if cursor + config.batch_size > len(order):  # new epoch over the balanced pool
            order = rng.permutation(len(pool))
            cursor = 0
        batch = torch.as_tensor(pool[order[cursor : cursor + config.batch_size]], device=device)
        cursor += config.batch_size
        symmetry = int(rng.integers(8)) if config.augment == "d4" else 0
        with autocast(precision, device):
            logits = pair_logits(model, images, holding, st_all[batch], act_all[batch], symmetry)
        loss = pair_loss(logits.float(), lab_all[batch], config.focal_gamma)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if len(select_idx) and evaluation_due(step, config):
            z = eval_logits(model, images, holding, state_index[select_idx], actions[select_idx],
                            config.eval_batch_states, precision)
            acc = balanced_accuracy(labels[select_idx], z.argmax(axis=1))
            history.append((step, acc, float(np.mean(losses))))
            losses = []
            if acc > best_acc or (acc == best_acc and config.selection == "ours"):
                best_acc, best_step = acc, step
                best_state = copy.deepcopy(model.state_dict())
            elif config.patience is not None and step - best_step >= config.patience:
                break
        if checkpointing is not None and time.perf_counter() - last_save >= checkpointing.every_seconds:
            save_fit_progress(progress_path, key, FitProgress(
                step=step, model=model.state_dict(), optimizer=opt.state_dict(),
                scheduler=sched.state_dict(), numpy_rng=rng.bit_generator.state,
                torch_rng=torch.get_rng_state(), order=order, cursor=cursor, best_accuracy=best_acc,
                best_step=best_step, best_state=best_state, history=history, losses=losses,
                seconds=earlier_s + time.perf_counter() - t0,
                core_seconds=earlier_core_s + time.process_time() - cpu0))
            last_save = time.perf_counter()
    if best_state is not None:
        model.load_state_dict(best_state)
    else:
        best_step = step
    model.eval()
    if len(held_idx):
        z_held = eval_logits(model, images, holding, state_index[held_idx], actions[held_idx],
                             config.eval_batch_states, precision)
    else:
        z_held = np.zeros((0, 0), dtype=np.float32)
    report = TrainReport(
        steps_run=step,
        best_step=best_step,
        best_balanced_accuracy=float(best_acc) if best_acc >= 0 else float("nan"),
        seconds=earlier_s + time.perf_counter() - t0,
        num_train=len(train_idx),
        num_heldout=len(held_idx),
        history=history,
        num_duplicates=num_duplicates,
        core_seconds=earlier_core_s + time.process_time() - cpu0,
        earlier_seconds=earlier_s,
        earlier_core_seconds=earlier_core_s,
    )
    if finished_path is not None:
        save_finished_fit(finished_path, key, FinishedFit(model=model.state_dict(), torch_rng=torch.get_rng_state(),
                                                          report=report, held_logits=z_held,
                                                          held_labels=labels[held_idx]))
    if progress_path is not None:
        progress_path.unlink(missing_ok=True)
    return report, z_held, labels[held_idx]


# ---------------------------------------------------------------------- the classifier base
class TorchClassifier(StateActionClassifier):
    """A :class:`StateActionClassifier` backed by a torch network that scores all actions.

    Subclasses implement :meth:`build_model` (a fresh network for resolution ``R`` and ``K``
    blocks, called at every fit since OPI's block count grows) and :meth:`check_resolution`.
    After :meth:`fit`, ``temperature`` holds the calibrated softmax temperature and
    ``train_report`` the :class:`TrainReport`.
    """

    def __init__(self, num_actions: int, config: TrainConfig | None = None) -> None:
        super().__init__(num_actions)
        self.config = config if config is not None else self.default_config()
        if not isinstance(self.config, TrainConfig):
            raise TrainingError(f"config must be a TrainConfig, got {type(self.config).__name__}")
        self._resolve_compute("")
        self.model: nn.Module | None = None
        self.resolution: int | None = None
        self.temperature: float = 1.0
        self.train_report: TrainReport | None = None
        self.symmetry_votes: bool = False
        """Beyond the thesis: predictions average the (calibrated) probabilities of the table's
        eight symmetric images (:mod:`sim.symmetry`), read back in the state's frame; 8x the
        forward passes. Pixel-action networks only."""

    def __getstate__(self) -> dict[str, object]:
        # A pickle holds CPU tensors, so a fit made on a GPU loads on a machine without one.
        state = super().__getstate__()
        if self.model is not None and any(t.device.type != "cpu" for t in self.model.state_dict().values()):
            state["model"] = copy.deepcopy(self.model).to("cpu")
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        # "auto" names the device and the fastest precision of the machine that runs the classifier,
        # not of the one that pickled it: a fit pickled where bf16 has matrix units predicted 12x
        # slower on a CPU without them under the bf16 it carried (BENCHMARKS.md, "A pickled precision").
        self.__dict__.update(state)
        self._resolve_compute(f"cannot load {type(self).__name__} here: ")
        if self.model is not None:
            self.model.to(self.device)

    def _resolve_compute(self, context: str) -> None:
        """``device`` and ``precision`` from the config, on this machine (``context`` prefixes an error)."""
        try:
            self.device = resolve_device(self.config.device)
        except ComputeError as exc:
            raise TrainingError(f"{context}{exc}") from None
        self.precision = resolve_precision(self.config.precision, self.device)

    # -------------------------------------------------------------- for subclasses
    @classmethod
    def default_config(cls) -> TrainConfig:
        """Training settings used when none are given."""
        return TrainConfig()

    @abstractmethod
    def build_model(self, resolution: int, num_classes: int) -> nn.Module:
        """A new network mapping ``(images (B,1,R,R), holding (B,))`` to ``(B, A, K)`` logits."""

    def check_resolution(self, resolution: int) -> None:
        """Raise :class:`ClassifierError` if images of side ``resolution`` do not fit."""

    def inference_model(self) -> nn.Module:
        """The network prediction runs (default: the trained model itself, in eval mode)."""
        assert self.model is not None
        return self.model

    @contextlib.contextmanager
    def inference_precision(self, precision: str | None) -> Iterator[None]:
        """Predictions inside the block run in ``precision`` (resolved on this classifier's
        device; None: the training config's); training is not affected."""
        if precision is None:
            yield
            return
        try:
            resolved = resolve_precision(precision, self.device)
        except ComputeError as exc:
            raise TrainingError(str(exc)) from None
        before = self.precision
        self.precision = resolved
        try:
            yield
        finally:
            self.precision = before

    # -------------------------------------------------------------- tensors
    def _images(self, heightmaps_m: np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(heightmaps_m, device=self.device).unsqueeze(1)
        return channels_last(x * (1.0 / PUCK_HEIGHT))  # heights in puck levels (~0..num_pucks)

    def _prepare(self, states: StateBatch) -> tuple[np.ndarray, np.ndarray]:
        h, hold = unpack_states(states)
        self.check_resolution(h.shape[1])
        if self.resolution is not None and self.model is not None and h.shape[1] != self.resolution:
            raise ClassifierError(
                f"{type(self).__name__} was fitted on {self.resolution} px states, got "
                f"{h.shape[1]} px"
            )
        return h, hold

    # -------------------------------------------------------------- interface
    def _fit(
        self, states: StateBatch, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int
    ) -> None:
        h, hold = unpack_states(states)
        self.check_resolution(h.shape[1])
        first, inverse = deduplicate_states(h, hold)
        torch.manual_seed(seed)
        previous = self.model if self.config.warm_steps is not None and self.resolution == int(h.shape[1]) else None
        self.resolution = int(h.shape[1])
        self.model = self.build_model(self.resolution, num_classes).to(self.device, memory_format=torch.channels_last)
        config = self.config
        if previous is not None:
            self.warm_tensors = copy_fitting_weights(previous, self.model)
            config = self.config.warm()
        self.temperature = 1.0
        images = self._images(h[first])
        holding = torch.as_tensor(hold[first], device=self.device)
        if num_classes == 1:  # one block: every network output is certain, nothing to learn
            self.train_report = TrainReport(0, 0, 1.0, 0.0, len(labels), 0)
            return
        self.train_report, z_held, y_held = train_pairs(
            self.model, images, holding, inverse, actions, labels, config, seed=seed,
            checkpointing=None if self.fit_progress is None else FitCheckpointing(*self.fit_progress),
        )
        if self.config.calibrate and len(y_held) and num_classes > 1:
            self.temperature = fit_temperature(z_held, y_held)

    @torch.no_grad()
    def logits(self, states: StateBatch) -> np.ndarray:
        """Uncalibrated logits ``(N, num_actions, K)`` of every action of every state."""
        if self.model is None:
            raise ClassifierError(f"{type(self).__name__} has no model; call fit first")
        return self._forward_all(states, temperature=None)

    @torch.no_grad()
    def _predict_proba(self, states: StateBatch) -> np.ndarray:
        return self._forward_all(states, temperature=self.temperature)

    def _forward_all(self, states: StateBatch, temperature: float | None) -> np.ndarray:
        assert self.model is not None and self.num_classes is not None
        h, hold = self._prepare(states)
        self.model.eval()
        model = self.inference_model()
        out = np.empty((len(h), self.num_actions, self.num_classes), dtype=np.float32)
        bs = self.config.eval_batch_states
        views = D4 if self.symmetry_votes else (0,)
        for start in range(0, len(h), bs):
            x = self._images(h[start : start + bs])
            hand = torch.as_tensor(hold[start : start + bs], device=self.device)
            total = None
            for k in views:
                with autocast(self.precision, self.device):
                    z = forward_in_frame(model, x, hand, k)
                z = z.float()
                if temperature is not None:
                    z = torch.softmax(z / temperature, dim=-1)
                total = z if total is None else total + z
            assert total is not None
            if len(views) > 1:  # the single-view path (the default) skips a pass over the output
                total = total / len(views)
            out[start : start + bs] = total.cpu().numpy()
        return out
