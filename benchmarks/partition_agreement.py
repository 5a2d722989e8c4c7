"""How close a learnt partition is to the exact one: Table 4.1's source partitions (OPI with g)
scored against the exact partition of their source task, on the source's scenes and on the
target's.

A Table 4.1 trial transfers the options of one source partition (``sources/<source>_t<n>_*.pkl``:
g, the quotient MDP and its summary), so a row whose options never reach 80% may fail because that
partition is wrong, or because options from a right one do not help the target's DQN. The exact
options of ``benchmarks/options_vs_dqn.py --source ...`` answer the second question per row; this
benchmark answers the first per trial, without running a DQN: for ``--states`` states of the
source's episodes and as many of the target's (the mixed policy of :mod:`benchmarks.g_accuracy`,
the scripted solver of each env's task half the time, else a random outcome), every pixel action
gets its learnt block (g's argmax, as OPI reads g) and its exact block
(:func:`benchmarks.options_vs_dqn.exact_reference`, the source task's descriptor MDP minimised,
closed over both tasks' states), and every state its learnt abstract state (the quotient's
projection with the campaign's T_c) and its exact one. Per trial and per scene it reports:

* ``homogeneity``: whether each learnt block holds one exact block (1: the learnt partition
  refines the exact one, splitting it at most; low: it mixes exact blocks, the error no plan
  through it can undo); ``completeness``: whether each exact block lies in one learnt block (low:
  over-split, phantom blocks); ``v_measure`` and ``ari`` (the adjusted Rand index) of the two;
* ``refinement_accuracy``: each learnt block mapped to the exact block most of its pixels have,
  the share of each exact block's pixels so mapped back, averaged over exact blocks (1 exactly
  when the learnt partition refines the exact one on these pixels; frequent no-op pixels do not
  dominate it as they do ``ari``);
* per exact block, the learnt blocks holding it, and per learnt block, the exact blocks it
  holds, with their shares; the same four scores for the abstract states.

Run (one core; about a minute a partition at 112 px after the reference is built)::

    .venv/bin/python -m benchmarks.partition_agreement --row component3-stack3 \\
        --partitions benchmarks/results/table_4_1_settled_g/sources/component3_t*.pkl \\
        --trials benchmarks/results/table_4_1_settled_g/trials.jsonl \\
        --out benchmarks/results/partition_agreement/component3-stack3.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.errors import PucksError

TOP = 4
"""Blocks listed per block in the breakdowns (the largest shares first)."""
PREDICT_BATCH = 8
"""States per call of g."""


class AgreementError(PucksError, ValueError):
    """The benchmark cannot run as asked: a bad row, partition file or count."""


def scores(exact: np.ndarray, learnt: np.ndarray) -> dict[str, Any]:
    """Agreement of two labellings of the same items (``exact`` the reference's labels, ``learnt``
    the partition's; both ``(N,)`` ints): homogeneity, completeness, V-measure, the adjusted Rand
    index and the refinement accuracy (see the module docstring), with both breakdowns."""
    from sklearn.metrics import adjusted_rand_score, homogeneity_completeness_v_measure
    from sklearn.metrics.cluster import contingency_matrix

    exact, learnt = np.asarray(exact, np.int64), np.asarray(learnt, np.int64)
    if exact.shape != learnt.shape or exact.ndim != 1 or exact.size == 0:
        raise AgreementError(f"need two non-empty labellings of the same items, got shapes {exact.shape} and {learnt.shape}")
    homogeneity, completeness, v_measure = homogeneity_completeness_v_measure(exact, learnt)
    table = contingency_matrix(exact, learnt)  # (exact classes, learnt classes), both sorted
    exact_ids, learnt_ids = np.unique(exact), np.unique(learnt)
    majority = table.argmax(axis=0)  # learnt class -> the exact class most of its items have
    mapped_back = np.array([table[j, majority == j].sum() for j in range(len(exact_ids))])
    per_exact = table.sum(axis=1)

    def shares(row: np.ndarray, ids: np.ndarray) -> list[list[float]]:
        order = np.argsort(-row, kind="stable")[:TOP]
        return [[int(ids[i]), round(float(row[i] / row.sum()), 4)] for i in order if row[i] > 0]

    return {
        "items": int(exact.size), "exact_classes": int(len(exact_ids)), "learnt_classes": int(len(learnt_ids)),
        "homogeneity": float(homogeneity), "completeness": float(completeness), "v_measure": float(v_measure),
        "ari": float(adjusted_rand_score(exact, learnt)),
        "refinement_accuracy": float(np.mean(mapped_back / per_exact)),
        "exact_in_learnt": {int(e): {"items": int(per_exact[j]), "learnt": shares(table[j], learnt_ids)}
                            for j, e in enumerate(exact_ids)},
        "learnt_holds": {int(k): {"items": int(table[:, i].sum()), "exact": shares(table[:, i], exact_ids)}
                         for i, k in enumerate(learnt_ids)},
    }


def label_states(partition: dict[str, Any], reference: Any, records: list[Any], *,
                 confidence_threshold: float, min_block_area: int = 1,
                 confidence_rule: str = "ours") -> dict[str, np.ndarray]:
    """Learnt and exact labels of every pixel action and every state of ``records``
    (:class:`benchmarks.g_accuracy.StateRecord`): ``pixel_exact`` / ``pixel_learnt`` over the
    pixels whose exact block is known, ``state_exact`` / ``state_learnt`` over the states whose
    exact abstract state is known, ``below_threshold`` (per known pixel: g's confidence under T_c)."""
    from abstraction.quotient import QuotientPolicy
    from benchmarks.g_accuracy import held_batch

    clf, quotient = partition["classifier"], partition["quotient"]
    projection = QuotientPolicy(quotient, quotient.value_iteration(0.9), confidence_threshold,
                                min_block_area=min_block_area, confidence_rule=confidence_rule)
    state_blocks = reference.minimization.state_blocks
    px_e, px_l, below, st_e, st_l = [], [], [], [], []
    for start in range(0, len(records), PREDICT_BATCH):
        recs = records[start:start + PREDICT_BATCH]
        proba = clf.predict_proba(held_batch(recs))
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
    from benchmarks.g_accuracy import descriptor
    from benchmarks.opi_trace import describe

    q = reference.quotient
    out = []
    for j in range(reference.num_blocks):
        rows, cols = np.nonzero(reference.table == j)
        pairs = [f"{describe(descriptor(reference.desc.rep[d]))} -> {describe(descriptor(reference.desc.rep[e]))}"
                 for d, e in zip(rows[:TOP], cols[:TOP])]
        out.append({"block": j, "reward": float(q.block_reward[j]), "next_state": int(q.block_next[j]),
                    "pairs": int(len(rows)), "examples": pairs})
    return out


def learnt_blocks(partition: dict[str, Any]) -> list[dict[str, Any]]:
    """Each learnt block's reward and the learnt abstract state it leads to."""
    q = partition["quotient"]
    return [{"block": k, "reward": float(q.block_reward[k]), "next_state": int(q.block_next[k])}
            for k in range(q.num_blocks)]


def trial_of(path: Path) -> int:
    """The trial seed in a source partition's file name (``<source>_t<n>_<fingerprint>.pkl``)."""
    m = re.search(r"_t(\d+)_[0-9a-f]+\.pkl$", path.name)
    if m is None:
        raise AgreementError(f"{path}: not a Table 4.1 source partition (expected <source>_t<n>_<fingerprint>.pkl)")
    return int(m.group(1))


def trial_outcomes(ledger: Path | None, row: str) -> dict[int, dict[str, Any]]:
    """The options trials of ``row`` in a Table 4.1 ledger, by trial seed."""
    if ledger is None:
        return {}
    out: dict[int, dict[str, Any]] = {}
    for line in ledger.read_text().splitlines():
        rec = json.loads(line)
        value = rec.get("value", rec)
        if isinstance(value, dict) and value.get("row") == row and value.get("method") == "options":
            out[int(value["seed"])] = {"steps_to_threshold": value.get("steps_to_threshold"),
                                       "episodes": value.get("episodes")}
    return out


def run(row_key: str, partitions: list[Path], *, states: int = 100, reference_states: int = 400,
        resolution: int = 112, seed: int = 0, trials: Path | None = None,
        confidence_threshold: float | None = None, progress: Any = None) -> dict[str, Any]:
    """Every partition of ``partitions`` (all of row ``row_key``'s source) scored on ``states``
    states of the source's and of the target's episodes against one exact reference; abstract
    states projected at ``confidence_threshold`` (None: the campaign's default T_c)."""
    from benchmarks.g_accuracy import generate_states
    from benchmarks.options_vs_dqn import exact_reference
    from experiments.table_4_1 import ROWS, TableConfig
    from sim.seeding import make_rng

    if row_key not in ROWS:
        raise AgreementError(f"unknown row {row_key!r}; expected one of {', '.join(ROWS)}")
    if states < 1 or reference_states < 1:
        raise AgreementError(f"states and reference_states must be >= 1, got {states} and {reference_states}")
    if not partitions:
        raise AgreementError("no partition files given")
    trial_seeds = [trial_of(p) for p in partitions]
    progress = progress or (lambda message: print(message, flush=True))
    row, config = ROWS[row_key], TableConfig(resolution=resolution)
    if confidence_threshold is not None:
        config = dataclasses.replace(config, confidence_threshold=confidence_threshold)
    t0 = time.perf_counter()
    source = config.source_spec(row).make()
    target = config.spec(row.target, row.target_pucks).make()
    reference = exact_reference(source, [target], states=reference_states, seed=seed)
    progress(f"reference of {row.source_key}: {reference.num_blocks} blocks / "
             f"{reference.minimization.num_state_blocks} states over {reference.num_descriptors} descriptors "
             f"({time.perf_counter() - t0:.0f} s)")
    rng = make_rng(seed * 1000 + 11)  # not the reference's stream: scored states are fresh ones
    scenes = {"source": generate_states(source, states, rng, reference.desc.copy()),
              "target": generate_states(target, states, rng, reference.desc.copy())}
    outcomes = trial_outcomes(trials, row_key)
    results = []
    for path, trial in zip(partitions, trial_seeds):
        t1 = time.perf_counter()
        with open(path, "rb") as f:
            partition = pickle.load(f)
        summary = partition["summary"]
        entry: dict[str, Any] = {"file": str(path), "trial": trial,
                                 "learnt": {k: summary[k] for k in ("num_blocks", "num_states", "iterations", "stop_reason")},
                                 "outcome": outcomes.get(trial), "blocks": learnt_blocks(partition)}
        for name, records in scenes.items():
            labels = label_states(partition, reference, records, confidence_threshold=config.confidence_threshold,
                                  confidence_rule=config.confidence_rule)
            entry[name] = score_scene(labels, len(records))
        entry["wall_s"] = time.perf_counter() - t1
        results.append(entry)
        src, tgt = entry["source"]["pixels"], entry["target"]["pixels"]
        progress(f"{path.name}: {summary['num_blocks']} blocks / {summary['num_states']} states; pixels on the source "
                 f"homogeneity {src['homogeneity']:.3f} completeness {src['completeness']:.3f} refinement "
                 f"{src['refinement_accuracy']:.3f}, on the target {tgt['homogeneity']:.3f} / {tgt['completeness']:.3f} / "
                 f"{tgt['refinement_accuracy']:.3f}; outcome {entry['outcome']} ({entry['wall_s']:.0f} s)")
    source.close()
    target.close()
    return {"row": row_key, "resolution": resolution, "seed": seed, "states": states,
            "reference_states": reference_states, "confidence_threshold": config.confidence_threshold,
            "reference": {"blocks": int(reference.num_blocks), "states": int(reference.minimization.num_state_blocks),
                          "descriptors": int(reference.num_descriptors), "blocks": exact_blocks(reference)},
            "partitions": results, "wall_s": time.perf_counter() - t0}


def markdown_rows(result: dict[str, Any]) -> list[str]:
    """One table row per partition of a :func:`run` result: row, trial, learnt blocks / states,
    then on the source's scenes the pixels' refinement accuracy, homogeneity and completeness and
    the abstract states' refinement accuracy, the same on the target's, and the trial's steps to
    80% (never / not run)."""
    def fmt(scene: dict[str, Any]) -> str:
        px, st = scene["pixels"], scene["abstract_states"]
        if px is None:
            return "- | - | - | -"
        states = f"{st['refinement_accuracy']:.2f}" if st is not None else "-"
        return f"{px['refinement_accuracy']:.3f} | {px['homogeneity']:.3f} | {px['completeness']:.3f} | {states}"

    rows = []
    for e in result["partitions"]:
        outcome = e["outcome"]
        reached = "not run" if outcome is None else ("never" if outcome["steps_to_threshold"] is None
                                                     else f"{outcome['steps_to_threshold']:,}")
        rows.append(f"| {result['row']} | {e['trial']} | {e['learnt']['num_blocks']} / {e['learnt']['num_states']} | "
                    f"{fmt(e['source'])} | {fmt(e['target'])} | {reached} |")
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from sim.atomic import atomic_write_bytes

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--row", required=True, help="the Table 4.1 row whose source the partitions are of (e.g. component3-stack3)")
    p.add_argument("--partitions", type=Path, nargs="+", required=True,
                   help="source partition files of that row (sources/<source>_t<n>_<fingerprint>.pkl)")
    p.add_argument("--trials", type=Path, default=None, help="the campaign's ledger (trials.jsonl), for each trial's outcome")
    p.add_argument("--states", type=int, default=100, help="scored states of each scene (default 100)")
    p.add_argument("--reference-states", type=int, default=400,
                   help="states of each scene the exact partition is made over (default 400, as the exact-source probe)")
    p.add_argument("--resolution", type=int, default=112, help="the campaign's resolution in px (default 112)")
    p.add_argument("--seed", type=int, default=0, help="seed of the reference's and the scored states' episodes")
    p.add_argument("--confidence-threshold", type=float, default=None,
                   help="T_c of the options' projection the abstract states are read with (default: the campaign's, 0.9)")
    p.add_argument("--out", type=Path, default=None, help="write the scores as JSON here")
    a = p.parse_args(argv)
    try:
        result = run(a.row, a.partitions, states=a.states, reference_states=a.reference_states,
                     resolution=a.resolution, seed=a.seed, trials=a.trials,
                     confidence_threshold=a.confidence_threshold)
    except AgreementError as e:
        p.error(str(e))
    result["command"] = {k: (str(v) if isinstance(v, Path) else [str(x) for x in v] if isinstance(v, list) else v)
                         for k, v in vars(a).items()}
    print("\n".join(markdown_rows(result)), flush=True)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(a.out, json.dumps(result, indent=1).encode())
    return result


if __name__ == "__main__":
    main()
