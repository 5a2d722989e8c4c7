"""How confident a fitted g is on the rewarded block, state by state: what a T_c can keep.

OPI's first fit of g learns the reward partition (block 1: the pairs that reached the goal).
Under our T_c rule a state's block set holds only the blocks some action predicts with
probability >= T_c, so a block g never predicts that confidently is invisible to projection and
to the quotient policy. This probe reads a Figure 4.5 campaign's committed dataset and reward fit
(``OUT/datasets/*.npz`` and ``*_g0.pkl``) and reports, for states whose recorded action reached the
goal and for other states with the hand full, the share that have at least one pixel at or above
each T_c for each block, with g's calibration temperature. The second group is not a negative
control: a hand-full state whose recorded action missed the goal may still admit a goal action
(the datasets keep height maps, not world states, so the probe cannot tell).

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.goal_confidence --dataset
benchmarks/results/figure_4_5_context/datasets/Stairs-v0_s100_aa81b68e9fc8.npz --fit
benchmarks/results/figure_4_5_context/datasets/Stairs-v0_s100_6b436ace8bfb_g0.pkl`` (seconds).
"""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path
from typing import Any

import numpy as np

THRESHOLDS = (0.5, 0.9, 0.99)


def goal_confidence(fit: Any, data: Any, *, states: int, seed: int,
                    thresholds: tuple[float, ...] = THRESHOLDS) -> dict[str, Any]:
    """Per group of states (``goal_reaching``: the recorded action reached the goal;
    ``other_holding``: it did not and the hand was full), up to ``states`` of each drawn with
    ``seed``: the mean probability g gives each block for the recorded action, and per block the
    share of states with a pixel at or above each threshold."""
    if states < 1:
        raise ValueError(f"states must be >= 1, got {states!r}")
    dones = np.asarray(data.dones, dtype=bool)
    holding = np.asarray(data.states["holding"]) == 1
    rng = np.random.default_rng(seed)
    groups = {"goal_reaching": np.flatnonzero(dones), "other_holding": np.flatnonzero(~dones & holding)}
    out: dict[str, Any] = {"temperature": float(getattr(fit, "temperature", float("nan"))), "groups": {}}
    for name, pool in groups.items():
        if len(pool) == 0:
            out["groups"][name] = None
            continue
        sel = np.sort(rng.choice(pool, min(states, len(pool)), replace=False))
        proba = fit.predict_proba({k: np.asarray(v)[sel] for k, v in data.states.items()})
        recorded = proba[np.arange(len(sel)), np.asarray(data.actions)[sel]]
        best = proba.max(axis=1)  # per state and block: its most confident pixel
        out["groups"][name] = {
            "states": int(len(sel)),
            "mean_proba_of_recorded_action": [float(p) for p in recorded.mean(axis=0)],
            "share_with_a_pixel_at_least": {str(t): [float(s) for s in (best >= t).mean(axis=0)] for t in thresholds}}
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from abstraction.compute import set_threads
    from abstraction.transitions import Transitions
    from experiments.results import write_json

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", type=Path, required=True, help="a campaign dataset (.npz)")
    p.add_argument("--fit", type=Path, required=True, help="its reward fit (a pickled classifier, *_g0.pkl)")
    p.add_argument("--states", type=int, default=200, help="states per group (default 200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="JSON path (default: print only)")
    args = p.parse_args(argv)
    set_threads(1)
    with open(args.fit, "rb") as f:
        fit = pickle.load(f)
    result = {"dataset": str(args.dataset), "fit": str(args.fit), "seed": args.seed,
              **goal_confidence(fit, Transitions.load(args.dataset), states=args.states, seed=args.seed)}
    print(f"temperature {result['temperature']:.3f}")
    for name, group in result["groups"].items():
        if group is None:
            print(f"{name}: none")
            continue
        print(f"{name} ({group['states']} states): mean P(block) of the recorded action "
              + ", ".join(f"{q:.3f}" for q in group["mean_proba_of_recorded_action"]))
        for t, shares in group["share_with_a_pixel_at_least"].items():
            print(f"  a pixel >= {t}: " + ", ".join(f"block {b} {s:.2f}" for b, s in enumerate(shares)))
    if args.out is not None:
        write_json(args.out, result)
    return result


if __name__ == "__main__":
    main()
