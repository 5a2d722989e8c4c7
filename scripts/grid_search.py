"""Grid search over OPI's block size threshold T_a and confidence threshold T_c (thesis Figure 4.5).

    python -m scripts.grid_search --out runs/grid_search                 # reported scale, 2 workers
    python -m scripts.grid_search --tiny --out /tmp/g                     # seconds (tests)
    python -m scripts.grid_search --full --out runs/grid_full             # thesis scale (a GPU cluster's job)
    python -m scripts.grid_search --ray-address auto --workers 0 ...      # on a Ray cluster
    python -m scripts.reproduce figure-4-5                                # the reported run, published

For every task (default stack, component, stairs: ``pucks/Stack-v0``, ``pucks/Component-v0``,
``pucks/Stairs-v0`` with 3 pucks) and seed, experience is collected once (Algorithm 2: the FC-DQN
with the thesis preset trained on the task, a declared share of its episodes played by the
scripted solver; its newest transitions form the dataset); g's first fit (on the reward
partition, which no threshold affects) and the floor / ceiling (a random policy and the scripted
solver on the cells' evaluation episodes) run once per dataset; then for every ``(T_a, T_c)`` of
the grid OPI partitions the dataset and the quotient-MDP policy is evaluated (mean reward per
episode, the goal gives 10).

Reported default scale (see ``SweepConfig``): 56 px height maps (the 0.448 m table at 8 mm a
pixel), 5 seeds, 10,000 DQN steps per (task, seed), all 10,000 transitions kept, half of the
episodes scripted, the DRN on the thesis schedule with 300 steps per OPI iteration (thesis 1500),
at most 10 blocks and 20 iterations, 50 evaluation episodes, T_a in {10, 50} x T_c in {0, 0.9}.
``--full`` is the thesis scale: 112 px, 20 seeds, 800k DQN steps, the newest 20k transitions, no
scripted episodes, 1500 DRN steps, T_a in {10, 50, 100, 200} x T_c in {0, 0.5, 0.9}. Every flag
overrides either.

Writes ``OUT/cells.jsonl`` (one line per finished (task, seed, T_a, T_c); a rerun with the same
``OUT`` skips them), ``OUT/references.jsonl``, ``OUT/datasets/`` (experience, collection
summaries, g's reward fits), ``OUT/grid_search.json`` (config, scale, per-cell mean / std over
seeds and raw values, references, wall time) and ``OUT/grid_search.png`` (one panel per task:
reward vs T_a, one line per T_c, std error bars, the references as grey lines), the last two
atomically; ``--publish NAME`` also writes them as ``benchmarks/results/NAME.json`` / ``.png``.
Same seed, same result (torch runs single-threaded per job unless ``--threads``).

Ray: ``--ray-address ADDR`` needs ``pip install -e '.[sweeps]'`` here and the project importable
on every node (same checkout / image); datasets travel through Ray's object store, and only this
driver writes ``OUT``. Without ray installed the command stops with an error saying so.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path
from typing import Any

from experiments.results import write_json
from experiments.sweep import (
    RESULTS_FILE,
    SweepConfig,
    SweepStats,
    finished_cells,
    plot_grid,
    read_results,
    run_sweep,
    summarise,
)
from scripts._cli import add_campaign_options, campaign_config, cli_errors, output_stems, progress_bar


def _floats(s: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in s.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers, got {s!r}") from None


def _ints(s: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in s.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers, got {s!r}") from None


def _names(s: str) -> tuple[str, ...]:
    return tuple(v for v in s.replace(",", " ").split() if v)


OVERRIDES = {  # flag dest -> SweepConfig field
    "tasks": "tasks", "size_thresholds": "size_thresholds", "confidence_thresholds": "confidence_thresholds",
    "seeds": "seeds", "num_pucks": "num_pucks", "resolution": "resolution", "steps": "collect_steps",
    "transitions": "num_transitions", "min_block_areas": "min_block_areas",
    "scripted_fraction": "scripted_fraction", "train_steps": "train_steps", "max_blocks": "max_blocks",
    "max_iterations": "max_iterations", "episodes": "eval_episodes",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scripts.grid_search", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", type=_names, default=None,
                   help="comma-separated tasks (default stack,component,stairs)")
    p.add_argument("--size-thresholds", type=_ints, default=None, help="T_a values, e.g. 5,20")
    p.add_argument("--confidence-thresholds", type=_floats, default=None, help="T_c values, e.g. 0,0.9")
    p.add_argument("--min-block-areas", type=_ints, default=None,
                   help="projections: 1 is the thesis's, n > 1 ignores blocks a state predicts on fewer "
                        "than n actions (robust), e.g. 1,8 (default 1)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per cell (default 5; --full 20)")
    p.add_argument("--seed", type=int, default=0, help="base seed: seeds are SEED, SEED+1, ... (default 0)")
    p.add_argument("--num-pucks", type=int, default=None, help="pucks (default: the task's, 3)")
    p.add_argument("--resolution", type=int, default=None, help="height-map side (default 56; --full 112)")
    p.add_argument("--steps", type=int, default=None, help="DQN steps of experience per (task, seed) (default 10000)")
    p.add_argument("--transitions", type=int, default=None, help="newest transitions kept (default 10000)")
    p.add_argument("--scripted-fraction", type=float, default=None,
                   help="fraction of scripted episodes in the experience (default 0.5)")
    p.add_argument("--train-steps", type=int, default=None, help="DRN steps per OPI iteration (default 300)")
    p.add_argument("--max-blocks", type=int, default=None, help="OPI block limit (default 10)")
    p.add_argument("--max-iterations", type=int, default=None, help="OPI iteration limit (default 20)")
    p.add_argument("--episodes", type=int, default=None, help="evaluation episodes per cell (default 50)")
    add_campaign_options(p, "runs/grid_search", "seconds: 1 task, 1 seed, 2 x 1 grid (tests)")
    return p


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    """The sweep of the command line: --tiny / --full / reduced defaults, then every given flag."""
    return campaign_config(SweepConfig, args, OVERRIDES)


def write_outputs(out: Path, config: SweepConfig, stats: SweepStats, command: str = "",
                  stems: list[Path] | None = None) -> dict[str, Any]:
    """grid_search.json and grid_search.png from all finished cells, at each of ``stems``
    (default ``out/grid_search``)."""
    summary = summarise(config, stats.rows, stats.references, stats.collect_summaries)
    doc = {"experiment": "thesis Figure 4.5: OPI grid search over T_a x T_c", "config": config.to_dict(),
           "command": command,
           **summary,
           "run": {"wall_s": stats.wall_s, "total_cells": stats.total_cells, "new_cells": stats.new_cells,
                   "skipped_cells": stats.skipped_cells, "collections": stats.collections,
                   "cell_wall_s_sum": sum(float(r["wall_s"]) for r in stats.rows),
                   "results_file": str(out / RESULTS_FILE), "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
                   "machine": {"python": platform.python_version(), "platform": platform.platform()}}}
    for target in stems or [out / "grid_search"]:
        write_json(target.with_suffix(".json"), doc)
        plot_grid(target.with_suffix(".png"), config, summary)
    return doc


def main(argv: list[str] | None = None) -> SweepStats:
    """Run the sweep; returns what it did (``new_cells`` 0 when everything was already finished)."""
    args = build_parser().parse_args(argv)
    with cli_errors():
        config = config_from_args(args)
        total = len(config.cells())
        already = len(finished_cells(config, read_results(args.out / RESULTS_FILE)))
        with progress_bar(total, "cells", not args.no_progress) as bar:
            bar.update(already)
            def on_cell(row: dict[str, Any]) -> None:
                bar.update(1)
                bar.set_postfix_str(f"{row['env_id'].split('/')[-1]} s{row['seed']} T_a={row['size_threshold']} "
                                    f"T_c={row['confidence_threshold']:g}: {row['mean_reward']:.1f}")
            stats = run_sweep(config, args.out, on_cell=on_cell)
        command = "python -m scripts.grid_search " + " ".join(sys.argv[1:] if argv is None else argv)
        doc = write_outputs(args.out, config, stats, command, output_stems(args.out / "grid_search", args))
        for t, entry in doc["tasks"].items():
            cells = ", ".join(f"T_a={c['size_threshold']} T_c={c['confidence_threshold']:g}"
                              f"{'' if c['min_block_area'] == 1 else ' area>=' + str(c['min_block_area'])}: "
                              f"{c['mean_reward']:.2f}+-{c['std_reward']:.2f}" for c in entry["cells"] if c["n"])
            refs = entry["references"]
            floor_ceiling = "" if refs["random"]["mean_reward"] is None else (
                f" (random {refs['random']['mean_reward']:.2f}, scripted {refs['scripted']['mean_reward']:.2f})")
            print(f"{t}: {cells}{floor_ceiling}")
        print(f"{stats.new_cells} new cells, {stats.skipped_cells} resumed, {stats.wall_s:.0f} s; "
              f"wrote {args.out / 'grid_search.json'} and {args.out / 'grid_search.png'}")
        return stats


if __name__ == "__main__":
    main()
    sys.exit(0)
