"""How close a learnt partition is to the exact one: Table 4.1's source partitions (OPI with g)
scored against the exact partition of their source task, on the source's scenes and on the
target's.

A Table 4.1 trial transfers the options of one source partition (``sources/<source>_t<n>_*.pkl``:
g, the quotient MDP and its summary), so a row whose options never reach 80% may fail because that
partition is wrong, or because options from a right one do not help the target's DQN. The exact
options of ``benchmarks/options_vs_dqn.py --source ...`` answer the second question per row; this
benchmark answers the first per trial, without running a DQN: each partition is scored by
:mod:`experiments.agreement` (homogeneity, completeness, V-measure, ARI and the refinement
accuracy by count majority and by share, over pixel actions and over abstract states, with their
breakdowns) against the source task's exact partition (:func:`experiments.exact_reference.exact_reference`, made over states of
the source's episodes and of the target's) on ``--states`` fresh states of the source's episodes
and as many of the target's.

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

from experiments.agreement import AgreementError, exact_blocks, label_states, learnt_blocks, score_scene, scored_states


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
    from experiments.exact_reference import exact_reference
    from experiments.table_4_1 import ROWS, TableConfig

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
    scenes = scored_states(reference, {"source": source, "target": target}, states, seed)
    outcomes = trial_outcomes(trials, row_key)
    results = []
    for path, trial in zip(partitions, trial_seeds):
        t1 = time.perf_counter()
        with open(path, "rb") as f:
            partition = pickle.load(f)
        summary = partition["summary"]
        entry: dict[str, Any] = {"file": str(path), "trial": trial,
                                 "learnt": {k: summary[k] for k in ("num_blocks", "num_states", "iterations", "stop_reason")},
                                 "outcome": outcomes.get(trial), "blocks": learnt_blocks(partition["quotient"])}
        for name, records in scenes.items():
            labels = label_states(partition["classifier"], partition["quotient"], reference, records,
                                  confidence_threshold=config.confidence_threshold,
                                  confidence_rule=config.confidence_rule)
            entry[name] = score_scene(labels, len(records))
        entry["wall_s"] = time.perf_counter() - t1
        results.append(entry)
        src, tgt = entry["source"]["pixels"], entry["target"]["pixels"]
        progress(f"{path.name}: {summary['num_blocks']} blocks / {summary['num_states']} states; pixels on the source "
                 f"homogeneity {src['homogeneity']:.3f} completeness {src['completeness']:.3f} refinement "
                 f"{src['refinement_accuracy']:.3f} (by share {src['share_refinement_accuracy']:.3f}), on the target "
                 f"{tgt['homogeneity']:.3f} / {tgt['completeness']:.3f} / {tgt['refinement_accuracy']:.3f} "
                 f"({tgt['share_refinement_accuracy']:.3f}); outcome {entry['outcome']} ({entry['wall_s']:.0f} s)")
    source.close()
    target.close()
    return {"row": row_key, "resolution": resolution, "seed": seed, "states": states,
            "reference_states": reference_states, "confidence_threshold": config.confidence_threshold,
            "reference": {"blocks": int(reference.num_blocks), "states": int(reference.minimization.num_state_blocks),
                          "descriptors": int(reference.num_descriptors), "exact_blocks": exact_blocks(reference)},
            "partitions": results, "wall_s": time.perf_counter() - t0}


def markdown_rows(result: dict[str, Any]) -> list[str]:
    """One table row per partition of a :func:`run` result: row, trial, learnt blocks / states,
    then on the source's scenes the pixels' refinement accuracy (count-majority mapping, then the
    share mapping), homogeneity and completeness and the abstract states' refinement accuracy, the
    same on the target's, and the trial's steps to 80% (never / not run)."""
    def fmt(scene: dict[str, Any]) -> str:
        px, st = scene["pixels"], scene["abstract_states"]
        if px is None:
            return "- | - | - | - | -"
        states = f"{st['refinement_accuracy']:.2f}" if st is not None else "-"
        return (f"{px['refinement_accuracy']:.3f} | {px['share_refinement_accuracy']:.3f} | {px['homogeneity']:.3f} | "
                f"{px['completeness']:.3f} | {states}")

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
