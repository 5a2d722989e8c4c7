"""Steps per second of pucks/Stack-v0 (3 pucks, 112 px, kinematic) on one core.

Streams, timed inside ``step()`` only (choosing the action is not timed):
- random: uniformly random pixel actions (mostly no-ops: picks on the bare table);
- useful: picks at the centre of a random top puck, places on a free table spot or on top of a
  stack, so most steps change the state;
and the reset rate.

With ``--original PATH`` (a file ``continuous_puck_stack.py`` from the thesis code
ondrejbiza/aamas_19, fetched separately and never part of this project) the same streams run
on that numpy environment side by side and the ratios are printed.

    python benchmarks/env_throughput.py [--steps 50000] [--repeats 3] [--original PATH]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
import types

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import gymnasium as gym  # noqa: E402

import envs  # noqa: F401  (registers the gymnasium ids)
from sim import rules  # noqa: E402


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def ours_action(env, rng: np.random.Generator, useful: bool) -> int:
    if not useful:
        return int(rng.integers(env.action_space.n))
    state, ws = env.state, env.workspace
    if state.held < 0:
        tops = [s[-1] for s in state.stacks()]
        x, y = state.positions[tops[int(rng.integers(len(tops)))]]
        return env.world_to_action(x, y)
    if rng.random() < 0.5:
        tops = [s[-1] for s in state.stacks()]
        x, y = state.positions[tops[int(rng.integers(len(tops)))]]
        return env.world_to_action(x, y)
    for _ in range(50):
        a = int(rng.integers(env.action_space.n))
        if rules.placement_target(state, ws, *env.action_to_world(a)) == -1:
            return a
    return a


def bench_ours(steps: int, useful: bool, seed: int) -> tuple[float, float]:
    env = gym.make("pucks/Stack-v0").unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    spent, changed = 0.0, 0
    for _ in range(steps):
        a = ours_action(env, rng, useful)
        t0 = time.perf_counter()
        _, _, term, trunc, info = env.step(a)
        spent += time.perf_counter() - t0
        changed += info["action_succeeded"]
        if term or trunc:
            env.reset()
    return steps / spent, changed / steps


def bench_ours_reset(n: int, seed: int) -> float:
    env = gym.make("pucks/Stack-v0").unwrapped
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(n):
        env.reset()
    return n / (time.perf_counter() - t0)


def load_original(path: str):
    if "gym" not in sys.modules:  # the thesis code imports the old ``gym``; its spaces suffice
        shim = types.ModuleType("gym")
        shim.spaces = gym.spaces
        sys.modules["gym"] = shim
    spec = importlib.util.spec_from_file_location("original_puck_stack", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ContinuousPuckStack


def original_action(env, rng: np.random.Generator, useful: bool) -> int:
    n = env.num_actions
    if not useful:
        return int(rng.integers(2 * n * n))
    pucks = [p for layer in env.layers for p in layer if p.top is None]
    if env.hand is None or rng.random() < 0.5:
        p = pucks[int(rng.integers(len(pucks)))]
        a = int(p.x) * n + int(p.y)
        return a if env.hand is None else n * n + a
    return n * n + int(rng.integers(n * n))


def bench_original(cls, steps: int, useful: bool, seed: int) -> tuple[float, float]:
    np.random.seed(seed)
    env = cls(4, 3, 3, 112)
    rng = np.random.default_rng(seed)
    env.reset()
    spent, changed = 0.0, 0
    for _ in range(steps):
        a = original_action(env, rng, useful)
        before = (env.hand, sum(len(layer) for layer in env.layers[1:]))
        t0 = time.perf_counter()
        _, _, done, _ = env.step(a)
        spent += time.perf_counter() - t0
        changed += (env.hand, sum(len(layer) for layer in env.layers[1:])) != before
        if done:
            env.reset()
    return steps / spent, changed / steps


def bench_original_reset(cls, n: int, seed: int) -> float:
    np.random.seed(seed)
    env = cls(4, 3, 3, 112)
    t0 = time.perf_counter()
    for _ in range(n):
        env.reset()
    return n / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--resets", type=int, default=5_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure; the median is printed")
    parser.add_argument("--original", help="path to the thesis code's continuous_puck_stack.py")
    args = parser.parse_args()
    pin_one_core()
    rows = []
    original = load_original(args.original) if args.original else None

    def median(f):  # interleaved repeats: the machine's speed drifts between runs
        return float(np.median([f(r) for r in range(args.repeats)]))

    for name, useful in [("random", False), ("useful", True)]:
        ours = median(lambda r: bench_ours(args.steps, useful, args.seed + r)[0])
        frac = bench_ours(2000, useful, args.seed)[1]
        row = [f"{name} stream", f"{ours:,.0f} steps/s", f"{frac:.0%} change the state"]
        if original is not None:
            orig = median(lambda r: bench_original(original, args.steps, useful, args.seed + r)[0])
            ofrac = bench_original(original, 2000, useful, args.seed)[1]
            row += [f"{orig:,.0f} steps/s", f"{ofrac:.0%}", f"{ours / orig:.2f}x"]
        rows.append(row)
    ours_r = median(lambda r: bench_ours_reset(args.resets, args.seed + r))
    row = ["reset", f"{ours_r:,.0f} resets/s", ""]
    if original is not None:
        orig_r = median(lambda r: bench_original_reset(original, args.resets, args.seed + r))
        row += [f"{orig_r:,.0f} resets/s", "", f"{ours_r / orig_r:.2f}x"]
    rows.append(row)
    header = ["", "ours (pucks/Stack-v0)", ""] + (["original numpy env", "", "ours / original"] if args.original else [])
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    for r in [header] + rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


if __name__ == "__main__":
    main()
