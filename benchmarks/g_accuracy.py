"""The classifier g, measured (issue 17): the DRN against a reference partition that is not g's.

Per task (stack, component, stairs; 3 pucks) and resolution:

1. **Reference partition** (:mod:`experiments.exact_reference`). States come from episodes of a mixed policy (the scripted solver half
   the time, else a random *outcome*: one of the state's distinct outcomes drawn uniformly, then
   one of its pixels), so goal-near states and every kind of action occur. Every pixel action of
   every state is resolved with the world rules (:mod:`sim.rules`, the kinematic executor's). A
   world state's *descriptor* is (hand state, stack heights, which stack bases are neighbours,
   i.e. rims within :data:`sim.tasks.COMPONENT_GAP`), canonical under relabelling the stacks; it
   decides every task's goal. The finite MDP whose states are descriptors and whose actions are
   the outcome descriptors seen from them (closed: an outcome never seen as a state is resolved
   from its concrete outcome state) is minimised exactly (:func:`abstraction.exact.minimize`):
   its coarsest reward-respecting SSP partition is the reference. The block of a pair (s, a) is
   that of (descriptor(s), descriptor(outcome of a in s)) -- the block of its true outcome.
2. **Dataset.** Training states with ``pairs_per_state`` labelled actions each (half uniform
   pixels, half drawn block by block so rare blocks occur), plus ``duplicate_fraction`` repeated
   no-op pairs, the repeats a stuck DQN leaves in OPI's data (what deduplication removes);
   held-out states, disjoint, scored on **every** pixel. With ``pairs="experience"`` each
   training state gives the one pair its episode took, and whole episodes are scripted (with
   ``scripted_epsilon`` random pixels) or random, as OPI's data comes from the campaigns'
   collection: a goal-able state is then mostly seen followed by its goal action, the confound
   that lets g learn states instead of pixels (REPRODUCTION.md, "what stops stairs' splits").
3. **g.** :class:`~abstraction.classifiers.drn.DRNClassifier` with
   ``TrainConfig.thesis_drn(steps)`` per step budget, the issue's switches selectable
   (``deduplicate``, ``selection``, ``max_eval_pairs``, ``eval_every``, training ``precision``);
   its cost in core-seconds (process CPU time, all threads) and wall seconds.
4. **Scores.** Held-out balanced accuracy over all pixels (mean per-block recall) and plain
   accuracy; per T_c the confident-and-wrong pixel rate (max-probability >= T_c, argmax not the
   true block) and the share of states with at least one such pixel; per confidence rule
   (:data:`abstraction.opi.CONFIDENCE_RULES`) the share of states whose projected block set
   (:func:`abstraction.opi.block_sets`) is not the true one and, for the original rules, the share
   counted toward T_a; the reference quotient MDP's policy acting through g
   (:class:`~abstraction.quotient.QuotientPolicy`): success rate, the share of chosen actions whose
   true block is not the block g chose them for, and of those whose outcome the reference never
   saw. The held-out scores and the policy run in ``eval_precisions`` (the projection-precision
   switch). An oracle g (the true labels, one-hot) is scored on the same data: accuracy 1 by
   construction; its policy is the reference partition's ceiling. Two further readings of the
   same fit, each off by default (beyond the thesis): under its fit's block frequencies
   (``prior_corrected``) and by the vote of the table's eight symmetric images (``symmetry_vote``).
5. **The input's ceiling** (``image_ceiling`` draws; off by default). g sees a height map and the
   hand flag, not the world state: the held puck's radius and where within its pixels each
   visible puck lies are unknown to it, and a placement's block can depend on both. Each held-out
   state's posterior is sampled (:func:`sim.image_posterior.posterior_draws`) and every draw
   labelled with the world rules; the share of draws per block is the Bayes classifier of the
   input, estimated, scored like any g (:class:`PosteriorClassifier`), once with only the held
   radius unknown (every visible puck exact: more than the image tells, so an upper estimate)
   and once with the image alone; each as the posterior's argmax (the best plain accuracy) and
   reweighted by the held-out block frequencies (the best balanced accuracy). No g of that input
   is expected to beat them.
6. **Where g errs against the blocks' boundaries** (``boundary_jitters``; off by default). Each
   held-out pixel is classed by the smallest listed distance at which moving the pucks (every
   stack in a random direction, ``boundary_draws`` moves) changes its true block
   (:func:`boundary_classes`), and g's error rate is counted per class and true block
   (:func:`score_boundary`): errors on pixels that change within a pixel or two are a boundary
   drawn slightly off; errors on pixels that no move changes are a relation not learned.

Run (full; hours on one core): ``.venv/bin/python -m benchmarks.g_accuracy``; runs split by task
or budget (``--tasks stack --out A.json`` ...) are joined with ``--merge A.json B.json --out C.json``,
which also prints a Markdown table of every g. A stopped run resumes: the results file it wrote
after each g holds what ``--resume`` takes, and the fit in flight saved its progress every minute
under ``checkpoints/`` beside ``--out`` (:func:`fit_progress_stem`), from which the same fit
continues to the weights an uninterrupted one ends with. A smoke run:
``.venv/bin/python -m benchmarks.g_accuracy --quick --out /tmp/g.json``. Writes JSON (default
``benchmarks/results/g_accuracy.json``) and a PNG beside it (balanced accuracy against
core-seconds).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Iterator
from typing import Any, Callable

import numpy as np

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.base import StateActionClassifier
from abstraction.opi import CONFIDENCE_RULES, ORIGINAL_RULES, block_sets
from abstraction.classifiers.registry import classifier_kinds
from abstraction.classifiers.training import AUGMENTATIONS, lr_drop_steps
from abstraction.quotient import ACTING_RULES, QuotientPolicy
from abstraction.transitions import StateBatch
from agents.quotient_agent import evaluation_seeds, obs_batch
from envs.task_table import TaskSpec
from experiments.exact_reference import (
    Descriptors,
    Reference,
    StateRecord,
    build_reference,
    generate_states,
    held_batch,
)
from sim.heights import to_millimetres
from sim.image_posterior import obeys_world_rules, posterior_draws
from sim.seeding import make_rng
from sim.state import WorldState

RESULTS = Path(__file__).resolve().parent / "results" / "g_accuracy.json"
PAIR_KINDS = ("designed", "experience", "boundary")
"""How training pairs are drawn (``GBenchConfig.pairs``)."""
EVAL_BATCH = 16
"""States per predict_proba call when scoring held-out states."""


# ---------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class Variant:
    """g's training switches (issue 17 item 1) that one run of g uses."""

    deduplicate: bool = True
    selection: str = "ours"
    max_eval_pairs: int | None = 2000
    eval_every: int | None = None
    """None: ``thesis_drn``'s (every min(100, steps/3) steps)."""
    classifier: str = "drn"
    """Classifier kind (:mod:`abstraction.classifiers.registry`): drn, drn_coord, drn_context, drn_d4, drn_ensemble3, drn_context_ensemble3, drn_context_pool2, drn_context_product, drn_context_attention, drn_context_relation, drn_context_relation_fine."""
    patience: int | None = None
    """Stop a fit this many steps after its best held-out score (a validation plateau); None: never."""
    warm_from: int | None = None
    """Warm start (OPI's later iterations with ``warm_steps``): g is first fitted this many steps on
    the reward partition (OPI's first iteration: reward-10 blocks against the rest), then refitted
    from those weights on the reference labels for each step budget; the refit's cost is the
    iteration's. None: every fit from scratch."""
    augment: str = "none"
    """``TrainConfig.augment``: ``"d4"`` trains on the table's eight symmetric images of each pair."""
    lr_drops: tuple[float, ...] | None = None
    """Beyond the thesis: the fractions of each fit at which the learning rate drops tenfold
    (``TrainConfig.thesis_drn``'s ``lr_drops``); None: the thesis's thirds."""
    focal_gamma: float = 0.0
    """Beyond the thesis: ``TrainConfig.focal_gamma`` (the focal loss's exponent); 0: plain cross entropy."""

    @property
    def name(self) -> str:
        parts = [f"dedup={'on' if self.deduplicate else 'off'}", f"sel={self.selection}",
                 f"eval_pairs={'all' if self.max_eval_pairs is None else self.max_eval_pairs}"]
        if self.eval_every is not None:
            parts.append(f"every={self.eval_every}")
        if self.classifier != "drn":
            parts.append(f"g={self.classifier}")
        if self.patience is not None:
            parts.append(f"patience={self.patience}")
        if self.warm_from is not None:
            parts.append(f"warm_from={self.warm_from}")
        if self.augment != "none":
            parts.append(f"aug={self.augment}")
        if self.lr_drops is not None:
            parts.append("lr_drops=" + "/".join(f"{f:g}" for f in self.lr_drops))
        if self.focal_gamma:
            parts.append(f"focal={self.focal_gamma:g}")
        return ",".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict, ``lr_drops`` left out when None and ``focal_gamma`` when 0 (as
        files before the fields)."""
        out = dataclasses.asdict(self)
        if not self.focal_gamma:
            del out["focal_gamma"]
        if self.lr_drops is None:
            del out["lr_drops"]
        else:
            out["lr_drops"] = list(self.lr_drops)
        return out


MIN_FIT_STEPS = 3
"""The fewest steps of a fit: ``TrainConfig.thesis_drn`` drops the learning rate at 1/3 and 2/3."""


@dataclass(frozen=True)
class GBenchConfig:
    """What :func:`run_benchmark` measures (defaults: the full run)."""

    tasks: tuple[str, ...] = ("stack", "component", "stairs")
    num_pucks: int = 3
    resolutions: tuple[int, ...] = (56, 112)
    steps: tuple[int, ...] = (100, 250, 500, 1000, 1500)
    train_states: int = 1500
    heldout_states: int = 300
    pairs_per_state: int = 4
    duplicate_fraction: float = 0.2
    scripted_prob: float = 0.5
    """Share of the generating policy's steps (``pairs="designed"``) or episodes (``"experience"``)
    that the scripted solver plays; the rest take a random outcome."""
    pairs: str = "designed"
    """Training pairs: designed (``pairs_per_state`` per state, half uniform pixels, half drawn block
    by block so every block occurs) or experience (one per state, the action its generating episode
    took, as OPI's dataset holds; whole episodes are scripted, as the campaigns' collection plays
    them, so g can learn a goal-able state's visits instead of its pixels) or boundary (beyond the
    thesis, a diagnostic: the designed pairs plus ``pairs_per_state // 2`` more per state drawn
    among the pixels whose block changes when the pucks move any of ``boundary_jitters`` but the
    largest, :func:`boundary_classes`; needs two or more jitters)."""
    scripted_epsilon: float = 0.0
    """With ``pairs="experience"``: in the scripted episodes a uniformly random pixel with this
    probability instead of the solver's action (the campaigns' ``--scripted-epsilon``)."""
    episodes: int = 50
    seed: int = 0
    batch_size: int = 64
    precision: str = "auto"
    """g's training precision."""
    variants: tuple[Variant, ...] = (Variant(),)
    thresholds: tuple[float, ...] = (0.5, 0.9, 0.99)
    """T_c values of the confident-and-wrong rates and the block-set errors."""
    confidence_rules: tuple[str, ...] = ("ours", "original")
    policy_threshold: float = 0.9
    """T_c of the quotient policy (the original rules do not apply it when acting)."""
    acting_rules: tuple[str, ...] = ("proportional",)
    """How the policy picks an action of its block (abstraction.quotient.ACTING_RULES): each one a run."""
    eval_precisions: tuple[str | None, ...] = (None,)
    """Precisions of the held-out scoring; the policy runs in the first. None: g's own."""
    min_block_area: int = 1
    """Robust projection of the held-out scoring: blocks a state predicts on fewer pixels are dropped."""
    policy_block_areas: tuple[int, ...] | None = None
    """``min_block_area`` values of the policy runs, each one a run (None: ``min_block_area`` alone);
    the policy needs no refit to try another, so one g is scored under several."""
    prior_corrected: bool = False
    """Score every g a second time read under its fit's block frequencies (``prior_correction``,
    :func:`abstraction.classifiers.base.correct_for_prior`; beyond the thesis), in
    ``prior_corrected`` (a warm variant's reward fit too, in ``reward_fit_prior_corrected``): one
    fit, both readings."""
    symmetry_vote: bool = False
    """Score every g a second time predicting by the vote of the table's eight symmetric images
    (``symmetry_votes``, test-time D4; beyond the thesis), in ``symmetry_vote``: one fit, both
    readings; eight forward passes a prediction. Off in every run before 2026-12-22, whose files
    lack the field."""
    refine_holding: bool = True
    """Key holding states also by the descriptors their placements reach (:class:`Descriptors`)."""
    refine_empty: bool = False
    """Key hand-empty states also by the keys their picks reach (:class:`Descriptors`; off in
    every run before 2026-12-21, whose files lack the field)."""
    oracle: bool = True
    image_ceiling: int = 0
    """Posterior draws per held-out state for the input's ceiling (:func:`image_ceiling`; 0: not
    measured; off in every run before 2026-12-21 evening, whose files lack the field)."""
    threads: int = 1
    boundary_jitters: tuple[float, ...] = ()
    """Distances [px], increasing, for the boundary measure (:func:`boundary_classes`): every
    held-out pixel is classed by the smallest of them at which moving the pucks changes its true
    block, and g's errors are counted per class (empty: not measured; the files written before the
    field lack it)."""
    boundary_draws: int = 4
    """Random moves of the pucks per held-out state and distance, for the boundary measure."""

    def __post_init__(self) -> None:
        if self.pairs not in PAIR_KINDS:
            raise ValueError(f"pairs must be one of {PAIR_KINDS}, got {self.pairs!r}")
        for name in ("scripted_prob", "scripted_epsilon"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.pairs == "boundary" and len(self.boundary_jitters) < 2:
            raise ValueError(f"pairs='boundary' needs two or more boundary_jitters, got {list(self.boundary_jitters)}")
        if self.scripted_epsilon and self.pairs != "experience":
            raise ValueError(f"scripted_epsilon {self.scripted_epsilon!r} needs pairs='experience'")
        # refused here, not after the labelling (minutes at 56 px, more at 112)
        if any(j <= 0 for j in self.boundary_jitters) or list(self.boundary_jitters) != sorted(set(self.boundary_jitters)):
            raise ValueError(f"boundary_jitters must be positive and increasing [px], got {list(self.boundary_jitters)}")
        if self.boundary_draws < 1:
            raise ValueError(f"boundary_draws must be >= 1, got {self.boundary_draws!r}")
        if self.image_ceiling < 0:
            raise ValueError(f"image_ceiling must be >= 0 draws, got {self.image_ceiling!r}")
        if any(s < 1 for s in self.steps):
            raise ValueError(f"steps must be >= 1, got {list(self.steps)}")
        short = [s for s in self.steps if s < MIN_FIT_STEPS]
        if short and any(v.warm_from is None for v in self.variants):
            raise ValueError(f"steps {short} are below {MIN_FIT_STEPS}, the fewest the thesis DRN schedule runs")
        for v in self.variants:
            if v.lr_drops is not None:
                for n in ({v.warm_from} if v.warm_from is not None else set()) | set(self.steps):
                    lr_drop_steps(v.lr_drops, n)  # refused here, not after the labelling
            if v.warm_from is not None and v.warm_from < MIN_FIT_STEPS:
                raise ValueError(f"warm_from {v.warm_from} is below {MIN_FIT_STEPS}, the fewest the thesis "
                                 f"DRN schedule runs")

    @classmethod
    def quick(cls, **overrides: Any) -> "GBenchConfig":
        """A smoke run of a minute or two on one core: 56 px, tiny data, 5 and 10 DRN steps."""
        base = cls(resolutions=(56,), steps=(5, 10), train_states=30, heldout_states=8, pairs_per_state=4,
                   episodes=2, batch_size=16, thresholds=(0.5, 0.9))
        return dataclasses.replace(base, **overrides)


# ---------------------------------------------------------------------- the oracle g
def _state_key(heightmap: np.ndarray, holding: int) -> bytes:
    return np.ascontiguousarray(to_millimetres(heightmap, np.uint16)).tobytes() + bytes([int(holding)])


class OracleClassifier(StateActionClassifier):
    """g that knows the reference labels of registered states (one-hot; unknown: uniform)."""

    def __init__(self, num_actions: int, num_classes: int) -> None:
        super().__init__(num_actions)
        self.num_classes = num_classes
        self.maps: dict[bytes, np.ndarray] = {}

    def register(self, heightmap: np.ndarray, holding: int, labels: np.ndarray) -> None:
        self.maps[_state_key(heightmap, holding)] = np.asarray(labels, dtype=np.int64)

    def _fit(self, states, actions, labels, num_classes, *, seed):  # pragma: no cover - never trained
        raise NotImplementedError

    def _predict_proba(self, states: StateBatch) -> np.ndarray:
        h, hold = np.asarray(states["heightmap"]), np.asarray(states["holding"]).reshape(-1)
        assert self.num_classes is not None
        out = np.full((len(h), self.num_actions, self.num_classes), 1.0 / self.num_classes, np.float32)
        for i in range(len(h)):
            stored = self.maps.get(_state_key(h[i], int(hold[i])))
            if stored is not None:
                self._fill(out[i], stored)
        return out

    @staticmethod
    def _fill(proba: np.ndarray, labels: np.ndarray) -> None:
        """Write what a state registered (here its labels, one-hot; -1 rows stay uniform) into its
        (A, C) ``proba``."""
        known = labels >= 0
        proba[known] = 0.0
        proba[np.flatnonzero(known), labels[known]] = 1.0


class PosteriorClassifier(OracleClassifier):
    """g that knows, for registered states, the share of posterior draws whose true block is each
    block (:func:`image_ceiling`): the Bayes classifier of the observation, estimated."""

    def register_votes(self, heightmap: np.ndarray, holding: int, votes: np.ndarray) -> None:
        """``votes``: (A, C) draws per block; an action no draw labelled gets a uniform row."""
        votes = np.asarray(votes, dtype=np.float32)
        counted = votes.sum(axis=1, keepdims=True)
        proba = np.where(counted > 0, votes / np.maximum(counted, 1.0), np.float32(1.0 / votes.shape[1]))
        self.maps[_state_key(heightmap, holding)] = proba.astype(np.float32)

    @staticmethod
    def _fill(proba: np.ndarray, stored: np.ndarray) -> None:
        proba[:] = stored


# ---------------------------------------------------------------------- data sets
@dataclass
class Dataset:
    """Labelled pairs of the training states and the held-out states with all their labels."""

    states: dict[str, np.ndarray]  # one row per pair
    actions: np.ndarray
    labels: np.ndarray
    num_duplicates: int
    held: list[StateRecord]
    held_labels: np.ndarray  # (H, A)
    train_records: list[StateRecord] = field(default_factory=list)


def make_dataset(reference: Reference, train: list[StateRecord], held: list[StateRecord],
                 pairs_per_state: int, duplicate_fraction: float, rng: np.random.Generator,
                 pairs: str = "designed", near: np.ndarray | None = None) -> Dataset:
    """The labelled training pairs (``pairs``: see :attr:`GBenchConfig.pairs`) and the held-out
    states; ``near``: with ``pairs="boundary"``, the ``(len(train), A)`` mask of the pixels near a
    change of block."""
    rows, acts, labs = [], [], []
    for i, rec in enumerate(train):
        lab = reference.labels(rec)
        if pairs == "experience":
            if lab[rec.action] >= 0:
                rows.append(i)
                acts.append(rec.action)
                labs.append(int(lab[rec.action]))
            continue
        known = np.flatnonzero(lab >= 0)
        if not known.size:
            continue
        n_uniform = pairs_per_state // 2
        chosen = list(known[rng.integers(len(known), size=n_uniform)])
        present = np.unique(lab[known])
        for _ in range(pairs_per_state - n_uniform):
            b = present[rng.integers(len(present))]
            cand = np.flatnonzero(lab == b)
            chosen.append(cand[rng.integers(len(cand))])
        if pairs == "boundary":
            close = np.flatnonzero(near[i] & (lab >= 0))
            if close.size:
                chosen.extend(close[rng.integers(len(close), size=pairs_per_state // 2)])
        for a in chosen:
            rows.append(i)
            acts.append(int(a))
            labs.append(int(lab[a]))
    rows_a, acts_a, labs_a = np.asarray(rows), np.asarray(acts, np.int64), np.asarray(labs, np.int64)
    noop = np.flatnonzero([train[r].outcomes[a] == train[r].desc for r, a in zip(rows, acts)])
    n_dup = int(round(duplicate_fraction * len(rows_a))) if noop.size else 0
    if n_dup:
        extra = noop[rng.integers(noop.size, size=n_dup)]
        rows_a, acts_a, labs_a = (np.concatenate([x, x[extra]]) for x in (rows_a, acts_a, labs_a))
    states = {"heightmap": np.stack([train[r].heightmap for r in rows_a]),
              "holding": np.array([train[r].holding for r in rows_a], dtype=np.int8)}
    held_labels = np.stack([reference.labels(r) for r in held]) if held else np.zeros((0, 0), np.int64)
    return Dataset(states, acts_a, labs_a, n_dup, held, held_labels, train)


# ---------------------------------------------------------------------- scores
def score_heldout(clf: StateActionClassifier, data: Dataset, num_blocks: int, thresholds: tuple[float, ...],
                  confidence_rules: tuple[str, ...], min_block_area: int = 1,
                  precision: str | None = None) -> dict[str, Any]:
    """g on every pixel of every held-out state (see the module docstring)."""
    correct = np.zeros(num_blocks, np.int64)
    total = np.zeros(num_blocks, np.int64)
    conf_wrong = {tc: 0 for tc in thresholds}
    states_conf_wrong = {tc: 0 for tc in thresholds}
    key_err = {(r, tc): 0 for r in confidence_rules for tc in thresholds}
    counted = {(r, tc): 0 for r in confidence_rules if r in ORIGINAL_RULES for tc in thresholds}
    pixels = 0
    n_states = len(data.held)
    with clf.inference_precision(precision):
        for start in range(0, n_states, EVAL_BATCH):
            recs = data.held[start : start + EVAL_BATCH]
            lab = data.held_labels[start : start + EVAL_BATCH]
            proba = clf.predict_proba(held_batch(recs))
            pred = proba.argmax(-1)
            conf = proba.max(-1)
            known = lab >= 0
            pixels += int(known.sum())
            np.add.at(total, lab[known], 1)
            np.add.at(correct, lab[known], (pred == lab)[known].astype(np.int64))
            wrong = known & (pred != lab)
            true_sets = np.zeros((len(recs), num_blocks), bool)
            r_idx, a_idx = np.nonzero(known)
            true_sets[r_idx, lab[r_idx, a_idx]] = True
            for tc in thresholds:
                cw = wrong & (conf >= tc)
                conf_wrong[tc] += int(cw.sum())
                states_conf_wrong[tc] += int(cw.any(axis=1).sum())
                for rule in confidence_rules:
                    sets, rel = block_sets(proba, None, tc, None, min_block_area, rule)
                    key_err[(rule, tc)] += int((sets != true_sets).any(axis=1).sum())
                    if rule in ORIGINAL_RULES:
                        counted[(rule, tc)] += int(rel.sum())
    present = total > 0
    recalls = correct[present] / total[present]
    out: dict[str, Any] = {
        "states": n_states, "pixels": pixels,
        "balanced_accuracy": float(recalls.mean()) if recalls.size else 1.0,
        "accuracy": float(correct.sum() / max(pixels, 1)),
        "per_block_recall": {int(b): float(correct[b] / total[b]) for b in np.flatnonzero(present)},
        "by_threshold": [],
    }
    for tc in thresholds:
        per_state = max(n_states, 1)
        row: dict[str, Any] = {
            "T_c": tc, "confident_wrong_rate": conf_wrong[tc] / max(pixels, 1),
            "states_with_confident_wrong": states_conf_wrong[tc] / per_state,
            "block_set_error": {r: key_err[(r, tc)] / per_state for r in confidence_rules},
            "counted_share": {r: counted[(r, tc)] / per_state for r in confidence_rules
                              if r in ORIGINAL_RULES},
        }
        out["by_threshold"].append(row)
    return out


def score_reward_fit(clf: StateActionClassifier, reference: Reference, data: Dataset,
                     config: GBenchConfig) -> dict[str, Any]:
    """A warm variant's first fit -- g on the reward partition (goal-reaching actions against the
    rest), OPI's first iteration -- scored on every held-out pixel against the true reward labels.
    Its ``block_set_error`` is the share of held-out states where g's confident goal block is
    present and the state has no goal action, or the reverse: the states OPI's first split cannot
    tell apart (REPRODUCTION.md, "what stops stairs' splits")."""
    held_labels = np.where(data.held_labels >= 0, reference.rewarding[np.maximum(data.held_labels, 0)], -1)
    relabelled = dataclasses.replace(data, held_labels=held_labels)
    return score_heldout(clf, relabelled, 2, config.thresholds, config.confidence_rules, config.min_block_area,
                         config.eval_precisions[0])


def evaluate_policy(clf: StateActionClassifier, env: Any, reference: Reference, *, episodes: int, seed: int,
                    confidence_rule: str, threshold: float, min_block_area: int = 1,
                    precision: str | None = None, oracle: OracleClassifier | None = None,
                    acting_rule: str = "proportional") -> dict[str, Any]:
    """The reference quotient MDP's policy acting through ``clf`` (``oracle``: ``clf`` is an oracle
    whose labels are registered before each step).

    Besides the success rate, each step is read against the reference: ``wrong_block_share``, the
    steps whose action's true block is not g's (g wrong where it acted), and
    ``suboptimal_share``, the steps whose action's true block has a lower quotient value than the
    best block the state truly offers; of those, ``missed_best_share`` counts the ones where g was
    right where it acted, so the policy chose another block because g did not show the best one
    (at ``threshold``, under ``confidence_rule``)."""
    policy = QuotientPolicy(reference.quotient, reference.values, threshold, min_block_area, confidence_rule,
                            acting_rule)
    block_q = reference.values.block_q
    rng = make_rng(seed)
    successes, steps, mismatched, unknown, suboptimal, missed = 0, 0, 0, 0, 0, 0
    with clf.inference_precision(precision):
        for reset_seed in evaluation_seeds(seed, episodes):
            obs, _ = env.reset(seed=reset_seed)
            while True:
                state = env.unwrapped.state
                batch = obs_batch([obs])
                truth = reference.label_map(state)
                if oracle is not None:
                    oracle.register(batch["heightmap"][0], int(batch["holding"][0]), truth)
                proba = clf.predict_proba(batch)
                action = int(policy.act(proba, rng)[0])
                true = reference.label_of(state, action)
                steps += 1
                g_right = true >= 0 and true == int(proba[0, action].argmax())
                if true < 0:
                    unknown += 1
                elif not g_right:
                    mismatched += 1
                offered = truth[truth >= 0]
                if true >= 0 and offered.size and block_q[true] < block_q[offered].max() - 1e-9:
                    suboptimal += 1
                    missed += int(g_right)
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated:
                    successes += 1
                if terminated or truncated:
                    break
    return {"confidence_rule": confidence_rule, "acting_rule": acting_rule, "T_c": threshold,
            "min_block_area": min_block_area, "episodes": episodes,
            "success_rate": successes / episodes, "steps": steps,
            "wrong_block_share": mismatched / max(steps, 1), "unknown_outcome_share": unknown / max(steps, 1),
            "suboptimal_share": suboptimal / max(steps, 1), "missed_best_share": missed / max(steps, 1)}


def policy_runs(config: GBenchConfig) -> list[tuple[str, float, str, int]]:
    """(rule, T_c, acting rule, min block area) of the policy evaluations: each T_c rule once (the
    original rules ignore T_c) with each acting rule and each robust-projection area."""
    areas = config.policy_block_areas or (config.min_block_area,)
    return [(r, config.policy_threshold, a, m) for m in areas for r in config.confidence_rules
            for a in config.acting_rules]


def corrected(clf: StateActionClassifier) -> StateActionClassifier:
    """A copy of ``clf`` read under its fit's block frequencies (``prior_correction`` on)."""
    out = copy.copy(clf)
    out.prior_correction = True
    return out


def voted(clf: StateActionClassifier) -> StateActionClassifier:
    """A copy of ``clf`` that predicts by the vote of the eight symmetric images of each state
    (``symmetry_votes`` on; an ensemble's members each vote). Raises ``ValueError`` for a g that
    cannot (no pixel-logit map to read back in the recorded frame)."""
    members = getattr(clf, "members", None)
    out = copy.copy(clf)
    if members is not None:
        out.members = [voted(m) for m in members]
        return out
    if not hasattr(clf, "symmetry_votes"):
        raise ValueError(f"{type(clf).__name__} cannot predict by a symmetry vote")
    out.symmetry_votes = True
    return out


def score(clf: StateActionClassifier, env: Any, reference: Reference, data: Dataset, config: GBenchConfig,
          oracle: OracleClassifier | None = None) -> dict[str, Any]:
    held = {str(p): score_heldout(clf, data, reference.num_blocks, config.thresholds, config.confidence_rules,
                                  config.min_block_area, p) for p in config.eval_precisions}
    policy = [evaluate_policy(clf, env, reference, episodes=config.episodes, seed=config.seed,
                              confidence_rule=r, threshold=tc, min_block_area=m,
                              precision=config.eval_precisions[0], oracle=oracle, acting_rule=a)
              for r, tc, a, m in policy_runs(config)]
    return {"heldout": held, "policy": policy}


def image_ceiling(env: Any, reference: Reference, data: Dataset, config: GBenchConfig,
                  classes: np.ndarray | None = None) -> dict[str, Any]:
    """The Bayes classifier of g's input on the held-out states, estimated from
    ``config.image_ceiling`` posterior draws per state, scored like a g (held-out scores only):
    ``held_radius`` redraws the held puck's radius alone, ``image`` also moves every visible puck
    within its pixels. Each is scored twice: as the posterior's argmax (the rule of the best plain
    accuracy) and, under ``balanced``, as the argmax of the posterior over the held-out pixels'
    block frequencies (the rule of the best balanced accuracy, which a class-balanced g aims at).
    ``unlabelled_share``: the share of (draw, labelled pixel) pairs whose outcome the reference
    never saw (no vote). With ``classes`` (:func:`boundary_classes`) each is also scored by
    boundary class (:func:`score_boundary`), the errors no classifier of the input avoids."""
    u = env.unwrapped
    num_actions, nb = len(u._action_xy), reference.num_blocks
    known = data.held_labels >= 0
    frequency = np.bincount(data.held_labels[known], minlength=nb).astype(np.float64)
    weight = np.where(frequency > 0, frequency.sum() / np.maximum(frequency, 1.0), 0.0).astype(np.float32)
    out: dict[str, Any] = {"draws": config.image_ceiling}
    for name, visible in (("held_radius", False), ("image", True)):
        t0 = time.perf_counter()
        rng = make_rng(config.seed * 1000 + 4)
        plain, balanced = PosteriorClassifier(num_actions, nb), PosteriorClassifier(num_actions, nb)
        missing = counted = 0
        for rec, truth in zip(data.held, data.held_labels):
            votes = np.zeros((num_actions, nb), np.float32)
            labelled = truth >= 0
            for draw in posterior_draws(rec.world, u.workspace, u.radius_range, rng, config.image_ceiling,
                                        visible=visible):
                lab = reference.label_map(draw)
                ok = lab >= 0
                votes[np.flatnonzero(ok), lab[ok]] += 1
                missing += int((labelled & ~ok).sum())
                counted += int(labelled.sum())
            plain.register_votes(rec.heightmap, rec.holding, votes)
            balanced.register_votes(rec.heightmap, rec.holding, votes * weight)
        scores = {key: score_heldout(clf, data, nb, config.thresholds, config.confidence_rules,
                                     config.min_block_area) for key, clf in (("plain", plain), ("balanced", balanced))}
        if classes is not None:
            for key, clf in (("plain", plain), ("balanced", balanced)):
                scores[key]["boundary"] = score_boundary(clf, data, classes, config)
        out[name] = {**scores["plain"], "balanced": scores["balanced"], "unlabelled_share": missing / max(counted, 1),
                     "seconds": time.perf_counter() - t0}
    return out


# ---------------------------------------------------------------------- g
FIT_SAVE_SECONDS = 60.0
"""Wall-clock seconds between two saves of a fit's progress (:func:`train_g`)."""


def moved_pucks(state: WorldState, workspace: Any, rng: np.random.Generator, distance: float,
                draws: int, tries: int = 20) -> Iterator[WorldState]:
    """Up to ``draws`` states in which every stack of ``state`` has moved ``distance`` [m] in its
    own uniformly random direction (a stack's pucks together; the held puck stays held), each
    obeying the world rules; a draw with no valid move in ``tries`` proposals is skipped."""
    stacks = [np.asarray(s) for s in state.stacks()]
    for _ in range(draws):
        for _ in range(tries):
            moved = state.copy()
            for stack in stacks:
                angle = rng.uniform(0.0, 2.0 * np.pi)
                moved.positions[stack] += distance * np.array([np.cos(angle), np.sin(angle)])
            if obeys_world_rules(moved, workspace):
                yield moved
                break


def boundary_classes(env: Any, reference: Reference, data: Dataset, config: GBenchConfig) -> np.ndarray:
    """``(H, A)`` class of every held-out pixel by how near its state lies to a change of its
    true block: ``k`` when moving the pucks ``config.boundary_jitters[k]`` pixels (and no fewer of
    the listed distances) changes it in one of ``config.boundary_draws`` random moves,
    ``len(boundary_jitters)`` when none of the moves changes it, -1 where the block is unknown.

    Near a rim, a pixel's block changes with any move; a block that depends on a distance between
    pucks (component's picks: whether the two pucks left can be joined) changes only where that
    distance is near its threshold. g's errors by class tell a boundary it draws in the wrong
    place by a pixel or two from one it has not learned."""
    return boundary_classes_of(env, reference, data.held, data.held_labels, config,
                               make_rng(config.seed * 1000 + 5))


def boundary_classes_of(env: Any, reference: Reference, records: list[StateRecord], labels: np.ndarray,
                        config: GBenchConfig, rng: np.random.Generator) -> np.ndarray:
    """:func:`boundary_classes` of any recorded states with their true blocks ``labels`` (R, A)."""
    u = env.unwrapped
    stable = len(config.boundary_jitters)
    out = np.full(labels.shape, stable, np.int8)
    out[labels < 0] = -1
    for h, rec in enumerate(records):
        truth = labels[h]
        changed = np.zeros(len(truth), bool)
        for k, jitter in enumerate(config.boundary_jitters):
            for moved in moved_pucks(rec.world, u.workspace, rng, jitter * u.workspace.pixel_size,
                                     config.boundary_draws):
                label = reference.label_map(moved)
                changed |= (label >= 0) & (label != truth)
            out[h, changed & (out[h] == stable) & (truth >= 0)] = k
    return out


def score_boundary(clf: StateActionClassifier, data: Dataset, classes: np.ndarray, config: GBenchConfig,
                   precision: str | None = None) -> dict[str, Any]:
    """g's error rate on the held-out pixels of each :func:`boundary_classes` class, over all
    blocks and per true block, and each class's share of g's errors."""
    n = len(config.boundary_jitters) + 1
    names = [f"changes at {j:g} px" for j in config.boundary_jitters] + [
        f"unchanged at {config.boundary_jitters[-1]:g} px"]
    wrong = np.zeros(n, np.int64)
    pixels = np.zeros(n, np.int64)
    blocks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    with clf.inference_precision(precision):
        for start in range(0, len(data.held), EVAL_BATCH):
            recs = data.held[start : start + EVAL_BATCH]
            truth = data.held_labels[start : start + EVAL_BATCH]
            cls = classes[start : start + EVAL_BATCH]
            miss = clf.predict_proba(held_batch(recs)).argmax(-1) != truth
            known = cls >= 0
            np.add.at(pixels, cls[known], 1)
            np.add.at(wrong, cls[known], miss[known].astype(np.int64))
            for b in np.unique(truth[known]).tolist():
                at = known & (truth == b)
                bp, bw = blocks.setdefault(int(b), (np.zeros(n, np.int64), np.zeros(n, np.int64)))
                np.add.at(bp, cls[at], 1)
                np.add.at(bw, cls[at], miss[at].astype(np.int64))

    def rates(w: np.ndarray, p: np.ndarray) -> list[float | None]:
        return [float(a / b) if b else None for a, b in zip(w, p)]

    return {"classes": names, "pixels": pixels.tolist(), "error_rate": rates(wrong, pixels),
            "error_share": (wrong / max(int(wrong.sum()), 1)).tolist(),
            "per_block": {b: {"pixels": bp.tolist(), "error_rate": rates(bw, bp)}
                          for b, (bp, bw) in sorted(blocks.items())}}


def train_g(data: Dataset, reference: Reference, env: Any, steps: int, variant: Variant,
            config: GBenchConfig, seed: int,
            warm_fits: dict[Variant, tuple[StateActionClassifier, float]] | None = None,
            fit_progress: Path | None = None,
            ) -> tuple[StateActionClassifier, dict[str, Any]]:
    """A g of ``variant``'s kind trained ``steps`` steps on ``data``, with what the fit cost
    (an ensemble's figures: the sum of its members' core-seconds, the rest per member; a warm
    variant's: the refit's, the previous fit's apart).

    ``fit_progress``: a stem for :meth:`~abstraction.classifiers.base.StateActionClassifier.
    resumable_fits`. The fits save their progress there every minute, and a fit stopped part-way
    resumes from its file to the weights an uninterrupted fit ends with; its core-seconds then
    add the stopped sessions' (``resumed_core_seconds``).

    ``warm_fits`` caches a warm variant's first fit (on the reward partition) across step budgets:
    every refit starts from a copy of it, which gives what fitting it again would (each fit
    reseeds torch) without paying for it once per budget."""
    from abstraction.classifiers.registry import make_classifier
    from abstraction.classifiers.training import TrainConfig

    def resumable(clf: StateActionClassifier) -> Any:
        if fit_progress is None:
            return contextlib.nullcontext()
        return clf.resumable_fits(fit_progress, every_seconds=FIT_SAVE_SECONDS)

    num_blocks = reference.num_blocks
    extra: dict[str, Any] = {} if variant.eval_every is None else {"eval_every": variant.eval_every}
    if variant.warm_from is not None:
        extra["warm_steps"] = steps
    train = TrainConfig.thesis_drn(steps if variant.warm_from is None else variant.warm_from,
                                   lr_drops=variant.lr_drops, batch_size=config.batch_size, device="cpu",
                                   precision=config.precision, deduplicate=variant.deduplicate,
                                   selection=variant.selection, max_eval_pairs=variant.max_eval_pairs,
                                   patience=variant.patience, augment=variant.augment,
                                   focal_gamma=variant.focal_gamma, **extra)
    clf = make_classifier(variant.classifier, env, train)
    previous_cpu = None
    if variant.warm_from is not None:
        if warm_fits is not None and variant in warm_fits:
            fitted, previous_cpu = warm_fits[variant]
            clf = copy.deepcopy(fitted)
            for member in getattr(clf, "members", [clf]):
                member.config = dataclasses.replace(member.config, warm_steps=steps)
        else:
            cpu0 = time.process_time()
            with resumable(clf):
                clf.fit(data.states, data.actions, reference.rewarding[data.labels], 2, seed=seed)
            previous_cpu = time.process_time() - cpu0 + earlier_seconds(clf, "earlier_core_seconds")
            if warm_fits is not None:
                warm_fits[variant] = (copy.deepcopy(clf), previous_cpu)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    with resumable(clf):
        clf.fit(data.states, data.actions, data.labels, num_blocks, seed=seed)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    members = getattr(clf, "members", [clf])
    reports = [m.train_report for m in members]
    resumed_cpu = earlier_seconds(clf, "earlier_core_seconds")
    cpu += resumed_cpu
    wall += earlier_seconds(clf, "earlier_seconds")

    def each(values: list[Any]) -> Any:
        return values[0] if len(values) == 1 else values

    return clf, {"core_seconds": cpu, "wall_seconds": wall, "members": len(members),
                 "resumed_core_seconds": resumed_cpu,
                 "previous_fit_core_seconds": previous_cpu,
                 "warm_tensors": each([getattr(m, "warm_tensors", None) for m in members]),
                 "best_step": each([r.best_step for r in reports]),
                 "steps_run": each([r.steps_run for r in reports]),
                 "internal_heldout_balanced_accuracy": each([r.best_balanced_accuracy for r in reports]),
                 "num_train": reports[0].num_train, "num_internal_heldout": reports[0].num_heldout,
                 "num_duplicates_dropped": reports[0].num_duplicates,
                 "temperature": each([m.temperature for m in members]), "train_config": train.to_dict()}


# ---------------------------------------------------------------------- the run
def prepare(task: str, resolution: int,
            config: GBenchConfig) -> tuple[Any, Reference, Dataset, dict[str, Any]]:
    """The env, reference partition and data set of one (task, resolution)."""
    spec = TaskSpec(task, num_pucks=config.num_pucks, resolution=resolution)
    env = spec.make()
    u = env.unwrapped
    desc = Descriptors(u.task.is_goal, u.workspace, u._action_xy, config.refine_holding, config.refine_empty)
    t0 = time.perf_counter()
    rng_train = make_rng(config.seed * 1000 + 1)
    rng_held = make_rng(config.seed * 1000 + 2)
    policy = {"whole_episodes": config.pairs == "experience", "scripted_epsilon": config.scripted_epsilon}
    train = generate_states(env, config.train_states, rng_train, desc, config.scripted_prob, **policy)
    held = generate_states(env, config.heldout_states, rng_held, desc, config.scripted_prob, **policy)
    reference, added = build_reference(env, train + held, desc)
    near = None
    if config.pairs == "boundary":
        labels = np.stack([reference.labels(r) for r in train])
        near = boundary_classes_of(env, reference, train, labels, config, make_rng(config.seed * 1000 + 6))
        near = (near >= 0) & (near < len(config.boundary_jitters) - 1)
    data = make_dataset(reference, train, held, config.pairs_per_state, config.duplicate_fraction,
                        make_rng(config.seed * 1000 + 3), config.pairs, near)
    info = {"task": task, "env_id": spec.env_id, "resolution": resolution, "num_pucks": config.num_pucks,
            "num_descriptors": reference.num_descriptors, "num_sa_blocks": reference.num_blocks,
            "num_state_blocks": reference.minimization.num_state_blocks,
            "closure_states": len(added), "train_states": len(train), "heldout_states": len(held),
            "train_pairs": int(len(data.labels)), "repeated_pairs": data.num_duplicates,
            "train_block_counts": np.bincount(data.labels, minlength=reference.num_blocks).tolist(),
            "label_seconds": time.perf_counter() - t0}
    return env, reference, data, info


def result_key(result: dict[str, Any]) -> tuple[str, int, str, int]:
    """What names one scored g: (task, resolution, variant name, step budget)."""
    return result["task"], int(result["resolution"]), result["variant_name"], int(result["steps"])


def earlier_seconds(clf: StateActionClassifier, field: str) -> float:
    """The ``TrainReport`` field ``field`` (``earlier_seconds`` or ``earlier_core_seconds``) of
    ``clf``'s last fit: what it ran in sessions before it was resumed, summed over an ensemble's
    members (0 for a fit that ran in one go, or a classifier without a train report)."""
    return float(sum(getattr(getattr(m, "train_report", None), field, 0.0)
                     for m in getattr(clf, "members", [clf])))


def run_benchmark(config: GBenchConfig, progress: Callable[[str], None] = print,
                  on_result: Callable[[dict[str, Any]], None] | None = None,
                  earlier: dict[str, Any] | None = None,
                  fit_progress: Path | None = None) -> dict[str, Any]:
    """Every (task, resolution, variant, step budget) of ``config``; the JSON-able results
    (``on_result`` gets the summary so far after each g is scored, e.g. to write it).

    ``earlier``: a summary this config wrote before (a run stopped part-way, see ``--resume``).
    Its scored g are taken as they are, in this run's order, and only the others are trained; a
    (task, resolution) whose every g is there is not even re-labelled (its reference is taken
    too). Every g is trained from its own seed, so the results are those of one uninterrupted run.

    ``fit_progress``: where the fits save their progress (:func:`train_g`), so that a run stopped
    in the middle of a fit loses at most a minute of it.
    """
    from abstraction.compute import machine_description, threads

    machine = machine_description()  # per g: its core-seconds and "auto" precision are this machine's
    references, results = [], []
    summary = {"config": _jsonable(config), "references": references, "results": results}
    done = {result_key(r): r for r in (earlier or {}).get("results", [])}
    earlier_refs = {(r["task"], int(r["resolution"])): r for r in (earlier or {}).get("references", [])}
    with threads(config.threads):
        for task, res in itertools.product(config.tasks, config.resolutions):
            keys = [(task, res, variant.name, steps) for variant, steps in itertools.product(config.variants,
                                                                                             config.steps)]
            if (task, res) in earlier_refs and all(k in done for k in keys):
                references.append(earlier_refs[(task, res)])
                results.extend(done[k] for k in keys)
                progress(f"{task} {res}px: all {len(keys)} g taken from the earlier run")
                if on_result is not None:
                    on_result(summary)
                continue
            env, reference, data, info = prepare(task, res, config)
            progress(f"{task} {res}px: {info['num_descriptors']} abstract states, "
                     f"{info['num_sa_blocks']} blocks, {info['train_pairs']} pairs "
                     f"({info['label_seconds']:.1f} s)")
            if config.oracle:
                oracle = OracleClassifier(res * res, reference.num_blocks)
                for rec, lab in zip(data.held, data.held_labels):
                    oracle.register(rec.heightmap, rec.holding, lab)
                info["oracle"] = score(oracle, env, reference, data, config, oracle=oracle)
                first = info["oracle"]["heldout"][str(config.eval_precisions[0])]
                progress(f"  oracle: bacc {first['balanced_accuracy']:.3f}, "
                         f"success {[p['success_rate'] for p in info['oracle']['policy']]}")
            classes = None
            if config.boundary_jitters:
                t0 = time.perf_counter()
                classes = boundary_classes(env, reference, data, config)
                known = classes[classes >= 0]
                info["boundary"] = {"jitters_px": list(config.boundary_jitters), "draws": config.boundary_draws,
                                    "pixels": np.bincount(known, minlength=len(config.boundary_jitters) + 1).tolist(),
                                    "seconds": time.perf_counter() - t0}
                progress(f"  boundary classes: pixels {info['boundary']['pixels']} "
                         f"({info['boundary']['seconds']:.1f} s)")
            if config.image_ceiling:
                info["image_ceiling"] = image_ceiling(env, reference, data, config, classes)
                for name, unknown in (("held_radius", "the held radius"),
                                      ("image", "the held radius and sub-pixel positions")):
                    c = info["image_ceiling"][name]
                    progress(f"  input's ceiling ({unknown} unknown, {config.image_ceiling} draws): accuracy "
                             f"{c['accuracy']:.3f} (bacc {c['balanced_accuracy']:.3f}), balanced rule: bacc "
                             f"{c['balanced']['balanced_accuracy']:.3f}; unlabelled {c['unlabelled_share']:.3f} "
                             f"({c['seconds']:.0f} s)")
                    if "boundary" in c["balanced"]:
                        progress(f"    balanced rule's error rate by boundary class: "
                                 f"{[None if r is None else round(r, 4) for r in c['balanced']['boundary']['error_rate']]}")
            references.append(info)
            if not config.variants:
                if on_result is not None:
                    on_result(summary)
                env.close()
                continue
            # One untimed fit first: the first fit of a process pays torch's start-up, which would
            # otherwise be charged to the first budget.
            warm_up = dataclasses.replace(config.variants[0], warm_from=None, lr_drops=None)
            train_g(data, reference, env, 3, warm_up, config, config.seed)
            warm_fits: dict[Variant, tuple[StateActionClassifier, float]] = {}
            reward_scores: dict[Variant, dict[str, Any]] = {}
            for variant, steps in itertools.product(config.variants, config.steps):
                if (task, res, variant.name, steps) in done:
                    results.append(done[(task, res, variant.name, steps)])
                    progress(f"  {variant.name} {steps} steps: taken from the earlier run")
                    if on_result is not None:
                        on_result(summary)
                    continue
                clf, train_info = train_g(data, reference, env, steps, variant, config, config.seed, warm_fits,
                                          fit_progress)
                scores = score(clf, env, reference, data, config)
                if classes is not None:
                    scores["boundary"] = score_boundary(clf, data, classes, config, config.eval_precisions[0])
                    progress(f"    error rate by boundary class {scores['boundary']['classes']}: "
                             f"{[None if r is None else round(r, 4) for r in scores['boundary']['error_rate']]}")
                if config.prior_corrected:
                    scores["prior_corrected"] = score(corrected(clf), env, reference, data, config)
                if config.symmetry_vote:
                    scores["symmetry_vote"] = score(voted(clf), env, reference, data, config)
                if variant.warm_from is not None:
                    if variant not in reward_scores:
                        first = warm_fits[variant][0]
                        reward_scores[variant] = {"reward_fit": score_reward_fit(first, reference, data, config)}
                        if config.prior_corrected:
                            reward_scores[variant]["reward_fit_prior_corrected"] = score_reward_fit(
                                corrected(first), reference, data, config)
                    scores.update(reward_scores[variant])
                h = scores["heldout"][str(config.eval_precisions[0])]
                last = h["by_threshold"][-1]
                progress(f"  {variant.name} {steps} steps: bacc {h['balanced_accuracy']:.3f}, "
                         f"conf-wrong@{last['T_c']} {last['confident_wrong_rate']:.4f}, "
                         f"{train_info['core_seconds']:.1f} core-s, success "
                         f"{[p['success_rate'] for p in scores['policy']]}")
                for name in ("prior_corrected", "symmetry_vote"):
                    if name in scores:
                        pc = scores[name]["heldout"][str(config.eval_precisions[0])]
                        progress(f"    {name.replace('_', ' ')}: bacc {pc['balanced_accuracy']:.3f}, conf-wrong@"
                                 f"{pc['by_threshold'][-1]['T_c']} {pc['by_threshold'][-1]['confident_wrong_rate']:.4f}, "
                                 f"success {[p['success_rate'] for p in scores[name]['policy']]}")
                for name in ("reward_fit", "reward_fit_prior_corrected"):
                    if name in scores:
                        fit = scores[name]["by_threshold"][-1]
                        progress(f"    its {name.replace('_', ' ')}: bacc {scores[name]['balanced_accuracy']:.3f}, "
                                 f"states it cannot split @{fit['T_c']} {fit['block_set_error']}")
                results.append({"task": task, "resolution": res, "steps": steps,
                                "variant": variant.to_dict(), "variant_name": variant.name,
                                "train": train_info, "machine": machine, **scores})
                if on_result is not None:
                    on_result(summary)
            env.close()
    return summary


def _jsonable(config: GBenchConfig) -> dict[str, Any]:
    out = dataclasses.asdict(config)
    out["variants"] = [v.to_dict() for v in config.variants]
    out["eval_precisions"] = [str(p) for p in config.eval_precisions]
    for name in ("refine_empty", "image_ceiling", "symmetry_vote"):  # off: as the files written before the field,
        if not getattr(config, name):              # which --resume compares
            del out[name]
    if not config.boundary_jitters:
        del out["boundary_jitters"], out["boundary_draws"]
    return out


def merge(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    """One summary of several runs (e.g. one per task and budget): every run's references and
    results, each tagged with its run's index in ``runs`` (config, seconds, whether complete)."""
    runs, references, results = [], [], []
    for i, summary in enumerate(summaries):
        runs.append({"config": summary["config"], "seconds": summary.get("seconds"),
                     "complete": summary.get("complete", True)})
        references += [{**ref, "run": i} for ref in summary["references"]]
        results += [{**res, "run": i} for res in summary["results"]]
    return {"runs": runs, "references": references, "results": results}


def markdown_rows(summary: dict[str, Any], threshold: float = 0.9) -> list[str]:
    """A Markdown table of every scored g: cost, held-out scores and each policy run's success."""
    lines = ["| task | px | g | steps | core-s | balanced acc. | confident-and-wrong @ T_c "
             f"{threshold:g} | states with one | policy success (T_c rule / acting rule) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in sorted(summary["results"], key=lambda r: (r["task"], r["resolution"], r["variant_name"], r["steps"])):
        held = next(iter(r["heldout"].values()))
        row = next((t for t in held["by_threshold"] if abs(t["T_c"] - threshold) < 1e-9), held["by_threshold"][-1])
        policy = ", ".join(f"{p['confidence_rule']}/{p['acting_rule']}"
                           f"{'' if p.get('min_block_area', 1) == 1 else '/area ' + str(p['min_block_area'])}"
                           f" {p['success_rate']:.2f}" for p in r["policy"])
        lines.append(f"| {r['task']} | {r['resolution']} | {r['variant_name']} | {r['steps']} | "
                     f"{r['train']['core_seconds']:.0f} | {held['balanced_accuracy']:.3f} | "
                     f"{row['confident_wrong_rate']:.4f} | {row['states_with_confident_wrong']:.2f} | {policy} |")
    return lines


def plot(summary: dict[str, Any], path: Path) -> None:
    """Held-out balanced accuracy against core-seconds, one panel per resolution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = summary["results"]
    ceilings = [r for r in summary.get("references", []) if "image_ceiling" in r]
    resolutions = sorted({r["resolution"] for r in results} | {int(r["resolution"]) for r in ceilings})
    if not resolutions:
        return
    tasks = sorted({r["task"] for r in results} | {r["task"] for r in ceilings})
    colour = {task: f"C{i}" for i, task in enumerate(tasks)}  # a task's g and its ceiling alike
    markers = itertools.cycle("osD^v<>p*")
    fig, axes = plt.subplots(1, len(resolutions), figsize=(9.0 * len(resolutions), 4.5), squeeze=False)
    for ax, res in zip(axes[0], resolutions):
        mine = sorted((r for r in results if r["resolution"] == res),
                      key=lambda r: (r["task"], r["variant_name"], r["steps"]))
        for (task, variant), group in itertools.groupby(mine, key=lambda r: (r["task"], r["variant_name"])):
            rows = list(group)
            x = [r["train"]["core_seconds"] for r in rows]
            y = [next(iter(r["heldout"].values()))["balanced_accuracy"] for r in rows]  # the first precision
            ax.plot(x, y, marker=next(markers), color=colour[task], label=f"{task} ({variant})")
            for r, xi, yi in zip(rows, x, y):
                ax.annotate(str(r["steps"]), (xi, yi), fontsize=7, textcoords="offset points", xytext=(3, 3))
        for ref in (r for r in ceilings if int(r["resolution"]) == res):
            ax.axhline(ref["image_ceiling"]["image"]["balanced"]["balanced_accuracy"], ls="--", lw=1,
                       color=colour[ref["task"]], label=f"{ref['task']}: the input's ceiling")
        ax.set_xscale("log")
        ax.set_xlabel("core-seconds of g's training")
        ax.set_ylabel("held-out balanced accuracy (all pixels)")
        ax.set_title(f"{res} px")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))  # beside the points, not on them
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- CLI
def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split(",") if x)


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x)


def _strs(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _bools(text: str) -> tuple[bool, ...]:
    table = {"on": True, "true": True, "1": True, "off": False, "false": False, "0": False}
    try:
        return tuple(table[x.lower()] for x in _strs(text))
    except KeyError as exc:
        raise argparse.ArgumentTypeError(f"expected on/off values, got {text!r}") from exc


def _optional_int(text: str) -> int | None:
    return None if text.lower() in ("none", "all") else int(text)


def _precisions(text: str) -> tuple[str | None, ...]:
    return tuple(None if x.lower() in ("none", "g") else x for x in _strs(text))


def parse_args(argv: list[str] | None = None) -> tuple[GBenchConfig | None, Path, list[Path] | None, bool]:
    """(config, out, None, resume), or with ``--merge`` (None, out, the files to merge, False)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", type=_strs, help="comma list (default stack,component,stairs)")
    p.add_argument("--steps", type=_ints, help="DRN step budgets (default 100,250,500,1000,1500)")
    p.add_argument("--resolutions", type=_ints, help="height-map sides (default 56,112)")
    p.add_argument("--episodes", type=int, help="quotient-policy episodes per g (default 50)")
    p.add_argument("--seed", type=int, help="data, g and episode seed (default 0)")
    p.add_argument("--quick", action="store_true", help="a smoke run: 56 px, tiny data, 5 and 10 steps")
    p.add_argument("--out", type=Path, help=f"JSON path (default {RESULTS}); the PNG goes beside it")
    p.add_argument("--num-pucks", type=int)
    p.add_argument("--train-states", type=int)
    p.add_argument("--heldout-states", type=int)
    p.add_argument("--pairs-per-state", type=int)
    p.add_argument("--pairs", choices=PAIR_KINDS,
                   help="training pairs: designed (default: per state, half uniform, half block by block), "
                        "experience (the action each generating episode took; whole episodes scripted) or "
                        "boundary (designed plus pairs near a change of block; needs --boundary-jitters)")
    p.add_argument("--scripted-prob", type=float, help="share of scripted steps, or episodes with --pairs experience (0.5)")
    p.add_argument("--scripted-epsilon", type=float,
                   help="with --pairs experience: a uniform random pixel in scripted episodes with this probability")
    p.add_argument("--duplicate-fraction", type=float,
                   help="repeated no-op pairs added, as a share of the pairs")
    p.add_argument("--batch-size", type=int, help="DRN batch (default 64)")
    p.add_argument("--precision", help="g's training precision: auto, fp32, bf16")
    p.add_argument("--deduplicate", type=_bools, help="TrainConfig.deduplicate values to train with: on,off")
    p.add_argument("--selection", type=_strs, help="TrainConfig.selection values: ours,original")
    p.add_argument("--max-eval-pairs",
                   help="TrainConfig.max_eval_pairs: a count, or none for the whole split")
    p.add_argument("--eval-every", type=int, help="TrainConfig.eval_every (default thesis_drn's)")
    p.add_argument("--original-selection", action="store_true",
                   help="shorthand: selection=original, eval_every=100, max_eval_pairs=none")
    p.add_argument("--classifiers", type=_strs,
                   help="classifier kinds to train, each a variant: drn (default), drn_coord, drn_context, drn_d4, drn_ensemble3, drn_context_ensemble3, drn_context_pool2, drn_context_product, drn_context_attention, drn_context_relation, drn_context_relation_fine (any registered kind)")
    p.add_argument("--patience", type=int, help="TrainConfig.patience: stop this many steps after the best score")
    p.add_argument("--warm-from", type=int,
                   help="warm start: fit this many steps on the reward partition first, then each --steps "
                        "budget is a warm refit on the reference labels")
    p.add_argument("--lr-drops", type=_floats,
                   help="beyond the thesis: fractions of each fit at which the learning rate drops tenfold "
                        "(default the thesis's 1/3,2/3), e.g. 0.667,0.833")
    p.add_argument("--focal-gamma", type=float,
                   help="beyond the thesis: the focal loss's exponent (TrainConfig.focal_gamma; default 0, plain "
                        "cross entropy)")
    p.add_argument("--augment", type=_strs, help="TrainConfig.augment values to train with: none,d4")
    p.add_argument("--confidence-rules", type=_strs, help=f"of {CONFIDENCE_RULES} (default ours,original)")
    p.add_argument("--thresholds", type=_floats, help="T_c values of the scores (default 0.5,0.9,0.99)")
    p.add_argument("--policy-threshold", type=float, help="T_c of the policy under the 'ours' rule (0.9)")
    p.add_argument("--acting-rules", type=_strs,
                   help=f"how the policy picks an action of its block, of {ACTING_RULES}")
    p.add_argument("--eval-precisions", type=_precisions,
                   help="projection precisions of the scoring: none (g's), fp32, bf16, auto; "
                        "the policy uses the first")
    p.add_argument("--min-block-area", type=int, help="robust projection of the held-out scoring (default 1)")
    p.add_argument("--policy-block-areas", type=_ints,
                   help="min_block_area values of the policy runs, each a run (default: --min-block-area)")
    p.add_argument("--prior-corrected", action="store_true",
                   help="also score every g read under its fit's block frequencies (beyond the thesis)")
    p.add_argument("--symmetry-vote", action="store_true",
                   help="also score every g predicting by the vote of the eight symmetric images (beyond the thesis)")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle g")
    p.add_argument("--refine-empty", action="store_true",
                   help="key hand-empty states of the reference by the keys their picks reach too")
    p.add_argument("--image-ceiling", type=int, metavar="DRAWS",
                   help="also score the input's ceiling, the Bayes classifier of (height map, hand flag), "
                        "from this many posterior draws per held-out state (default 0: not measured)")
    p.add_argument("--boundary-jitters", type=_floats, metavar="PX,PX",
                   help="also class every held-out pixel by the smallest of these distances [px] at which moving "
                        "the pucks changes its true block, and count g's errors per class (default: not measured)")
    p.add_argument("--boundary-draws", type=int, metavar="N",
                   help="random moves of the pucks per held-out state and distance (default 4)")
    p.add_argument("--no-g", action="store_true",
                   help="train no g: label, then score the oracle and the input's ceiling only")
    p.add_argument("--threads", type=int, help="torch threads (default 1)")
    p.add_argument("--merge", type=Path, nargs="+", metavar="JSON",
                   help="train nothing: merge these results files into --out (and its PNG), print a Markdown table")
    p.add_argument("--resume", action="store_true",
                   help="take the g that --out already holds (a run of the same settings stopped part-way) "
                        "and train only the others")
    a = p.parse_args(argv)
    if a.merge:
        if a.resume:
            p.error("--resume trains the g a results file lacks; --merge trains nothing")
        return None, a.out or RESULTS, list(a.merge), False
    config = GBenchConfig.quick() if a.quick else GBenchConfig()
    simple = {"tasks": a.tasks, "resolutions": a.resolutions, "episodes": a.episodes,
              "seed": a.seed,
              "num_pucks": a.num_pucks, "train_states": a.train_states, "heldout_states": a.heldout_states,
              "pairs_per_state": a.pairs_per_state, "duplicate_fraction": a.duplicate_fraction,
              "pairs": a.pairs, "scripted_prob": a.scripted_prob, "scripted_epsilon": a.scripted_epsilon,
              "batch_size": a.batch_size, "precision": a.precision, "confidence_rules": a.confidence_rules,
              "thresholds": a.thresholds, "policy_threshold": a.policy_threshold, "acting_rules": a.acting_rules,
              "eval_precisions": a.eval_precisions, "min_block_area": a.min_block_area, "policy_block_areas": a.policy_block_areas,
              "image_ceiling": a.image_ceiling, "threads": a.threads,
              "boundary_jitters": a.boundary_jitters, "boundary_draws": a.boundary_draws}
    try:
        config = dataclasses.replace(config, **{k: v for k, v in simple.items() if v is not None})
    except ValueError as exc:
        p.error(str(exc))
    if a.refine_empty:
        config = dataclasses.replace(config, refine_empty=True)
    if a.no_oracle:
        config = dataclasses.replace(config, oracle=False)
    if a.prior_corrected:
        config = dataclasses.replace(config, prior_corrected=True)
    if a.symmetry_vote:
        config = dataclasses.replace(config, symmetry_vote=True)
    for rule in config.confidence_rules:
        if rule not in CONFIDENCE_RULES:
            p.error(f"unknown confidence rule {rule!r}; expected one of {CONFIDENCE_RULES}")
    base = Variant()
    if a.original_selection:
        base = dataclasses.replace(base, selection="original", eval_every=100, max_eval_pairs=None)
    if a.max_eval_pairs is not None:
        base = dataclasses.replace(base, max_eval_pairs=_optional_int(a.max_eval_pairs))
    if a.eval_every is not None:
        base = dataclasses.replace(base, eval_every=a.eval_every)
    if a.patience is not None:
        base = dataclasses.replace(base, patience=a.patience)
    if a.warm_from is not None:
        base = dataclasses.replace(base, warm_from=a.warm_from)
    if a.lr_drops is not None:
        base = dataclasses.replace(base, lr_drops=tuple(a.lr_drops))
    if a.focal_gamma is not None:
        if not a.focal_gamma >= 0:
            p.error(f"--focal-gamma must be >= 0, got {a.focal_gamma}")
        base = dataclasses.replace(base, focal_gamma=a.focal_gamma)
    for area in config.policy_block_areas or ():
        if area < 1:
            p.error(f"--policy-block-areas must be >= 1, got {area}")
    for rule in config.acting_rules:
        if rule not in ACTING_RULES:
            p.error(f"unknown acting rule {rule!r}; expected one of {ACTING_RULES}")
    kinds = a.classifiers or (base.classifier,)
    for kind in kinds:
        if kind not in classifier_kinds():
            p.error(f"unknown classifier {kind!r}; expected one of {classifier_kinds()}")
    dedups = a.deduplicate or (base.deduplicate,)
    selections = a.selection or (base.selection,)
    augments = a.augment or (base.augment,)
    for augment in augments:
        if augment not in AUGMENTATIONS:
            p.error(f"unknown augmentation {augment!r}; expected one of {AUGMENTATIONS}")
    variants = tuple(dataclasses.replace(base, deduplicate=d, selection=s, classifier=k, augment=g)
                     for k in kinds for d in dedups for s in selections for g in augments)
    if a.no_g:
        if not (config.oracle or config.image_ceiling):
            p.error("--no-g with --no-oracle and no --image-ceiling leaves nothing to measure")
        variants = ()
    try:  # the step budgets with the variants: a warm variant's refits may be shorter than a fit
        config = dataclasses.replace(config, variants=variants, steps=a.steps or config.steps)
    except ValueError as exc:
        p.error(str(exc))
    out = a.out or RESULTS
    return config, out, None, a.resume


def fit_progress_stem(out: Path) -> Path:
    """Where a run writing ``out`` keeps its fits' progress: ``checkpoints/`` beside it (git
    ignores every results folder's ``checkpoints/``), named after ``out``."""
    return out.parent / "checkpoints" / f"{out.stem}.g"


def main(argv: list[str] | None = None) -> None:
    import json

    from abstraction.classifiers.fit_checkpoint import remove_fit_progress
    from experiments.results import write_json

    config, out, to_merge, resume = parse_args(argv)
    if to_merge is not None:
        summary = merge([json.loads(Path(f).read_text()) for f in to_merge])
        write_json(out, summary)
        plot(summary, out.with_suffix(".png"))
        print("\n".join(markdown_rows(summary)))
        print(f"wrote {out} and {out.with_suffix('.png')} from {len(to_merge)} files")
        return
    earlier = None
    if resume and out.exists():
        earlier = json.loads(out.read_text())
        wanted = json.loads(json.dumps(_jsonable(config)))
        if earlier.get("config") != wanted:
            changed = sorted(k for k in set(wanted) | set(earlier.get("config", {}))
                             if wanted.get(k) != earlier.get("config", {}).get(k))
            raise SystemExit(f"--resume: {out} was written with other settings ({', '.join(changed)}); "
                             f"give another --out or the same flags")
    t0 = time.perf_counter()
    earlier_s = float((earlier or {}).get("seconds") or 0.0)

    def write_partial(partial: dict[str, Any]) -> None:
        write_json(out, {**partial, "complete": False, "seconds": earlier_s + time.perf_counter() - t0})

    stem = fit_progress_stem(out)
    summary = run_benchmark(config, on_result=write_partial, earlier=earlier, fit_progress=stem)
    remove_fit_progress(stem)
    summary["complete"] = True
    summary["seconds"] = earlier_s + time.perf_counter() - t0
    write_json(out, summary)
    plot(summary, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')} ({summary['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
