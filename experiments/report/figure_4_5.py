"""Figure 4.5's summary (``grid_search.json``), plot and console lines from the ledger's records,
and the driver (:data:`EXPERIMENT`) that runs and reports the campaign."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from envs.task_table import TaskSpec
from experiments.campaign.experiment import Experiment
from experiments.campaign.plan import planner
from experiments.figure_4_5 import (EXPERIMENT_NAME, LEDGER_FILE, SweepConfig, SweepStats, choose_cell,
                                    finished_cells, jobs, ledger, run_sweep, waiting_cells)
from experiments.report import Report, run_info
from experiments.report.markdown import header as table_header, row
from experiments.report.stats import SPREAD, plus_minus, sample_std

def summarise(config: SweepConfig, rows: list[dict[str, Any]], references: list[dict[str, Any]] = (),
              collect_summaries: dict[tuple[str, int], dict[str, Any]] | None = None) -> dict[str, Any]:
    """Per task and (T_a, T_c): mean / std over the reported seeds of the reward per episode, with
    raw values and the selection seed's reward; per task the reference policies' per-seed rewards,
    the collecting DQN's per-seed results, the best cell by reported mean (chosen on the reported
    seeds) and the cell the selection seed chooses (``chosen_cell``, None without one; with how many
    of the grid's cells the selection seed has scored, ``selection_cells_scored`` of ``selection_cells``)."""
    tasks = {}
    for t in config.tasks:
        env_id = TaskSpec(t).env_id
        selection = config.selection_seed
        refs = sorted((r for r in references if r["env_id"] == env_id and r["seed"] != selection),
                      key=lambda r: r["seed"])
        reference = {p: {"seeds": [int(r["seed"]) for r in refs],
                         "rewards": [float(r[p]["mean_reward"]) for r in refs],
                         "mean_reward": float(np.mean([r[p]["mean_reward"] for r in refs])) if refs else None}
                     for p in ("random", "scripted")}
        collected = sorted(((s, c) for (e, s), c in (collect_summaries or {}).items() if e == env_id))
        collection = {"seeds": [s for s, _ in collected],
                      "goal_transitions": [int(c["goal_transitions"]) for _, c in collected],
                      "dqn_success_rate_last50": [float(c["dqn_success_rate_last50"]) for _, c in collected],
                      "wall_s": [float(c.get("wall_s", 0.0)) for _, c in collected],
                      "core_s": [c.get("core_s") for _, c in collected],
                      "reward_fit_core_s": [c.get("reward_fit_core_s") for _, c in collected]}
        grid = []
        for area, ta, tc in ((a, ta, tc) for a in config.min_block_areas for ta in config.size_thresholds
                             for tc in config.confidence_thresholds):
                matching = sorted((r for r in rows if r["env_id"] == env_id and int(r["size_threshold"]) == int(ta)
                                   and float(r["confidence_threshold"]) == float(tc)
                                   and int(r.get("min_block_area", 1)) == int(area)), key=lambda r: r["seed"])
                sel = [r for r in matching if int(r["seed"]) != selection]
                chooser = next((r for r in matching if int(r["seed"]) == selection), None)
                rewards = [float(r["mean_reward"]) for r in sel]
                grid.append({
                    "size_threshold": int(ta), "confidence_threshold": float(tc), "min_block_area": int(area),
                    "projection": "thesis" if area == 1 else f"robust (blocks on >= {area} actions)", "n": len(sel),
                    "mean_reward": float(np.mean(rewards)) if rewards else None,
                    "std_reward": sample_std(rewards),
                    "mean_success_rate": float(np.mean([r["success_rate"] for r in sel])) if sel else None,
                    "seeds": [int(r["seed"]) for r in sel], "rewards": rewards,
                    "success_rates": [float(r["success_rate"]) for r in sel],
                    "num_sa_blocks": [int(r["num_sa_blocks"]) for r in sel],
                    "stop_reasons": [r["stop_reason"] for r in sel],
                    "num_state_blocks": [int(r["num_state_blocks"]) for r in sel],
                    "g_balanced_accuracy": [r.get("g_balanced_accuracy") for r in sel],
                    "cell_wall_s": [float(r["wall_s"]) for r in sel],
                    # CPU time (None in records made before it was kept): the whole cell and OPI's
                    # last fit of g (the reward fit it continued from is under "collection")
                    "cell_core_s": [r.get("core_s") for r in sel],
                    "iterations": [r.get("iterations") for r in sel],
                    "g_last_fit_core_s": [r.get("g_last_fit_core_s") for r in sel],
                    # beyond the thesis: the final partition's refinement accuracy against the
                    # task's exact partition, over pixel actions, its learnt blocks mapped by
                    # count majority and by share (None where not scored or made before the share)
                    "refinement_accuracy": [_refinement(r) for r in sel],
                    "share_refinement_accuracy": [_refinement(r, "share_refinement_accuracy") for r in sel],
                    "selection_reward": None if chooser is None else float(chooser["mean_reward"]),
                    "selection_wall_s": None if chooser is None else float(chooser["wall_s"]),
                    "selection_core_s": None if chooser is None else chooser.get("core_s"),
                    # beyond the thesis: the other quotient policies' rewards on the same episodes
                    # (None where a record was made without them)
                    **({"extra_policies": {spec: {"rewards": [_extra_reward(r, spec) for r in sel],
                                                  "selection_reward": None if chooser is None
                                                  else _extra_reward(chooser, spec)}
                                           for spec in config.extra_policies}} if config.extra_policies else {})})
        best_cells, chosen_cells = {}, {}
        keep = ("size_threshold", "confidence_threshold", "min_block_area", "mean_reward", "std_reward", "n",
                "rewards", "selection_reward")
        for area in config.min_block_areas:
            filled = [c for c in grid if c["n"] and c["min_block_area"] == int(area)]
            best = max(filled, key=lambda c: c["mean_reward"]) if filled else None
            best_cells[str(int(area))] = None if best is None else {k: best[k] for k in keep}
            # the cell the selection seed chooses (ties: the first in grid order), reported on the others;
            # until the selection seed has scored every cell it is the one leading so far
            area_cells = [c for c in grid if c["min_block_area"] == int(area)]
            scored = [(c, c["selection_reward"]) for c in area_cells if c["selection_reward"] is not None]
            pick = choose_cell(scored)
            chosen_cells[str(int(area))] = None if pick is None else {
                **{k: pick[k] for k in keep},
                "selection_cells_scored": len(scored), "selection_cells": len(area_cells)}
        tasks[t] = {"env_id": env_id, "spec": config.task_spec(t).to_dict(), "cells": grid,
                    "best_cell": best_cells, "selection_seed": selection, "chosen_cell": chosen_cells,
                    "stopped_by_iteration_cap": sum(r == "max_iterations" for c in grid for r in c["stop_reasons"]),
                    "references": reference, "collection": collection}
    return {"metric": "mean reward per episode of the quotient-MDP policy (goal = 10, max 10)",
            "spread": f"std_reward: {SPREAD} over the reported seeds (null with one)",
            "scale": config.scale(), "tasks": tasks}


def _extra_reward(record: dict[str, Any], spec: str) -> float | None:
    """The reward of extra policy ``spec`` in a cell record (None: not scored there)."""
    score = record.get("extra_policies", {}).get(spec)
    return None if score is None else float(score["mean_reward"])


def plot_grid(path: Path, config: SweepConfig, summary: dict[str, Any]) -> Path:
    """Figure 4.5: one panel per task, reward vs T_a, one line per T_c, std error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    n = len(config.tasks)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.6), sharey=True, squeeze=False)
    xs = np.arange(len(config.size_thresholds))
    for ax, t in zip(axes[0], config.tasks):
        cells = summary["tasks"][t]["cells"]
        lines = [(area, tc) for area in config.min_block_areas for tc in config.confidence_thresholds]
        k = len(lines)
        for j, (area, tc) in enumerate(lines):
            sel = [c for c in cells if c["confidence_threshold"] == float(tc) and c["min_block_area"] == int(area)]
            m = [np.nan if c["mean_reward"] is None else c["mean_reward"] for c in sel]
            s = [0.0 if c["std_reward"] is None else c["std_reward"] for c in sel]
            off = (j - (k - 1) / 2) * 0.06
            label = f"T_c = {tc:g}" + ("" if area == 1 else f", robust (area >= {area})")
            bars = ax.errorbar(xs + off, m, yerr=s, marker="o" if area == 1 else "s", capsize=3,
                               linestyle="-" if area == 1 else "--", label=label)
            for x, mean, cell in zip(xs + off, m, sel):  # a campaign in progress: each point's own seed count
                if cell["n"] and cell["n"] < config.seeds:
                    ax.annotate(f"n={cell['n']}", (x, mean), xytext=(3, -9), textcoords="offset points", fontsize=6,
                                color=bars[0].get_color())
        refs = summary["tasks"][t].get("references", {})
        for name, style in (("random", ":"), ("scripted", "--")):
            m = refs.get(name, {}).get("mean_reward")
            if m is not None:
                ax.axhline(m, color="grey", linestyle=style, linewidth=1, label=f"{name} policy")
        ax.set_xticks(xs, [str(v) for v in config.size_thresholds])
        ax.set_xlabel("block size threshold T_a")
        ax.set_title(t)
        ax.set_ylim(-0.5, 10.5)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("reward per episode (max 10)")
    axes[0][-1].legend(fontsize=8)
    sc = summary["scale"]
    done = max((len(c.get("seeds") or []) for t in config.tasks for c in summary["tasks"][t]["cells"]), default=0)
    seeds = f"{config.seeds} seeds" if done >= config.seeds else f"up to {done} of {config.seeds} seeds so far"
    fig.suptitle(f"OPI grid search: {seeds}, {sc['resolution']} px on {sc['workspace_m']:.3f} m, "
                 f"{sc['transitions']} transitions ({sc['scripted_fraction']:.0%} scripted episodes), "
                 f"{sc['drn_steps']} DRN steps, {sc['episodes']} episodes", fontsize=9)
    return save_figure(fig, path)


def text_lines(doc: dict[str, Any]) -> list[str]:
    """One console line per task: every filled cell's mean +- std, the floor and the ceiling."""
    lines = []
    for task, entry in doc["tasks"].items():
        cells = ", ".join(f"T_a={c['size_threshold']} T_c={c['confidence_threshold']:g}"
                          f"{'' if c['min_block_area'] == 1 else ' area>=' + str(c['min_block_area'])}: "
                          f"{plus_minus(c['mean_reward'], c['std_reward'])}" for c in entry["cells"] if c["n"])
        refs = entry["references"]
        floor_ceiling = "" if refs["random"]["mean_reward"] is None else (
            f" (random {refs['random']['mean_reward']:.2f}, scripted {refs['scripted']['mean_reward']:.2f})")
        chosen = "".join(
            f"; chosen on seed {entry['selection_seed']}{'' if area == '1' else ' (area>=' + area + ')'}: "
            f"T_a={c['size_threshold']} T_c={c['confidence_threshold']:g} -> "
            f"{plus_minus(c['mean_reward'], c['std_reward'])} on the others"
            for area, c in entry.get("chosen_cell", {}).items() if c is not None and c["mean_reward"] is not None)
        lines.append(f"{task}: {cells}{floor_ceiling}{chosen}")
    return lines


def document(config: SweepConfig, stats: SweepStats, command: str, out: Path) -> Report:
    """``grid_search.json``, its plot and the console lines of a finished sweep."""
    summary = summarise(config, stats.rows, stats.references, stats.collect_summaries)
    doc = {"experiment": "thesis Figure 4.5: OPI grid search over T_a x T_c", "config": config.to_dict(),
           "command": command, **summary,
           "run": run_info(stats.wall_s, Path(out) / LEDGER_FILE, total_cells=stats.total_cells,
                           new_cells=stats.new, skipped_cells=stats.skipped, collections=stats.collections,
                           cell_wall_s_sum=sum(float(r["wall_s"]) for r in stats.rows))}
    return doc, lambda path: plot_grid(path, config, summary), text_lines(doc)


def markdown(doc: dict[str, Any]) -> str:
    """Every filled cell of ``doc`` (a ``grid_search.json``) seed by seed, as markdown tables: per
    task, the chosen cells first, then the others; per seed the reward, the extra policies' rewards,
    the partition (state-action blocks / abstract states, why OPI stopped), g's balanced accuracy,
    the refinement accuracy against the exact partition (count majority / share) and the cell's CPU
    seconds; then the selection seed's reward and the mean +- std over the reported seeds."""
    scale = doc["scale"]
    extras = list(doc["config"].get("extra_policies") or [])
    lines = [f"# {doc['experiment']}: every cell, seed by seed", "",
             f"`{doc['command']}`", "",
             f"Scale: {scale['resolution']} px on {scale['workspace_m']:.3f} m, {scale['transitions']} transitions, "
             f"{scale['drn_steps']} DRN steps a fit, {scale['episodes']} episodes a cell, at most "
             f"{scale['max_blocks']} blocks. Reward per episode (goal = 10) of the quotient policy"
             + (f"; beside it, the same episodes acted by {', '.join(f'`{e}`' for e in extras)}" if extras else "")
             + ". Refinement accuracy: the final partition against the task's exact one (count majority / share;"
             " a dash where not scored).", ""]
    header = ["cell", "seed", "reward", *extras, "blocks / states", "stop", "g bal. acc.", "refinement", "core-s"]
    for task, entry in doc["tasks"].items():
        chosen = {(c["size_threshold"], c["confidence_threshold"], c["min_block_area"])
                  for c in entry.get("chosen_cell", {}).values() if c is not None}
        cells = sorted((c for c in entry["cells"] if c["n"] or c["selection_reward"] is not None),
                       key=lambda c: (c["size_threshold"], c["confidence_threshold"], c["min_block_area"]) not in chosen)
        refs = entry["references"]
        floor_ceiling = "" if refs["random"]["mean_reward"] is None else (
            f" (random policy {refs['random']['mean_reward']:.2f}, scripted {refs['scripted']['mean_reward']:.2f})")
        lines += [f"## {task}{floor_ceiling}", ""]
        if not cells:
            lines += ["No cell yet.", ""]
            continue
        lines += table_header(header)
        for c in cells:
            key = (c["size_threshold"], c["confidence_threshold"], c["min_block_area"])
            name = f"T_a {key[0]}, T_c {key[1]:g}" + ("" if key[2] == 1 else f", area >= {key[2]}")
            name = f"**{name}** (chosen)" if key in chosen else name
            extra = c.get("extra_policies", {})
            if c["selection_reward"] is not None:
                lines.append(row([name, f"{entry['selection_seed']} (selection)", _num(c["selection_reward"], 1),
                                   *(_num(extra.get(e, {}).get("selection_reward"), 1) for e in extras),
                                   "", "", "", "", _num(c.get("selection_core_s"), 0)]))
                name = ""
            for i, seed in enumerate(c["seeds"]):
                count, share = c["refinement_accuracy"][i], c["share_refinement_accuracy"][i]
                lines.append(row([name, str(seed), _num(c["rewards"][i], 1),
                                   *(_num(extra.get(e, {}).get("rewards", [None] * len(c["seeds"]))[i], 1) for e in extras),
                                   f"{c['num_sa_blocks'][i]} / {c['num_state_blocks'][i]}", c["stop_reasons"][i],
                                   _num(c["g_balanced_accuracy"][i], 3),
                                   "-" if count is None else f"{count:.2f} / {_num(share, 2)}",
                                   _num(c["cell_core_s"][i], 0)]))
                name = ""
            if c["n"]:
                spread = [plus_minus(c["mean_reward"], c["std_reward"])]
                for e in extras:
                    values = [v for v in extra.get(e, {}).get("rewards", []) if v is not None]
                    spread.append(plus_minus(float(np.mean(values)), sample_std(values)) if values else "-")
                lines.append(row(["", f"mean of {c['n']}", *spread, "", "", "", "", ""]))
        lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


def _num(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:,.{digits}f}"


def _refinement(record: dict[str, Any], score: str = "refinement_accuracy") -> float | None:
    """A cell's pixel refinement accuracy against the exact partition (None: not scored)."""
    pixels = (record.get("agreement") or {}).get("pixels")
    return None if pixels is None or score not in pixels else float(pixels[score])


def _describe(cell: dict[str, Any]) -> str | None:
    if cell.get("kind") != "cell":
        return None
    extras = ", ".join(f"{spec} {score['mean_reward']:.1f}" for spec, score in cell.get("extra_policies", {}).items())
    if _refinement(cell) is not None:
        share = _refinement(cell, "share_refinement_accuracy")
        refinement = f"refinement accuracy {_refinement(cell):.2f}" + (f" (by share {share:.2f})" if share is not None else "")
        extras = ", ".join(x for x in (extras, refinement) if x)
    return (f"{cell['env_id'].split('/')[-1]} s{cell['seed']} T_a={cell['size_threshold']} "
            f"T_c={cell['confidence_threshold']:g}: {cell['mean_reward']:.1f}" + (f" ({extras})" if extras else ""))


EXPERIMENT = Experiment(
    name=EXPERIMENT_NAME, config=SweepConfig,
    presets={"reported": SweepConfig, "tiny": SweepConfig.tiny, "full": SweepConfig.full,
             "context": SweepConfig.context, "settled-g": SweepConfig.settled_g},
    run=lambda config, out, on_record: run_sweep(config, out, on_cell=on_record),
    total=lambda config: config.cell_count(), finished=finished_cells, report=document,
    description="Grid search over OPI's block size threshold T_a and confidence threshold T_c (thesis Figure 4.5).",
    out_default="runs/grid_search", output_name=lambda config: "grid_search", unit="cells", describe=_describe,
    plan=planner(jobs, ledger, waiting_cells), markdown=markdown,
    legacy_flags={"--steps": "--collect-steps", "--transitions": "--num-transitions", "--episodes": "--eval-episodes"})
"""The Figure 4.5 driver (``python -m scripts.grid_search``, ``scripts.campaign figure_4_5``)."""
