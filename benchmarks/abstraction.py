"""Benchmarks of the abstraction core (not timed tests; numbers go to BENCHMARKS.md).

    .venv/bin/python benchmarks/abstraction.py                 # full table
    .venv/bin/python benchmarks/abstraction.py --quick         # seconds

1. Exact minimisation of random deterministic MDPs with 10^3 .. 10^6 state-action pairs
   (4 actions, reward 1 with probability 0.1): vectorised :func:`minimize` against the plain
   Python-loop :func:`minimize_reference`, side by side in one process, with their ratio. The
   reference runs only while its previous size took under ``--reference-budget`` / 10 s, so the
   largest reference run stays near the budget. Results are checked equal.
2. OPI wall time on synthetic transitions: a planted-symmetry MDP (base MDP blown up by state
   copies with permuted actions), experience covering every pair, 1-NN and decision tree g.

Single process; set OMP_NUM_THREADS=1 etc. for strictly one core.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from abstraction.classifiers import NearestNeighborClassifier, TreeClassifier  # noqa: E402
from abstraction.exact import minimize, minimize_reference, planted_symmetry_mdp  # noqa: E402
from abstraction.opi import OPIConfig, online_partition_iteration  # noqa: E402
from abstraction.partition import same_partition  # noqa: E402
from abstraction.transitions import Transitions  # noqa: E402


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """Best wall time of ``repeats`` calls and the last result."""
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def random_mdp(pairs: int, num_actions: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = pairs // num_actions
    return rng.integers(0, s, (s, num_actions)), (rng.random((s, num_actions)) < 0.1).astype(float)


def bench_exact(sizes: list[int], budget: float, seed: int) -> None:
    print("\n## Exact minimisation, random deterministic MDP, 4 actions")
    print(f"{'sa pairs':>10} {'iters':>5} {'sa blocks':>10} {'vectorised s':>13} {'reference s':>12} {'ratio':>7}")
    ref_allowed = True
    for n in sizes:
        nxt, rew = random_mdp(n, 4, seed)
        t_vec, res = timed(lambda: minimize(nxt, rew), 3 if n <= 10**5 else 1)
        t_ref_s, ratio = "skipped", ""
        if ref_allowed:
            t_ref, ref = timed(lambda: minimize_reference(nxt, rew), 1)
            assert np.array_equal(ref.sa_blocks, res.sa_blocks), "reference and vectorised disagree"
            t_ref_s, ratio = f"{t_ref:12.3f}", f"{t_ref / t_vec:6.1f}x"
            ref_allowed = t_ref * 10 < budget  # next size is 10x bigger
        print(f"{n:>10} {res.iterations:>5} {res.num_sa_blocks:>10} {t_vec:>13.3f} {t_ref_s:>12} {ratio:>7}")


def bench_exact_planted(sizes: list[int], seed: int) -> None:
    print("\n## Exact minimisation, planted symmetries (10 copies per base state, 4 actions)")
    print(f"{'sa pairs':>10} {'iters':>5} {'sa blocks':>10} {'state blocks':>12} {'vectorised s':>13}")
    rng = np.random.default_rng(seed)
    for n in sizes:
        nxt, rew, term = planted_symmetry_mdp(rng, max(1, n // 40), 4, 10, terminal_frac=0.05)
        t_vec, res = timed(lambda: minimize(nxt, rew, term), 3 if n <= 10**5 else 1)
        print(f"{nxt.size:>10} {res.iterations:>5} {res.num_sa_blocks:>10} {res.num_state_blocks:>12} {t_vec:>13.3f}")


def bench_opi(sizes: list[int], seed: int, tree_limit: int = 20_000) -> None:
    print("\n## OPI on synthetic transitions (planted symmetries, 4 actions, 4 copies, covering experience)")
    print("(the tree is skipped above 2e4 transitions: ~1e4 classes make sklearn's fit quadratic-ish)")
    print(f"{'transitions':>11} {'classifier':>10} {'iters':>5} {'sa blocks':>10} {'wall s':>8} {'exact?':>6}")
    for n in sizes:
        rng = np.random.default_rng(seed)
        nxt, rew, term = planted_symmetry_mdp(rng, max(1, n // 16), 4, 4, terminal_frac=0.05)
        s, a = np.nonzero(~term[:, None] & (nxt >= 0))
        order = rng.permutation(len(s))
        s, a = s[order], a[order]
        feats = np.arange(len(nxt), dtype=np.float32)[:, None]
        ns = nxt[s, a]
        data = Transitions(feats[s], a, rew[s, a], feats[ns], term[ns])
        exact = minimize(nxt, rew, term)
        for name, clf in (("1-NN", NearestNeighborClassifier(4)), ("tree", TreeClassifier(4))):
            if name == "tree" and n > tree_limit:
                print(f"{len(data):>11} {name:>10} {'':>5} {'':>10} {'skipped':>8}")
                continue
            t, out = timed(
                lambda: online_partition_iteration(data, clf, OPIConfig(max_blocks=10**6, batch_size=1024)), 1
            )
            ok = same_partition(out.sa_labels, exact.sa_blocks[s, a])
            print(f"{len(data):>11} {name:>10} {out.iterations:>5} {out.num_sa_blocks:>10} {t:>8.2f} {str(ok):>6}")


def bench_opi_gridworld(n: int, seed: int) -> None:
    """OPI with the grid-world CNN on ``n`` random-policy transitions (the thesis 4.1 setting)."""
    import torch

    from abstraction.classifiers.cnn import CNNClassifier
    from abstraction.opi import OPIConfig, online_partition_iteration

    import gymnasium

    import envs  # noqa: F401  (registers the gymnasium ids)
    from experiments.pipeline import random_transitions

    torch.set_num_threads(1)
    data = random_transitions(gymnasium.make("pucks/GridStack-v0"), n, seed)
    t0 = time.perf_counter()
    result = online_partition_iteration(data, CNNClassifier(16), OPIConfig(max_blocks=10, size_threshold=10, seed=seed))
    wall = time.perf_counter() - t0
    print(f"\n## OPI on {n} grid-world transitions (pucks/GridStack-v0, 4x4, 2 pucks, random policy; CNN g, 1 thread)")
    print(f"{result.iterations} iterations, {result.num_sa_blocks} sa blocks, stop: {result.stop_reason}, "
          f"{data.dones.sum()} goal transitions: {wall:.1f} s")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small sizes only")
    p.add_argument("--reference-budget", type=float, default=30.0, help="seconds for the largest reference run")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    exact_sizes = [10**3, 10**4] if args.quick else [10**3, 10**4, 10**5, 10**6]
    opi_sizes = [10**3] if args.quick else [10**3, 10**4, 10**5]
    bench_exact(exact_sizes, args.reference_budget, args.seed)
    bench_exact_planted(exact_sizes, args.seed)
    bench_opi(opi_sizes, args.seed)
    bench_opi_gridworld(1000 if args.quick else 10_000, args.seed)


if __name__ == "__main__":
    main()
