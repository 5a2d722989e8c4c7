"""Table 4.1's and Figure 4.2's summaries (``table_4_1.json``, ``figure_4_2.json``), plots and
console lines from the ledger's records, and the driver (:data:`EXPERIMENT`) that runs and
reports the campaign."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from experiments.campaign.experiment import Experiment
from experiments.campaign.plan import planner
from experiments.report import Report, run_info
from experiments.report.markdown import header as table_header, row
from experiments.report.predictions import PREDICTIONS_FILE, claim_text, grade, load_predictions, tally
from experiments.report.stats import SPREAD, plus_minus, sample_std, welch_p
from experiments.table_4_1 import (BASELINE_METHODS, EXPERIMENT_NAME, LEDGER_FILE, METHOD_NAMES, PRESETS, ROWS,
                                   TableConfig, TableStats, borrowed_baselines, finished_trials, jobs, ledger,
                                   run_table)


def runs_of(records: list[dict[str, Any]], row_key: str, method: str) -> list[dict[str, Any]]:
    """The records of ``method`` in row ``row_key`` (a DQN from scratch: those of the row's target)."""
    row = ROWS[row_key]
    if method == "dqn":
        return [r for r in records if r["method"] == "dqn" and r["target"] == f"{row.target}{row.target_pucks}"]
    return [r for r in records if r["method"] == method and r["row"] == row_key]


def _reached(values: list[int | None]) -> list[float]:
    return [float(v) for v in values if v is not None]


def _as_budget(values: list[int | None], budget: int) -> list[float]:
    return [float(budget if v is None else v) for v in values]


def _faster(p: float | None, stats: dict[str, Any], name: str) -> bool:
    """Bold as the thesis: p < 0.1 and the options' mean below the baseline's."""
    base = stats[name.split("_vs_")[1]]["mean"]
    return p is not None and p < 0.1 and stats["options"]["mean"] is not None and base is not None \
        and stats["options"]["mean"] < base


def _mean_as_budget(values: list[int | None], budget: int) -> float | None:
    return float(np.mean(_as_budget(values, budget))) if values else None


BASELINES = tuple(METHOD_NAMES[m] for m in BASELINE_METHODS)
"""The columns options are compared with."""


def orderings(config: TableConfig, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Where options come sooner than each baseline, ours against the thesis's, over the rows
    (``summarise``'s): the reading of Table 4.1 the thesis draws. Sooner, ours: the options'
    mean steps to 80% below the baseline's, each "never" counted as the budget (a conservative
    bound, as ``p_values_never_as_budget``), on rows where both columns have all their trials;
    the others are ``pending``. Sooner, the thesis's: its options mean below the baseline's, or
    its baseline a dash. Bold: options faster with p < 0.1 (never as the budget)."""
    out: dict[str, Any] = {}
    for base in BASELINES:
        name = f"options_vs_{base}"
        counted = [r for r in rows if "options" in r["trials"] and base in r["trials"]]
        complete = [r for r in counted if all(r["stats"][c]["n"] == config.seeds for c in ("options", base))]
        thesis_sooner = [r["key"] for r in counted if _thesis_sooner(r["thesis"], base)]
        ours_sooner = [r["key"] for r in complete
                       if _mean_as_budget(r["trials"]["options"], config.target_steps)
                       < _mean_as_budget(r["trials"][base], config.target_steps)]
        out[name] = {
            "rows": len(counted), "complete": len(complete),
            "ours_sooner": ours_sooner,
            "ours_not_sooner": [r["key"] for r in complete if r["key"] not in ours_sooner],
            "pending": [r["key"] for r in counted if r not in complete],
            "thesis_sooner": thesis_sooner,
            "thesis_baseline_reached": [r["key"] for r in counted if r["thesis"].get(base) is not None],
            "ours_bold": [r["key"] for r in complete if r["bold_never_as_budget"].get(name)],
            "thesis_bold": [r["key"] for r in counted if "options" in r["thesis_bold"]]}
    return out


def _thesis_sooner(thesis: dict[str, dict[str, float] | None], base: str) -> bool:
    options, baseline = thesis.get("options"), thesis.get(base)
    return options is not None and (baseline is None or options["mean"] < baseline["mean"])


def _faster_as_budget(p: float | None, trials: dict[str, list[int | None]], name: str, budget: int) -> bool:
    """Bold with each "never" counted as the budget: p < 0.1 and the options' mean below the
    baseline's, both so counted."""
    options, base = (_mean_as_budget(trials[c], budget) for c in ("options", name.split("_vs_")[1]))
    return p is not None and p < 0.1 and options is not None and base is not None and options < base


def summarise(config: TableConfig, rows: list[dict[str, Any]], sources: dict[str, dict[str, Any]] | None = None,
              partitions: dict[tuple[str, int], dict[str, Any]] | None = None) -> dict[str, Any]:
    """``table_4_1.json``'s rows: per-trial steps (null: never) per column, mean / std over the
    trials that reached 80%, Welch p-values of options against each baseline (on those trials),
    and whether the row is complete."""
    out = []
    for k in config.rows:
        row = config.row(k)
        trials: dict[str, list[int | None]] = {}
        curves: dict[str, list[dict[str, Any]]] = {}
        skipped: dict[str, int] = {}
        for m in config.methods:
            mine = runs_of(rows, k, m)
            skipped[METHOD_NAMES[m]] = sum("skipped" in r for r in mine)
            sel = sorted((r for r in mine if "skipped" not in r), key=lambda r: r["seed"])
            trials[METHOD_NAMES[m]] = [r["steps_to_threshold"] for r in sel]
            curves[METHOD_NAMES[m]] = [{"end_steps": r["end_steps"], "successes": r["successes"]} for r in sel]
        stats: dict[str, Any] = {}
        for col, vals in trials.items():
            reached = [float(v) for v in vals if v is not None]
            stats[col] = {"n": len(vals), "never": sum(v is None for v in vals),
                          "mean": float(np.mean(reached)) if reached else None,
                          "std": sample_std(reached)}
        p_values: dict[str, float | None] = {}
        p_never_as_budget: dict[str, float | None] = {}
        if "options" in trials:
            for base in ("dqn", "shared_weights"):
                if base in trials:
                    name = f"options_vs_{base}"
                    p_values[name] = welch_p(_reached(trials["options"]), _reached(trials[base]))
                    p_never_as_budget[name] = welch_p(_as_budget(trials["options"], config.target_steps),
                                                      _as_budget(trials[base], config.target_steps))
        expected = config.seeds * len(config.methods)
        got = sum(len(v) for v in trials.values()) + sum(skipped.values())
        src_seed_quotients = [partitions[(row.source_key, s)] for s in config.seed_values()
                              if partitions and (row.source_key, s) in partitions]
        out.append({
            "key": k, "source": f"{row.source_pucks} {row.source}", "target": f"{row.target_pucks} {row.target}",
            "label": row.label, "trials": trials, "stats": stats, "p_values": p_values,
            "p_values_never_as_budget": p_never_as_budget,
            "skipped_runs": {c: n for c, n in skipped.items() if n},
            "bold": {name: _faster(p, stats, name) for name, p in p_values.items()},
            "bold_never_as_budget": {name: _faster_as_budget(p, trials, name, config.target_steps)
                                     for name, p in p_never_as_budget.items()},
            "thesis": {c: None if v is None else {"mean": v[0], "std": v[1]} for c, v in row.thesis.items()},
            "thesis_bold": list(row.bold),
            "status": "complete" if got == expected else f"in progress ({got} of {expected} runs)",
            "scale": config.scale(),
            "source_collection": (sources or {}).get(row.source_key),
            "source_quotients": [{k2: q[k2] for k2 in ("num_states", "num_blocks", "iterations", "stop_reason")}
                                 for q in src_seed_quotients],
            "curves": curves,
            **({"cumulative_reward": cumulative_reward(rows, k, config.methods)} if config.is_grid else {})})
    return {"metric": "env steps until the goal is reached in >= 80% of a 50-episode window (null: never)",
            **({} if config.is_grid else {"orderings": orderings(config, out)}),
            "spread": f"stats.std: {SPREAD} over the trials that reached 80%",
            "p_value_test": "Welch's two-sided t-test of options against each baseline: p_values on the trials "
                            "that reached 80%, p_values_never_as_budget with a 'never' counted as the budget "
                            "(a conservative bound); bold: p < 0.1 and options faster, as the thesis "
                            "(bold_never_as_budget: the same on the never-as-budget p and means)",
            "rows": out}


def cumulative_reward(records: list[dict[str, Any]], row_key: str, methods: tuple[str, ...]) -> dict[str, Any]:
    """Figure 4.2's metric for one row: each run's cumulative reward after the episodes every run
    of every method has (``episodes``), per column the runs' values, their mean and std, and
    Welch's p of options against each other column (None with fewer than two runs a side)."""
    returns = {METHOD_NAMES[m]: [r["returns"] for r in sorted(runs_of(records, row_key, m), key=lambda r: r["seed"])
                                 if r.get("returns")] for m in methods}
    lengths = [len(run) for runs in returns.values() for run in runs]
    episodes = min(lengths) if lengths else 0
    columns = {}
    for col, runs in returns.items():
        values = [float(np.sum(run[:episodes])) for run in runs]
        columns[col] = {"runs": values, "mean": float(np.mean(values)) if values else None, "std": sample_std(values)}
    options = columns.get("options", {}).get("runs", [])
    p_values = {f"options_vs_{col}": welch_p(options, c["runs"]) for col, c in columns.items() if col != "options"}
    return {"episodes": episodes, "columns": columns, "p_values": p_values}


def success_curve(end_steps: list[int], successes: list[bool], grid: np.ndarray, window: int = 50) -> np.ndarray:
    """Success rate over the last ``window`` episodes, read at each env step of ``grid``."""
    s = np.asarray(successes, dtype=float)
    if len(s) == 0:
        return np.zeros(len(grid))
    rate = np.array([s[max(0, i + 1 - window): i + 1].mean() for i in range(len(s))])
    idx = np.searchsorted(np.asarray(end_steps), grid, side="right") - 1
    return np.where(idx >= 0, rate[np.clip(idx, 0, None)], 0.0)


def plot_table(path: Path, config: TableConfig, summary: dict[str, Any]) -> Path:
    """One panel per row: mean success rate (50-episode window) against env steps, per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    rows = [r for r in summary["rows"] if any(r["trials"][c] for c in r["trials"])] or summary["rows"]
    n = len(rows)
    cols = min(4, n)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4 * cols, 3.2 * ((n + cols - 1) // cols)),
                             squeeze=False, sharey=True)
    grid = np.linspace(0, config.target_steps, 200)
    for ax, r in zip(axes.flat, rows):
        for col, runs in r["curves"].items():
            if not runs:
                continue
            ys = np.stack([success_curve(c["end_steps"], c["successes"], grid) for c in runs])
            ax.plot(grid, ys.mean(axis=0), label=f"{col} ({len(runs)})",
                    color=f"C{list(METHOD_NAMES.values()).index(col)}")
        ax.axhline(0.8, color="grey", linestyle=":", linewidth=1)
        ax.set_title(r["label"] + ("" if r["status"] == "complete" else " (in progress)"), fontsize=9)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes[0][0].set_ylabel("success rate, last 50 episodes")
    axes[0][0].legend(fontsize=7)
    sc = config.scale()
    fig.suptitle(f"Table 4.1 transfer: {sc['resolution']} px, {sc['transitions']} source transitions, "
                 f"{sc['target_steps']} target steps, mean over trials", fontsize=9)
    return save_figure(fig, path)


def plot_cumulative_reward(path: Path, config: TableConfig, rows: list[dict[str, Any]]) -> Path:
    """Figure 4.2's layout: one panel per row, cumulative reward against episodes, mean over runs
    per method (each run cut to the episodes every run of the method has)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    fig, axes = plt.subplots(1, len(config.rows), figsize=(4.5 * len(config.rows), 3.4), squeeze=False)
    for ax, key in zip(axes[0], config.rows):
        for m in config.methods:
            runs = [np.cumsum(r["returns"]) for r in runs_of(rows, key, m) if r.get("returns")]
            if not runs:
                continue
            n = min(len(c) for c in runs)
            ys = np.stack([c[:n] for c in runs])
            ax.plot(np.arange(1, n + 1), ys.mean(axis=0), label=f"{METHOD_NAMES[m]} ({len(runs)})",
                    color=f"C{list(METHOD_NAMES).index(m)}")
        ax.set_title(config.row(key).label, fontsize=9)
        ax.set_xlabel("episodes")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("cumulative reward")
    where = f"{config.grid_size} x {config.grid_size} grid" if config.is_grid else f"{config.resolution} px"
    fig.suptitle(f"Figure 4.2: {where}, {config.target_steps} steps per run, mean over runs", fontsize=9)
    return save_figure(fig, path)


def _fmt(stat: dict[str, Any]) -> str:
    if stat["mean"] is None:
        return f"never ({stat['never']}/{stat['n']})" if stat["n"] else "-"
    never = f", {stat['never']} never" if stat["never"] else ""
    return f"{plus_minus(stat['mean'], stat['std'], digits=0)} (n={stat['n']}{never})"


def text_lines(doc: dict[str, Any]) -> list[str]:
    """One console line per row: each column's steps to 80%, the p-values, the row's status."""
    lines = []
    for r in doc["rows"]:
        cols = ", ".join(f"{c}: {_fmt(s)}" for c, s in r["stats"].items())
        ps = ", ".join(f"{k} p={v:.3f}" for k, v in r["p_values"].items() if v is not None)
        lines.append(f"{r['label']}: {cols}{'; ' + ps if ps else ''} [{r['status']}]")
    lines += [_ordering(name, o) for name, o in doc.get("orderings", {}).items() if o["rows"]]
    if doc.get("predictions"):
        lines.append(f"predictions committed before their outcomes: {tally(doc['predictions'])}")
    return lines


def _ordering(name: str, o: dict[str, Any]) -> str:
    """The thesis's reading of one comparison (``orderings[name]``) in a sentence."""
    return (f"{name.replace('_', ' ')}: options sooner on {len(o['ours_sooner'])} of {o['complete']} complete rows "
            f"({len(o['pending'])} pending; the thesis: {len(o['thesis_sooner'])} of {o['rows']}); bold on "
            f"{len(set(o['ours_bold']) & set(o['thesis_bold']))} of the thesis's {len(o['thesis_bold'])} bold rows")


COLUMN_TITLES = {"options": "Options", "goal_option": "Goal option", "dqn": "Baseline",
                 "shared_weights": "Baseline, share weights"}
"""The thesis's column titles (Table 4.1), by the JSON's column names."""


def markdown(doc: dict[str, Any]) -> str:
    """``doc`` (a ``table_4_1.json`` or ``figure_4_2.json``) as markdown: the table in the thesis's
    layout with the thesis's values beside ours, then every trial's steps per row."""
    rows = doc["rows"]
    grid = bool(doc["config"].get("grid_size"))
    columns = _columns(doc)
    budget = rows[0]["scale"]["target_steps"] if rows else 0
    lines = [f"# {doc['experiment']}", "", f"`{doc['command']}`", "",
             f"Env steps to the first 50-episode window with >= 80% success: mean +- std over the trials that got "
             f"there, (k of n) the trials that did; never: none within the budget of {budget:,} steps. **Bold** "
             "options: sooner than the DQN baseline with Welch p < 0.1, a never counted as the budget"
             + (". The thesis prints this figure as cumulative-reward curves (the PNG beside this file), not as "
                "steps." if grid else " (the thesis's bold, beside: p < 0.1 as printed). Thesis: 10 trials."), ""]
    borrowed = doc.get("baselines_from") or {}
    if borrowed:
        lines += ["Borrowed columns: " + "; ".join(f"{COLUMN_TITLES.get(c, c)} from the `{b['preset']}` campaign in "
                                                   f"`{b['folder']}`" for c, b in borrowed.items()) + ".", ""]
    lines += headline_table(doc)
    lines += ["", "## Every trial", "", "Steps to 80% per trial in seed order (never: not within the budget).", ""]
    header = ["Task", *(COLUMN_TITLES.get(c, c) for c in columns), "source partitions (states / blocks, stop)"]
    lines += table_header(header)
    for r in rows:
        trials = [", ".join("never" if v is None else f"{v:,}" for v in r["trials"].get(c, [])) or "-" for c in columns]
        sources = ", ".join(f"{q['num_states']} / {q['num_blocks']} ({q['stop_reason']})"
                            for q in r.get("source_quotients") or []) or "-"
        lines.append(row([r["label"], *trials, sources]))
    if grid:
        lines += ["", "## Cumulative reward (the figure's metric)", "",
                  "Each run's summed reward over the episodes every run of the row has; mean +- std over runs, and "
                  "Welch's p of options against each other column.", ""]
        lines += cumulative_table(doc)
    for name, o in doc.get("orderings", {}).items():
        if o["rows"]:
            lines += ["", _ordering(name, o) + "."]
    if doc.get("predictions"):
        lines += ["", "## Predictions committed before their outcomes", "",
                  f"From `{PREDICTIONS_FILE}` in the campaign folder (git's history shows each there before its "
                  f"trial's record): {tally(doc['predictions'])}.", ""]
        lines += table_header(["id", "trial", "prediction", "basis", "committed", "steps to 80%", "outcome"])
        for g in doc["predictions"]:
            steps = "-" if g["outcome"] == "pending" else "never" if g["steps"] is None else f"{g['steps']:,}"
            lines.append(row([g["id"], f"`{g['key']}`", claim_text(g), g["basis"], f"{g['committed']} ({g['commit']})",
                              steps, f"**{g['outcome']}**" if g["outcome"] == "failed" else g["outcome"]]))
    return "\n".join(lines) + "\n"


def _columns(doc: dict[str, Any]) -> list[str]:
    """The report's method columns, in the order its rows first name them."""
    return list(dict.fromkeys(c for r in doc["rows"] for c in r["stats"]))


def headline_table(doc: dict[str, Any]) -> list[str]:
    """The table in the thesis's layout (``doc``: a ``table_4_1.json`` or ``figure_4_2.json``): per
    row ours (mean +- std over the trials that reached 80%, k of n), Welch's p of options against
    the DQN with a never counted as the budget, the thesis's values (bold as printed) and the
    row's status. Markdown lines, title row first; the STEM.md and the README show the same table."""
    rows = doc["rows"]
    columns = _columns(doc)
    # the thesis's values are Table 4.1's, of the pixel world; Figure 4.2 prints curves, not steps
    thesis_columns = [] if doc["config"].get("grid_size") else [
        c for c in columns if any((r.get("thesis") or {}).get(c) is not None for r in rows)]
    lines = table_header(["Task", *(COLUMN_TITLES.get(c, c) for c in columns), "p vs baseline (never = budget)",
                          *(f"thesis: {COLUMN_TITLES.get(c, c)}" for c in thesis_columns), "status"])
    for r in rows:
        bold = (r.get("bold_never_as_budget") or {}).get("options_vs_dqn", False)
        ours = [_steps(r["stats"][c], bold and c == "options") if c in r["stats"] else "" for c in columns]
        p = (r.get("p_values_never_as_budget") or {}).get("options_vs_dqn")
        thesis = []
        for c in thesis_columns:
            value = (r.get("thesis") or {}).get(c)
            text = "-" if value is None else plus_minus(value["mean"], value["std"], digits=0, grouped=True)
            thesis.append(f"**{text}**" if value is not None and c in r.get("thesis_bold", []) else text)
        lines.append(row([r["label"], *ours, "-" if p is None else f"{p:.3f}", *thesis, r["status"]]))
    return lines


def cumulative_table(doc: dict[str, Any]) -> list[str]:
    """Figure 4.2's metric (``doc``: a ``figure_4_2.json``): per row the episodes every run has, each
    column's summed reward over them (mean +- std, runs) and Welch's p of options against each
    other column. Markdown lines, title row first."""
    columns = _columns(doc)
    others = [c for c in columns if c != "options"]
    lines = table_header(["Task", "episodes", *(COLUMN_TITLES.get(c, c) for c in columns),
                          *(f"p options vs {COLUMN_TITLES.get(c, c)}" for c in others)])
    for r in doc["rows"]:
        cum = r.get("cumulative_reward") or {"episodes": 0, "columns": {}, "p_values": {}}
        means = []
        for c in columns:
            stat = cum["columns"].get(c)
            means.append("-" if not stat or stat["mean"] is None else
                         f"{plus_minus(stat['mean'], stat['std'], digits=0, grouped=True)} ({len(stat['runs'])})")
        ps = [cum["p_values"].get(f"options_vs_{c}") for c in others]
        lines.append(row([r["label"], f"{cum['episodes']:,}", *means, *("-" if p is None else f"{p:.3f}" for p in ps)]))
    return lines


def _steps(stat: dict[str, Any], bold: bool) -> str:
    if not stat["n"]:
        return "-"
    if stat["mean"] is None:
        return f"never (0 of {stat['n']})"
    text = plus_minus(stat["mean"], stat["std"], digits=0, grouped=True)
    text = f"**{text}**" if bold else text
    return f"{text} ({stat['n'] - stat['never']} of {stat['n']})"


def document(config: TableConfig, stats: TableStats, command: str, out: Path) -> Report:
    """``table_4_1.json`` (``figure_4_2.json`` in a grid world), its plot and the console lines."""
    borrowed, baselines_from = borrowed_baselines(config)
    shown = tuple(m for m in BASELINE_METHODS if METHOD_NAMES[m] in baselines_from)
    summary = summarise(dataclasses.replace(config, methods=config.methods + shown), stats.rows + borrowed,
                        stats.sources, stats.partitions)
    if baselines_from:
        summary["baselines_from"] = baselines_from
    predictions = load_predictions(Path(out))
    if predictions is not None:
        summary["predictions"] = grade(predictions, stats.rows + borrowed)
    experiment = ("thesis Figure 4.2: cumulative reward of options, the goal option, DQN and shared weights"
                  if config.is_grid else "thesis Table 4.1: options transfer vs DQN vs DQN with shared weights")
    doc = {"experiment": experiment, "config": config.to_dict(), "command": command, **summary,
           "run": run_info(stats.wall_s, Path(out) / LEDGER_FILE, total_runs=stats.total_jobs, new_runs=stats.new,
                           skipped_runs=stats.skipped, run_wall_s_sum=sum(float(r["wall_s"]) for r in stats.rows))}
    if config.is_grid:
        return doc, lambda path: plot_cumulative_reward(path, config, stats.rows), text_lines(doc)
    return doc, lambda path: plot_table(path, config, summary), text_lines(doc)


def _describe(run: dict[str, Any]) -> str:
    return f"{run['row'] or run['target']} t{run['seed']} {run['method']}: {run.get('steps_to_threshold', run.get('skipped'))}"


EXPERIMENT = Experiment(
    name=EXPERIMENT_NAME, config=TableConfig,
    presets=PRESETS,
    run=lambda config, out, on_record: run_table(config, out, on_result=on_record),
    total=lambda config: len(config.trials()), finished=finished_trials, report=document,
    description="Thesis Table 4.1: options transfer against DQN from scratch and DQN with shared weights.",
    out_default="runs/table_4_1", output_name=lambda config: "figure_4_2" if config.is_grid else "table_4_1",
    unit="runs", describe=_describe,
    plan=planner(jobs, ledger), markdown=markdown,
    legacy_flags={"--trials": "--seeds", "--source-steps": "--collect-steps",
                  "--source-transitions": "--num-transitions",
                  "--source-exploration-steps": "--collect-exploration-steps"})
"""The Table 4.1 / Figure 4.2 driver (``python -m scripts.transfer_table``, ``scripts.campaign table_4_1``)."""
