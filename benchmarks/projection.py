"""State Projection throughput of the pixel classifier g (DRN) at 112 px.

    .venv/bin/python benchmarks/projection.py                  # CPU, defaults
    .venv/bin/python benchmarks/projection.py --device cuda    # on a GPU
    .venv/bin/python benchmarks/projection.py --quick          # seconds

Projecting a state (thesis Algorithm 4) needs the block of every one of its 12,544 pixel
actions. Two ways are timed side by side in one process, on the same fitted DRN:

* **fully convolutional (this project)**: ``DRNClassifier.predict_proba`` on a batch of
  states -- one forward pass per state scores all 12,544 pixels for its hand state;
  states/s measured directly.
* **per-pair calls (the original implementation)**: one classifier call per (state, action)
  pair, i.e. 12,544 calls per state, each a batch-1 forward that is read at one pixel. Only a
  few hundred such calls are timed and the per-state cost is **extrapolated** (x 12,544); the
  printed figure says so.

The ratio of the two is printed last. Untrained weights are fine: the cost does not depend on
the values.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium  # noqa: E402
import torch  # noqa: E402

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.drn import DRNClassifier  # noqa: E402
from abstraction.classifiers.training import TrainConfig  # noqa: E402
from sim.heights import to_metres  # noqa: E402


def sample_states(n: int, resolution: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` start states of the 3-puck stacking env, compact uint16 mm, holding alternating."""
    env = gymnasium.make("pucks/Stack-v0", num_pucks=3, resolution=resolution)
    maps = [env.reset(seed=seed + i)[0]["heightmap"] for i in range(n)]
    env.close()
    return {
        "heightmap": np.round(np.stack(maps) * 1000).astype(np.uint16),
        "holding": (np.arange(n) % 2).astype(np.int8),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", type=int, default=112, help="image side R (actions = R*R)")
    ap.add_argument("--blocks", type=int, default=10, help="state-action blocks K (thesis cap: 10)")
    ap.add_argument("--states", type=int, default=64, help="states projected in the batched run")
    ap.add_argument("--batch", type=int, default=16, help="states per forward pass (batched run)")
    ap.add_argument("--pair-calls", type=int, default=300, help="single-pair calls timed")
    ap.add_argument("--device", default=None, help="torch device (default: cuda if available)")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (CPU)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="16 states, 50 pair calls")
    args = ap.parse_args(argv)
    if args.quick:
        args.states, args.pair_calls = 16, 50
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    r = args.resolution
    config = TrainConfig(steps=1, batch_size=4, eval_every=1, eval_batch_states=args.batch,
                         device=args.device)
    clf = DRNClassifier(r * r, config)
    fit_states = sample_states(8, r, args.seed)
    rng = np.random.default_rng(args.seed)
    clf.fit(fit_states, rng.integers(0, r * r, 8), np.arange(8) % args.blocks, args.blocks,
            seed=args.seed)
    states = sample_states(args.states, r, args.seed + 1000)
    dev = clf.device
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    print(f"device {dev}  torch threads {torch.get_num_threads()}  R={r}  actions={r * r}  "
          f"K={args.blocks}  params={sum(p.numel() for p in clf.model.parameters()):,}")

    # -- fully convolutional: one forward per state, all pixels, both hand-state heads
    clf.predict_proba({k: v[: args.batch] for k, v in states.items()})  # warm-up
    sync()
    t = time.perf_counter()
    proba = clf.predict_proba(states)
    sync()
    batched_s = time.perf_counter() - t
    assert proba.shape == (args.states, r * r, args.blocks)
    fcn_rate = args.states / batched_s
    print(f"fully convolutional : {fcn_rate:10.2f} states/s  ({args.states} states in "
          f"{batched_s:.2f} s, batches of {args.batch}; {fcn_rate * r * r:,.0f} pairs/s)")

    # -- original approach: one classifier call per (state, action) pair
    model = clf.model
    model.eval()
    one = {k: v[:1] for k, v in states.items()}
    images = clf._images(to_metres(one["heightmap"]))
    hold = torch.as_tensor(one["holding"].astype(np.int64), device=dev)
    pixels = rng.integers(0, r * r, args.pair_calls)
    with torch.no_grad():
        for a in pixels[:5]:  # warm-up
            model(images, hold)[0, int(a)].cpu()
        sync()
        t = time.perf_counter()
        for a in pixels:
            z = model(images, hold)[0, int(a)]
            torch.softmax(z / clf.temperature, -1).cpu()
        sync()
        per_call = (time.perf_counter() - t) / args.pair_calls
    pair_rate = 1.0 / (per_call * r * r)
    print(f"per-pair calls      : {pair_rate:10.5f} states/s  EXTRAPOLATED: {per_call * 1e3:.2f} ms "
          f"per call measured over {args.pair_calls} calls x {r * r:,} calls per state = "
          f"{per_call * r * r:.1f} s per state")
    print(f"speed-up            : {fcn_rate / pair_rate:,.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
