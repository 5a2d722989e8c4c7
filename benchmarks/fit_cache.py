"""What g's fit cache costs and saves, side by side in one run.

Per resolution (56 and 112 px), on synthetic height maps of ``--states`` states with pairs as a
campaign's OPI fits them (``--pairs`` pairs over ``--blocks`` blocks), with the DRN
``drn_context`` on the settled schedule shortened to ``--steps`` steps (one torch thread):

* ``key``: :func:`~abstraction.classifiers.fit_checkpoint.fit_key`, the digest a checkpointed fit
  computes first (every image's bytes included);
* ``fit``: the fit itself inside ``resumable_fits`` with a cache (it trains and writes the cache);
* ``reused``: the same fit again from a fresh classifier, taken from the cache.

Printed: seconds of each and the ratios fit / reused and key / fit. The fit's time grows with
``--steps`` (a campaign's first fit has 1500, its warm refits 500); the key and the reuse do not.

Run: .venv/bin/python -m benchmarks.fit_cache [--steps 50] [--json PATH]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from abstraction.classifiers.fit_checkpoint import fit_key
from abstraction.classifiers.drn import DRNClassifier
from abstraction.classifiers.training import TrainConfig
from abstraction.compute import channels_last, threads
from experiments.results import write_json


def synthetic_pairs(resolution: int, states: int, pairs: int, blocks: int, seed: int) -> tuple[dict, np.ndarray, np.ndarray]:
    """Height maps with a few puck-like squares, random actions, labels by the action's half."""
    rng = np.random.default_rng(seed)
    maps = np.zeros((states, resolution, resolution), np.float32)
    side = max(2, resolution // 14)
    for m in maps:
        for _ in range(3):
            r, c = rng.integers(0, resolution - side, 2)
            m[r:r + side, c:c + side] += 0.02
    s_idx = rng.integers(0, states, pairs)
    actions = rng.integers(0, resolution * resolution, pairs)
    labels = (actions * blocks // (resolution * resolution)).astype(np.int64)
    batch = {"heightmap": maps[s_idx], "holding": (s_idx % 2).astype(np.int64)}
    return batch, actions, labels


def drn_context(resolution: int, config: TrainConfig) -> DRNClassifier:
    """The registry's ``drn_context`` (coordinate and scene-context features) without an env."""
    return DRNClassifier(resolution * resolution, config, coord_channels=True, global_context=True)


def measure(resolution: int, steps: int, states: int, pairs: int, blocks: int, seed: int) -> dict[str, Any]:
    config = TrainConfig.thesis_drn(steps, precision="auto")
    batch, actions, labels = synthetic_pairs(resolution, states, pairs, blocks, seed)
    probe = drn_context(resolution, config)
    torch.manual_seed(seed)
    model = probe.build_model(resolution, blocks)
    images = channels_last(torch.as_tensor(batch["heightmap"]).unsqueeze(1))
    t = time.perf_counter()
    fit_key(model, images, torch.as_tensor(batch["holding"]), np.arange(pairs), actions, labels, config, seed)
    key_s = time.perf_counter() - t
    out: dict[str, Any] = {"resolution": resolution, "steps": steps, "states": states, "pairs": pairs,
                           "blocks": blocks, "key_s": key_s}
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "fits"
        for name in ("fit", "reused"):
            clf = drn_context(resolution, config)
            t = time.perf_counter()
            with clf.resumable_fits(Path(tmp) / f"{name}.opi", cache=cache):
                clf.fit(batch, actions, labels, blocks, seed=seed)
            out[f"{name}_s"] = time.perf_counter() - t
            out[f"{name}_was_reused"] = bool(clf.train_report.reused)
        out["cache_file_mb"] = sum(p.stat().st_size for p in cache.iterdir()) / 1e6
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50, help="DRN steps of the measured fit")
    ap.add_argument("--states", type=int, default=3000, help="distinct states the pairs use")
    ap.add_argument("--pairs", type=int, default=10_000, help="(state, action, block) pairs")
    ap.add_argument("--blocks", type=int, default=5, help="state-action blocks")
    ap.add_argument("--resolutions", type=int, nargs="+", default=[56, 112])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    rows = []
    with threads(1):
        for r in args.resolutions:
            row = measure(r, args.steps, args.states, args.pairs, args.blocks, args.seed)
            rows.append(row)
            print(f"{r:4d} px, {args.steps} steps: key {row['key_s']:.2f} s, fit {row['fit_s']:.1f} s, "
                  f"reused {row['reused_s']:.2f} s (fit / reused {row['fit_s'] / row['reused_s']:.0f}x, "
                  f"key / fit {row['key_s'] / row['fit_s']:.1%}), cache file {row['cache_file_mb']:.1f} MB, "
                  f"reused: {row['reused_was_reused']}")
    doc = {"benchmark": "fit_cache", "seed": args.seed, "rows": rows}
    if args.json is not None:
        write_json(args.json, doc)
    return doc


if __name__ == "__main__":
    main()
