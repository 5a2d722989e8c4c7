"""Thesis Table 4.1: options transfer against DQN from scratch and DQN with shared weights.

    python -m scripts.transfer_table --out runs/table_4_1                  # reported scale, 2 workers
    python -m scripts.transfer_table --rows stack2-stack3 --trials 5 ...   # a subset of the rows
    python -m scripts.transfer_table --tiny --out /tmp/t                    # seconds (tests)
    python -m scripts.transfer_table --full --out runs/table_full           # thesis scale
    python -m scripts.reproduce table-4-1                                   # the reported run, published
    python -m scripts.reproduce figure-4-2                                  # Figure 4.2 in the 4 x 4 grid world

Per row (source task -> target task) and trial, the three agents train on the target task and
report the env steps until the goal is reached in at least 80% of a 50-episode window (null:
never). Each source task's dataset and DQN weights are collected once (seed ``--seed``) and
shared by all trials and rows; each (source, trial) partition is made once and shared by the
rows with that source. Reported default scale (see ``TableConfig``): 112 px on the 0.448 m
table, 5 trials, 10,000-step source DQNs with half of the episodes scripted, all 10,000
transitions kept, 300 DRN steps per OPI iteration, T_a = 200, T_c = 0.9, 10,000 target steps per
method. ``--full``: 10 trials, 40k source steps keeping 20k transitions, no scripted episodes,
1500 DRN steps, 20k target steps. ``--grid-size 4`` runs the same in the 4 x 4 grid world (the
CNN classifier, the grid DQN preset) and plots Figure 4.2's cumulative reward per episode;
``--methods ...,goal_option`` adds its fourth agent (only the option that reaches the source goal).

Writes ``OUT/trials.jsonl`` (one line per finished run; a rerun continues), ``OUT/sources/``,
``OUT/table_4_1.json`` and ``OUT/table_4_1.png`` (learning curves per row), and with
``--publish NAME`` the same as ``benchmarks/results/NAME.json`` / ``.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from experiments.jobs import read_results
from experiments.results import write_json
from experiments.transfer_table import (
    ROWS,
    TRIALS_FILE,
    TableConfig,
    TableStats,
    finished_trials,
    plot_cumulative_reward,
    plot_table,
    run_table,
    summarise,
)
from scripts._cli import add_campaign_options, campaign_config, cli_errors, output_stems, progress_bar

OVERRIDES = {  # flag dest -> TableConfig field
    "rows": "rows", "trials": "trials", "resolution": "resolution", "source_steps": "source_steps",
    "source_transitions": "source_transitions", "scripted_fraction": "source_scripted_fraction",
    "train_steps": "train_steps", "size_threshold": "size_threshold",
    "confidence_threshold": "confidence_threshold", "target_steps": "target_steps", "methods": "methods",
    "grid_size": "grid_size",
}


def _names(s: str) -> tuple[str, ...]:
    return tuple(v for v in s.replace(",", " ").split() if v)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scripts.transfer_table", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rows", type=_names, default=None, help=f"comma-separated rows (default all: {', '.join(ROWS)})")
    p.add_argument("--trials", type=int, default=None, help="trials per row (default 5; --full 10)")
    p.add_argument("--seed", type=int, default=0, help="first trial seed and the sources' seed (default 0)")
    p.add_argument("--resolution", type=int, default=None, help="height-map side (default 112)")
    p.add_argument("--grid-size", type=int, default=None,
                   help="run in the C x C grid world instead (Figure 4.2: 4); the output is figure_4_2.*")
    p.add_argument("--source-steps", type=int, default=None, help="source DQN env steps (default 10000)")
    p.add_argument("--source-transitions", type=int, default=None, help="newest source transitions kept (default 10000)")
    p.add_argument("--scripted-fraction", type=float, default=None,
                   help="fraction of scripted source episodes (default 0.5; --full 0)")
    p.add_argument("--train-steps", type=int, default=None, help="DRN steps per OPI iteration (default 300)")
    p.add_argument("--size-threshold", type=int, default=None, help="OPI T_a (default 200)")
    p.add_argument("--confidence-threshold", type=float, default=None, help="OPI T_c (default 0.9)")
    p.add_argument("--target-steps", type=int, default=None, help="target-task env steps per method (default 10000)")
    p.add_argument("--methods", type=_names, default=None,
                   help="subset of options,dqn,dqn_shared_weights,goal_option (default: the first three)")
    add_campaign_options(p, "runs/table_4_1", "seconds: one row, one trial (tests)")
    return p


def config_from_args(args: argparse.Namespace) -> TableConfig:
    return campaign_config(TableConfig, args, OVERRIDES)


def write_outputs(out: Path, config: TableConfig, stats: TableStats, command: str = "",
                  stems: list[Path] | None = None) -> dict[str, Any]:
    summary = summarise(config, stats.rows, stats.sources, stats.partitions)
    experiment = ("thesis Figure 4.2: cumulative reward of options, the goal option, DQN and shared weights"
                  if config.is_grid else "thesis Table 4.1: options transfer vs DQN vs DQN with shared weights")
    doc = {"experiment": experiment,
           "config": config.to_dict(), "command": command, **summary,
           "run": {"wall_s": stats.wall_s, "total_runs": stats.total_jobs, "new_runs": stats.new_jobs,
                   "skipped_runs": stats.skipped_jobs, "run_wall_s_sum": sum(float(r["wall_s"]) for r in stats.rows),
                   "results_file": str(out / TRIALS_FILE), "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}}
    for target in stems or [out / output_name(config)]:
        write_json(target.with_suffix(".json"), doc)
        if config.is_grid:
            plot_cumulative_reward(target.with_suffix(".png"), config, stats.rows)
        else:
            plot_table(target.with_suffix(".png"), config, summary)
    return doc


def output_name(config: TableConfig) -> str:
    """``figure_4_2`` for a grid-world run, ``table_4_1`` otherwise."""
    return "figure_4_2" if config.is_grid else "table_4_1"


def _fmt(stat: dict[str, Any]) -> str:
    if stat["mean"] is None:
        return f"never ({stat['never']}/{stat['n']})" if stat["n"] else "-"
    std = "" if stat["std"] is None else f" +- {stat['std']:.0f}"
    never = f", {stat['never']} never" if stat["never"] else ""
    return f"{stat['mean']:.0f}{std} (n={stat['n']}{never})"


def main(argv: list[str] | None = None) -> TableStats:
    args = build_parser().parse_args(argv)
    with cli_errors():
        config = config_from_args(args)
        total = len(config.jobs())
        already = len(finished_trials(config, read_results(args.out / TRIALS_FILE)))
        with progress_bar(total, "runs", not args.no_progress) as bar:
            bar.update(already)

            def on_result(row: dict[str, Any]) -> None:
                bar.update(1)
                bar.set_postfix_str(f"{row['row']} t{row['seed']} {row['method']}: {row.get('steps_to_threshold', row.get('skipped'))}")
            stats = run_table(config, args.out, on_result=on_result)
        command = "python -m scripts.transfer_table " + " ".join(sys.argv[1:] if argv is None else argv)
        doc = write_outputs(args.out, config, stats, command, output_stems(args.out / output_name(config), args))
        for r in doc["rows"]:
            cols = ", ".join(f"{c}: {_fmt(s)}" for c, s in r["stats"].items())
            ps = ", ".join(f"{k} p={v:.3f}" for k, v in r["p_values"].items() if v is not None)
            print(f"{r['label']}: {cols}{'; ' + ps if ps else ''} [{r['status']}]")
        name = output_name(config)
        print(f"{stats.new_jobs} new runs, {stats.skipped_jobs} resumed, {stats.wall_s:.0f} s; "
              f"wrote {args.out / (name + '.json')} and {args.out / (name + '.png')}")
        return stats


if __name__ == "__main__":
    main()
    sys.exit(0)
