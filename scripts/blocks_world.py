"""Blocks world (thesis 4.2, Figure 4.3): OPI with a decision tree, mean reward per time step.

    python scripts/blocks_world.py --runs 100 --steps 15000 --seed 0 --out results/blocks_world
    python scripts/blocks_world.py --tiny          # finishes in seconds

Run i solves task ``i % 12`` with its own seed. Writes ``<out>.json`` (curve, config, per-task
optimal reward per step) and ``<out>.png``, both atomically.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.atomic import atomic_path, atomic_write_bytes as atomic_write  # noqa: E402
from envs.blocks_world import NUM_TASKS, blocks_world_mdp  # noqa: E402
from experiments.blocks_world import TrialConfig, run_trial  # noqa: E402


def _one(args: tuple[int, TrialConfig, int]) -> tuple[np.ndarray, list[int], float]:
    task, config, seed = args
    r = run_trial(task, config, seed)
    return r.rewards, r.num_sa_blocks, r.optimal_reward_per_step


def run_experiment(runs: int, config: TrialConfig, seed: int, workers: int, bin_size: int,
                   progress: bool = True) -> dict[str, Any]:
    seeds = [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(runs)]
    jobs = [(i % NUM_TASKS, config, seeds[i]) for i in range(runs)]
    start = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            results = list(tqdm(pool.map(_one, jobs), total=runs, disable=not progress, desc="runs"))
    else:
        results = [_one(j) for j in tqdm(jobs, disable=not progress, desc="runs")]
    rewards = np.stack([r[0] for r in results])  # (runs, steps)
    nbins = max(1, config.steps // bin_size)
    usable = nbins * bin_size if config.steps >= bin_size else config.steps
    per_bin = rewards[:, :usable].reshape(runs, nbins, -1).mean(axis=2)  # (runs, bins)
    tasks = [j[0] for j in jobs]
    optimal = [r[2] for r in results]
    return {
        "config": {**config.__dict__, "runs": runs, "seed": seed, "bin_size": bin_size},
        "time_steps": ((np.arange(nbins) + 0.5) * (usable / nbins)).tolist(),
        "mean_reward_per_step": per_bin.mean(axis=0).tolist(),
        "std_reward_per_step": per_bin.std(axis=0).tolist(),
        "final_mean_reward_per_step": float(per_bin[:, -1].mean()),
        "optimal_reward_per_step": float(np.mean(optimal)),
        "optimal_reward_per_step_by_task": {
            str(t): blocks_world_mdp(t).optimal_reward_per_step(config.failure_prob)
            for t in sorted(set(tasks))
        },
        "num_sa_blocks_at_rebuilds": [r[1] for r in results],
        "tasks": tasks,
        "wall_time_s": time.perf_counter() - start,
    }


def plot(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(summary["time_steps"])
    y = np.asarray(summary["mean_reward_per_step"])
    sd = np.asarray(summary["std_reward_per_step"])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, y, label="OPI + decision tree")
    ax.fill_between(x, y - sd, y + sd, alpha=0.2)
    ax.axhline(summary["optimal_reward_per_step"], color="k", ls="--", label="optimal policy")
    ax.set_xlabel("time step")
    ax.set_ylabel("mean reward per time step")
    ax.set_title(f"Blocks world, {summary['config']['runs']} runs")
    ax.legend(loc="lower right")
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--steps", type=int, default=15_000)
    p.add_argument("--rebuild-every", type=int, default=3_000)
    p.add_argument("--epsilon", type=float, default=0.1)
    p.add_argument("--failure-prob", type=float, default=0.0)
    p.add_argument("--max-blocks", type=int, default=100)
    p.add_argument("--bin", type=int, default=250, help="time steps per point of the curve")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("results/blocks_world"))
    p.add_argument("--tiny", action="store_true", help="2 runs x 600 steps: a smoke test")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.tiny:
        args.runs, args.steps, args.rebuild_every, args.bin = 2, 600, 200, 50
    if args.runs < 1 or args.bin < 1:
        p.error(f"--runs and --bin must be >= 1, got {args.runs}, {args.bin}")
    try:
        config = TrialConfig(args.steps, args.rebuild_every, args.epsilon, max_blocks=args.max_blocks,
                             failure_prob=args.failure_prob)
    except ValueError as exc:
        p.error(str(exc))
    summary = run_experiment(args.runs, config, args.seed, args.workers, args.bin, not args.no_progress)
    out = args.out
    atomic_write(out.with_suffix(".json"), json.dumps(summary, indent=1).encode())
    plot(summary, out.with_suffix(".png"))
    print(
        f"final mean reward/step {summary['final_mean_reward_per_step']:.2f} "
        f"(optimal {summary['optimal_reward_per_step']:.2f}); wrote {out.with_suffix('.json')} "
        f"and {out.with_suffix('.png')}"
    )
    return summary


if __name__ == "__main__":
    main()
