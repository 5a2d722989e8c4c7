"""Options against a DQN from scratch at a small scale (issue 18: "a test on a small scale shows
options beating DQN"), in the grid pucks world with an exact source abstraction.

The options come from the exact quotient of 2-puck stacking (abstract states: hand empty, holding,
goal) acting through an oracle g that labels every cell by the world's rules (pick a puck, place on
a puck, place on the table, nothing), so what is measured is the options agent itself, not OPI or
g. Target: stacking ``--pucks`` pucks in a ``--grid`` x ``--grid`` grid. Both agents use
``TransferConfig.thesis(grid=True)`` (the original grid DQN rule) with epsilon over half the run;
every run goes the whole budget. Prints one line per (seed, method): goal episodes, the last 50
episodes' goal rate and the first 80% window.

Run: ``.venv/bin/python -m benchmarks.options_vs_dqn --grid 4 --pucks 3 --steps 1500 --seeds 1``
(about 5 minutes a run on one core of a CPU without bf16 units).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from abstraction.classifiers.base import StateActionClassifier
from abstraction.classifiers.training import unpack_states
from abstraction.quotient import QuotientMDP

PICK, PLACE_ON_PUCK, NOTHING, PLACE_ON_TABLE = range(4)
"""The state-action blocks of 2-puck stacking."""
EMPTY, HOLDING, GOAL = range(3)
"""Its abstract states."""


class GridOracle(StateActionClassifier):
    """g's exact blocks of stacking in a C x C grid, read off the height map."""

    def __init__(self, grid: int) -> None:
        super().__init__(grid * grid)
        self.grid = grid
        self.num_classes = 4

    def _fit(self, states: Any, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int) -> None:
        raise NotImplementedError("the oracle is exact; it is never trained")

    def _predict_proba(self, states: Any) -> np.ndarray:
        h, hold = unpack_states(states)
        n, r = h.shape[0], h.shape[1]
        cell = r // self.grid
        occupied = h.reshape(n, self.grid, cell, self.grid, cell).max(axis=(2, 4)).reshape(n, -1) > 0.005
        block = np.where(hold[:, None] == 1, np.where(occupied, PLACE_ON_PUCK, PLACE_ON_TABLE),
                         np.where(occupied, PICK, NOTHING))
        return np.eye(4, dtype=np.float32)[block]


def stacking_quotient() -> QuotientMDP:
    """The exact quotient MDP of 2-puck stacking."""
    membership = np.zeros((3, 4), dtype=bool)
    membership[EMPTY, [PICK, NOTHING]] = True
    membership[HOLDING, [PLACE_ON_PUCK, PLACE_ON_TABLE]] = True
    return QuotientMDP(membership, np.array([False, False, True]), block_next=np.array([HOLDING, GOAL, EMPTY, EMPTY]),
                       block_reward=np.array([0.0, 10.0, 0.0, 0.0]))


def run(method: str, grid: int, pucks: int, steps: int, seed: int) -> dict[str, Any]:
    """One run of ``method`` ("options" or "dqn"); its goal counts and metric."""
    import gymnasium as gym
    import torch

    import envs  # noqa: F401  (registers the gymnasium ids)
    from agents.dqn import DQNAgent
    from agents.transfer import TransferConfig, make_options, steps_to_threshold, train_plain, train_with_options

    torch.set_num_threads(1)
    env = gym.make("pucks/GridStack-v0", grid_size=grid, num_pucks=pucks)
    config = TransferConfig.thesis(True, steps, exploration_steps=max(1, steps // 2), beta_anneal_steps=steps,
                                   stop_at_threshold=False)
    agent = DQNAgent.for_env(env, config.dqn, seed=seed)
    t0 = time.perf_counter()
    if method == "options":
        curve, _ = train_with_options(env, agent, make_options(stacking_quotient()), GridOracle(grid), config,
                                      seed=seed)
    else:
        curve = train_plain(env, agent, config, seed=seed)
    env.close()
    s = np.asarray(curve.successes, dtype=bool)
    return {"method": method, "seed": seed, "goals": int(s.sum()), "episodes": int(len(s)),
            "last50": float(s[-50:].mean()) if len(s) else 0.0,
            "first_80": steps_to_threshold(curve, config.window, config.threshold),
            "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", type=int, default=4, help="C of the C x C grid (default 4)")
    p.add_argument("--pucks", type=int, default=3, help="pucks to stack in the target (default 3)")
    p.add_argument("--steps", type=int, default=1500, help="env steps per run (default 1500)")
    p.add_argument("--seeds", type=int, default=1, help="runs per method (default 1)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    a = p.parse_args(argv)
    if a.grid < 2 or a.pucks < 2 or a.steps < 1 or a.seeds < 1:
        p.error(f"need grid >= 2, pucks >= 2, steps >= 1, seeds >= 1; got grid={a.grid}, pucks={a.pucks}, "
                f"steps={a.steps}, seeds={a.seeds}")
    out = []
    for seed in range(a.seed, a.seed + a.seeds):
        for method in ("options", "dqn"):
            r = run(method, a.grid, a.pucks, a.steps, seed)
            out.append(r)
            print(f"{method:8s} seed {seed}: {r['goals']} goals in {r['episodes']} episodes, last 50 "
                  f"{r['last50']:.0%}, first 80% at {r['first_80']}, {r['wall_s']:.0f} s", flush=True)
    return out


if __name__ == "__main__":
    main()
