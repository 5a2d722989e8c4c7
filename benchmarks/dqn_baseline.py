"""Why the FC-DQN from scratch misses the thesis's 3-puck stack (Table 4.1: 80% after 5335 +- 1540
steps): one variant per candidate cause, 3 seeds each.

Every run trains ``DQNConfig.thesis_pixel()`` from scratch on the continuous 3-puck stack with the
original's transfer schedule (epsilon 1 -> 0.1 over the first 10,000 env steps) and stops at its
first 50-episode window of at least 80% goals (the metric is the env step of that window) or at
the step budget. Variants (each the base with one thing changed, and ``original`` with all):

* ``ours``: the base; 112 px on the 0.448 m table, beta 0.4 -> 1 over the run, bf16 where the
  CPU has bf16 matrix units, a stacked puck's centre 2 mm inside every rim below;
* ``beta_400k``: beta annealed over 400k steps as the original's ``--max-time-steps 400000``
  (so near 0.4 throughout);
* ``fp32``: every forward pass in fp32;
* ``margin_0``: the original's plain radius test for stacking (no 2 mm margin);
* ``world_84``: the original README's ``dqn_fc 3 112 3`` world: 84 px on a 0.336 m table, the same
  4 mm pixels and pucks, 1.8x denser;
* ``original``: all four together;
* ``beta_400k_replay_20k``: the original's beta and its solve script's 20,000-transition replay
  (ours holds 10,000, so a 20k-step run has dropped its first goals by the end).

The base precision is ``auto``: bf16 on a CPU with bf16 matrix units, else fp32; each record keeps
the precision that ran, so a variant run on a CPU without them differs from ``ours`` in precision
too and compares with ``fp32`` instead.

Records are appended per run to ``OUT/runs.jsonl`` as they finish (an interrupted campaign
continues where it stopped; jobs run seed-major so every variant gets its first seed early), then
summarised into ``benchmarks/results/dqn_baseline.json`` and ``dqn_baseline.png``.

Run: .venv/bin/python -m benchmarks.dqn_baseline [--workers 1] [--seeds 3] [--budget 20000] [--quick]
     [--report-only]  (a resumed campaign's summary of what has finished so far)
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.dqn_learning import (WINDOW, campaign_parser, curve, first_window_at, read_runs, run_pool,
                                     style_success_axes)
from experiments.report.stats import sample_std

EXPLORATION_STEPS = 10_000
"""The original transfer runs' epsilon schedule: ``--exploration-fraction 0.025`` of 400k steps."""

VARIANTS: dict[str, dict[str, Any]] = {
    "ours": {},
    "beta_400k": {"beta_anneal_steps": 400_000},
    "fp32": {"precision": "fp32"},
    "margin_0": {"stability_margin": 0.0},
    "world_84": {"resolution": 84, "workspace_size": 0.336},
    "original": {"beta_anneal_steps": 400_000, "precision": "fp32", "stability_margin": 0.0,
                 "resolution": 84, "workspace_size": 0.336},
    "beta_400k_replay_20k": {"beta_anneal_steps": 400_000, "replay_capacity": 20_000},
}
"""Variant -> what it changes from the base (DQN config fields, or env keywords)."""

ENV_KEYS = ("resolution", "workspace_size", "stability_margin")


def run_one(variant: str, seed: int, budget: int, exploration_steps: int) -> dict[str, Any]:
    """One run from scratch; returns its per-episode record."""
    import gymnasium as gym
    import torch

    import envs  # noqa: F401  (registers the gymnasium ids)
    from agents.dqn import DQNConfig, train_dqn

    torch.set_num_threads(1)
    change = VARIANTS[variant]
    env_kwargs: dict[str, Any] = {"num_pucks": 3, "resolution": 112}
    env_kwargs.update({k: v for k, v in change.items() if k in ENV_KEYS and k != "stability_margin"})
    if "stability_margin" in change:
        env_kwargs["executor_options"] = {"stability_margin": change["stability_margin"]}
    env = gym.make("pucks/Stack-v0", **env_kwargs)
    overrides = {"exploration_steps": exploration_steps, "beta_anneal_steps": budget, "device": "cpu"}
    overrides.update({k: v for k, v in change.items() if k not in ENV_KEYS})
    config = DQNConfig.thesis_pixel(**overrides)
    successes: list[bool] = []

    def reached_80(stats: Any) -> bool:
        successes.append(stats.success)
        return len(successes) >= WINDOW and float(np.mean(successes[-WINDOW:])) >= 0.8 - 1e-12

    t = time.perf_counter()
    result = train_dqn(env, config, seed=seed, steps=budget, callback=reached_80)
    wall = time.perf_counter() - t
    history = result.agent.history
    return {"variant": variant, "seed": seed, "budget": budget, "exploration_steps": exploration_steps,
            "change": change, "successes": [bool(s) for s in history.successes],
            "end_steps": history.end_steps, "first_80": first_window_at(history.successes, history.end_steps),
            "env_steps": result.env_steps, "goals": int(sum(history.successes)),
            "episodes": len(history.successes), "wall_s": wall, "precision": result.agent.precision}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for variant in VARIANTS:
        sel = sorted((r for r in runs if r["variant"] == variant), key=lambda r: r["seed"])
        if not sel:
            continue
        reached = [r["first_80"] for r in sel if r["first_80"] is not None]
        out[variant] = {
            "change": VARIANTS[variant], "seeds": [r["seed"] for r in sel], "budget": sel[0]["budget"],
            "first_80": [r["first_80"] for r in sel], "reached": f"{len(reached)}/{len(sel)}",
            "first_80_mean": float(np.mean(reached)) if reached else None,
            "first_80_std": sample_std(reached),
            "goals": [r["goals"] for r in sel], "episodes": [r["episodes"] for r in sel],
            "wall_s": [round(r["wall_s"], 1) for r in sel], "precision": [r["precision"] for r in sel],
        }
    return out


def plot(runs: list[dict[str, Any]], path: Path, budget: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    fig, ax = plt.subplots(figsize=(7, 4))
    grid = np.linspace(0, budget, 200)
    for variant in VARIANTS:
        sel = [r for r in runs if r["variant"] == variant]
        if not sel:
            continue
        curves = np.array([curve(r, grid) for r in sel])
        with warnings.catch_warnings():  # steps before every seed's first 50 episodes are NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            best = np.nanmax(curves, axis=0)
        line = ax.plot(grid, best, label=f"{variant} ({len(sel)} seeds, best seed)")[0]
        for c in curves:
            ax.plot(grid, c, alpha=0.15, color=line.get_color())
    ax.axvline(5335, color="black", lw=0.8, ls=":", label="thesis DQN: 80% at 5335 steps")
    ax.set_title("3-puck stack, DQN from scratch")
    style_success_axes(ax)
    save_figure(fig, path)


def main() -> None:
    parser = campaign_parser(__doc__, "benchmarks/results/dqn_baseline", 1)
    parser.add_argument("--budget", type=int, default=20_000, help="env steps per run at most (default 20000)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variants")
    parser.add_argument("--quick", action="store_true", help="200-step runs, 1 seed, no summary (a smoke run)")
    parser.add_argument("--report-only", action="store_true", help="summarise the finished runs, run nothing")
    args = parser.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    budget, exploration = (200, 100) if args.quick else (args.budget, EXPLORATION_STEPS)
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / ("quick.jsonl" if args.quick else "runs.jsonl")
    done = {(r["variant"], r["seed"], r["budget"]) for r in read_runs(log)}
    seeds = range(args.seed, args.seed + (1 if args.quick else args.seeds))
    jobs = [] if args.report_only else [(v, s, budget, exploration) for s in seeds for v in variants
                                        if (v, s, budget) not in done]
    print(f"{len(jobs)} runs to do ({len(done)} already in {log})", flush=True)
    from experiments.results import write_json

    run_pool(run_one, jobs, log, args.workers,
             lambda row: f"{row['variant']:<10} seed {row['seed']}: {row['goals']} goals in {row['episodes']} "
                         f"episodes, first 80% at {row['first_80']}, {row['wall_s']:.0f} s")
    if not args.quick:
        runs = [r for r in read_runs(log) if r["budget"] == budget]
        write_json(args.results / "dqn_baseline.json", {
            "what": "FC-DQN from scratch on the 3-puck stack: env steps to the first 50-episode window "
                    "of >= 80% goals (epsilon-greedy training episodes), one variant per candidate cause",
            "base": "DQNConfig.thesis_pixel(), 3 pucks, 112 px on the 0.448 m table, epsilon 1 -> 0.1 over "
                    f"{EXPLORATION_STEPS} steps, beta 0.4 -> 1 over the budget, 2 mm stacking margin",
            "thesis": {"first_80_mean": 5335, "first_80_std": 1540, "trials": 10},
            "window": WINDOW, "summary": summarise(runs)})
        plot(runs, args.results / "dqn_baseline.png", budget)


if __name__ == "__main__":
    main()
