"""How close a learnt partition is to the exact one (:mod:`experiments.exact_reference`).

For states of a task's episodes, every pixel action gets its learnt block (g's argmax, as OPI
reads g) and its exact block, and every state its learnt abstract state (the quotient's projection
at the partition's T_c) and its exact one; :func:`scores` compares two such labellings:

* ``homogeneity``: whether each learnt block holds one exact block (1: the learnt partition
  refines the exact one, splitting it at most; low: it mixes exact blocks, an error no plan
  through it can undo); ``completeness``: whether each exact block lies in one learnt block (low:
  over-split, phantom blocks); ``v_measure`` and ``ari`` (the adjusted Rand index) of the two;
* ``refinement_accuracy``: each learnt block mapped to the exact block most of its items have, the
  share of each exact block's items so mapped back, averaged over the exact blocks (1 exactly when
  the learnt partition refines the exact one on these items; frequent no-op pixels do not dominate
  it as they do ``ari``);
* ``share_refinement_accuracy``: the same with each learnt block mapped to the exact block of which
  it holds the largest *share* (its items in that block over the block's items). Also 1 exactly on
  a refinement, but a learnt block that holds a small exact block nearly whole beside as many
  items of a large one (a goal block with false goal pixels) maps to the small block, where the
  count-majority mapping is a coin toss between the two and, on its losing side, scores the small
  block 0;
* per exact block its mapped-back share and the learnt blocks holding it, and per learnt block
  the exact blocks it holds, with their shares.

Beyond the thesis, a diagnostic: ``benchmarks/partition_agreement.py`` scores Table 4.1's saved
source partitions with it, and a Figure 4.5 cell records :func:`cell_agreement` of its final
partition (``SweepConfig.agreement_states``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from experiments.exact_reference import GAMMA, describe, descriptor, exact_reference, generate_states, held_batch
from sim.errors import PucksError
from sim.seeding import make_rng

TOP = 4
"""Blocks listed per block in the breakdowns (the largest shares first)."""
PREDICT_BATCH = 8
"""States per call of g."""
MAX_SCORED_PUCKS = 3
"""The most pucks a transfer target's scenes may have to be scored beside the task's own
(:func:`partition_agreement`'s ``other_envs``; the task's own are always scored). Over
four-puck scenes the exact reference keeps every placement the geometry refuses and is far finer
than any learnt partition (stack3 over its own scenes and the 2 + 2 target's: 292 blocks, against
5 over three-puck scenes), so a score there says nothing, and that reference alone takes minutes
(:func:`~experiments.exact_reference.exact_reference`)."""


class AgreementError(PucksError, ValueError):
    """An agreement cannot be scored as asked: bad labellings, a bad row, partition file or count."""


def scores(exact: np.ndarray, learnt: np.ndarray) -> dict[str, Any]:
    """Agreement of two labellings of the same items (``exact`` the reference's labels, ``learnt``
    the partition's; both ``(N,)`` ints): homogeneity, completeness, V-measure, the adjusted Rand
    index and the refinement accuracy (see the module docstring), with both breakdowns (up to
    :data:`TOP` shares each)."""
    from sklearn.metrics import adjusted_rand_score, homogeneity_completeness_v_measure
    from sklearn.metrics.cluster import contingency_matrix

    exact, learnt = np.asarray(exact, np.int64), np.asarray(learnt, np.int64)
    if exact.shape != learnt.shape or exact.ndim != 1 or exact.size == 0:
        raise AgreementError(f"need two non-empty labellings of the same items, got shapes {exact.shape} and {learnt.shape}")
    homogeneity, completeness, v_measure = homogeneity_completeness_v_measure(exact, learnt)
    table = contingency_matrix(exact, learnt)  # (exact classes, learnt classes), both sorted
    exact_ids, learnt_ids = np.unique(exact), np.unique(learnt)
    per_exact = table.sum(axis=1)

    def items_mapped_back(mapping: np.ndarray) -> np.ndarray:
        """Per exact class, its items in the learnt classes ``mapping`` (learnt -> exact) sends to it."""
        return np.array([table[j, mapping == j].sum() for j in range(len(exact_ids))])

    # learnt class -> the exact class most of its items have / the exact class it holds the largest share of
    mapped_back = items_mapped_back(table.argmax(axis=0))
    mapped_back_by_share = items_mapped_back((table / per_exact[:, None]).argmax(axis=0))

    def shares(row: np.ndarray, ids: np.ndarray) -> list[list[float]]:
        order = np.argsort(-row, kind="stable")[:TOP]
        return [[int(ids[i]), round(float(row[i] / row.sum()), 4)] for i in order if row[i] > 0]

    return {
        "items": int(exact.size), "exact_classes": int(len(exact_ids)), "learnt_classes": int(len(learnt_ids)),
        "homogeneity": float(homogeneity), "completeness": float(completeness), "v_measure": float(v_measure),
        "ari": float(adjusted_rand_score(exact, learnt)),
        "refinement_accuracy": float(np.mean(mapped_back / per_exact)),
        "share_refinement_accuracy": float(np.mean(mapped_back_by_share / per_exact)),
        "mapped_back": {int(e): round(float(mapped_back[j] / per_exact[j]), 4) for j, e in enumerate(exact_ids)},
        "exact_in_learnt": {int(e): {"items": int(per_exact[j]), "learnt": shares(table[j], learnt_ids)}
                            for j, e in enumerate(exact_ids)},
        "learnt_holds": {int(k): {"items": int(table[:, i].sum()), "exact": shares(table[:, i], exact_ids)}
                         for i, k in enumerate(learnt_ids)},
    }


def label_states(classifier: Any, quotient: Any, reference: Any, records: list[Any], *,
                 confidence_threshold: float, min_block_area: int = 1,
                 confidence_rule: str = "ours") -> dict[str, np.ndarray]:
    """Learnt and exact labels of every pixel action and every state of ``records``
    (:class:`~experiments.exact_reference.StateRecord`): ``pixel_exact`` / ``pixel_learnt`` over the
    pixels whose exact block is known, ``state_exact`` / ``state_learnt`` over the states whose
    exact abstract state is known, ``below_threshold`` (per known pixel: g's confidence under T_c)."""
    from abstraction.quotient import QuotientPolicy

    projection = QuotientPolicy(quotient, quotient.value_iteration(GAMMA), confidence_threshold,
                                min_block_area=min_block_area, confidence_rule=confidence_rule)
    state_blocks = reference.minimization.state_blocks
    px_e, px_l, below, st_e, st_l = [], [], [], [], []
    for start in range(0, len(records), PREDICT_BATCH):
        recs = records[start:start + PREDICT_BATCH]
        proba = classifier.predict_proba(held_batch(recs))
        learnt_states = projection.abstract_states(proba)
        for rec, p, s in zip(recs, proba, learnt_states):
            exact = reference.label_map(rec.world)
            known = exact >= 0
            px_e.append(exact[known])
            px_l.append(p.argmax(-1)[known])
            below.append(p.max(-1)[known] < confidence_threshold)
            d = reference.desc.find(rec.world)
            if 0 <= d < len(state_blocks):
                st_e.append(int(state_blocks[d]))
                st_l.append(int(s))
    cat = lambda xs, dtype: np.concatenate(xs).astype(dtype) if xs else np.zeros(0, dtype)  # noqa: E731
    return {"pixel_exact": cat(px_e, np.int64), "pixel_learnt": cat(px_l, np.int64),
            "below_threshold": cat(below, bool), "state_exact": np.asarray(st_e, np.int64),
            "state_learnt": np.asarray(st_l, np.int64)}


def score_scene(labels: dict[str, np.ndarray], states: int) -> dict[str, Any]:
    """The pixel and state scores of one scene's :func:`label_states`."""
    out: dict[str, Any] = {"states": states, "known_pixels": int(labels["pixel_exact"].size),
                           "below_threshold_share": float(labels["below_threshold"].mean()) if labels["below_threshold"].size else None}
    out["pixels"] = scores(labels["pixel_exact"], labels["pixel_learnt"]) if labels["pixel_exact"].size else None
    out["abstract_states"] = scores(labels["state_exact"], labels["state_learnt"]) if labels["state_exact"].size else None
    return out


def exact_blocks(reference: Any) -> list[dict[str, Any]]:
    """Each exact block in words: its reward, the exact abstract state it leads to, and up to
    :data:`TOP` of the (state -> next state) descriptor pairs it holds."""
    q = reference.quotient
    out = []
    for j in range(reference.num_blocks):
        rows, cols = np.nonzero(reference.table == j)
        pairs = [f"{describe(descriptor(reference.desc.rep[d]))} -> {describe(descriptor(reference.desc.rep[e]))}"
                 for d, e in zip(rows[:TOP], cols[:TOP])]
        out.append({"block": j, "reward": float(q.block_reward[j]), "next_state": int(q.block_next[j]),
                    "pairs": int(len(rows)), "examples": pairs})
    return out


def learnt_blocks(q: Any) -> list[dict[str, Any]]:
    """Each block of the learnt quotient ``q``: its reward and the learnt abstract state it leads to."""
    return [{"block": k, "reward": float(q.block_reward[k]), "next_state": int(q.block_next[k])}
            for k in range(q.num_blocks)]


def scored_states(reference: Any, envs: dict[str, Any], states: int, seed: int) -> dict[str, list[Any]]:
    """``states`` fresh states of each named env's episodes (the mixed policy), drawn from a stream
    other than the reference's, so the scored states are not the ones it was made over."""
    rng = make_rng(seed * 1000 + 11)
    return {name: generate_states(env, states, rng, reference.desc.copy()) for name, env in envs.items()}


def _brief(s: dict[str, Any] | None) -> dict[str, Any] | None:
    """The scalar scores and each exact block's mapped-back share of a :func:`scores` result."""
    if s is None:
        return None
    return {k: s[k] for k in ("items", "exact_classes", "learnt_classes", "homogeneity", "completeness",
                              "v_measure", "ari", "refinement_accuracy", "share_refinement_accuracy", "mapped_back")}


def partition_agreement(env: Any, classifier: Any, quotient: Any, *, confidence_threshold: float,
                        other_envs: dict[str, Any] | None = None, min_block_area: int = 1,
                        confidence_rule: str = "ours", states: int = 200, reference_states: int = 400,
                        seed: int = 0) -> dict[str, Any]:
    """A partition (``classifier``, ``quotient``, projected at ``confidence_threshold`` as its user
    does) against the exact partition of ``env``'s task, made over states of ``env``'s episodes and of
    every env in ``other_envs`` (name -> env: a transfer target, whose scenes a source partition
    must also read), on ``states`` fresh states of each: per scene (``task`` for ``env``, then the
    others' names) the scalar scores of pixels and abstract states with each exact block's
    mapped-back share; the reference's size and the CPU seconds it all took. An other env with
    more than :data:`MAX_SCORED_PUCKS` pucks is left out of the reference and unscored, named in
    ``not_scored`` with the reason. Draws no random numbers from the caller's streams."""
    cpu0 = time.process_time()
    others = dict(other_envs or {})
    if "task" in others:
        raise AgreementError("'task' names env's own scene; give the other envs other names")
    not_scored = {name: f"{o.unwrapped.num_pucks} pucks: over scenes of more than {MAX_SCORED_PUCKS} the exact "
                        "reference is far finer than any learnt partition" for name, o in others.items()
                  if o.unwrapped.num_pucks > MAX_SCORED_PUCKS}
    others = {name: o for name, o in others.items() if name not in not_scored}
    reference = exact_reference(env, list(others.values()), states=reference_states, seed=seed)
    scenes = {}
    for name, records in scored_states(reference, {"task": env, **others}, states, seed).items():
        labels = label_states(classifier, quotient, reference, records, confidence_threshold=confidence_threshold,
                              min_block_area=min_block_area, confidence_rule=confidence_rule)
        scene = score_scene(labels, len(records))
        scenes[name] = {"below_threshold_share": scene["below_threshold_share"],
                        "pixels": _brief(scene["pixels"]), "abstract_states": _brief(scene["abstract_states"])}
    return {"states": states, "reference_states": reference_states, "seed": seed,
            "reference": {"blocks": int(reference.num_blocks), "states": int(reference.minimization.num_state_blocks),
                          "descriptors": int(reference.num_descriptors)},
            "scenes": scenes, **({"not_scored": not_scored} if not_scored else {}), "core_s": time.process_time() - cpu0}


def cell_agreement(env: Any, classifier: Any, quotient: Any, *, confidence_threshold: float,
                   min_block_area: int = 1, confidence_rule: str = "ours", states: int = 200,
                   reference_states: int = 400, seed: int = 0) -> dict[str, Any]:
    """A Figure 4.5 cell's final partition (``classifier``, ``quotient``, projected as the cell
    does) against the exact partition of ``env``'s task, on ``states`` states of its episodes
    (:func:`partition_agreement` on the task's own scene, flattened: ``pixels`` and
    ``abstract_states`` at the top level, as the cells' records have them)."""
    result = partition_agreement(env, classifier, quotient, confidence_threshold=confidence_threshold,
                                 min_block_area=min_block_area, confidence_rule=confidence_rule, states=states,
                                 reference_states=reference_states, seed=seed)
    scene = result.pop("scenes")["task"]
    return {**result, **scene}
