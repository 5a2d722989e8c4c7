"""What a fit pickled on another machine costs at prediction, side by side in one run.

A ``TorchClassifier`` resolves ``precision="auto"`` to bf16 where the CPU has bf16 matrix units
and to fp32 where it has not. Until 2026-12-24 the resolved value was pickled with the fit, so a
campaign's reward fit made on a bf16 machine predicted in bf16 on every machine that reused it,
where bf16 autocast without the units is emulated. Now unpickling resolves "auto" again on the
machine that loads it. Timed here, on ``drn_context`` (the settled g) at ``--resolution``, one
torch thread, one process, the same weights and states:

* ``bf16``: ``predict_proba`` under bf16, what a fit pickled on a bf16 machine ran before;
* ``fp32``: the same under fp32;
* ``unpickled``: the classifier after a pickle round trip with its precision set to the other
  machine's, i.e. what this machine now runs.

Printed: states/s of each and the ratios to ``unpickled``. Untrained weights are fine: the cost
does not depend on the values.

Run: .venv/bin/python -m benchmarks.pickled_precision [--resolution 56] [--states 128] [--json PATH]
"""

from __future__ import annotations

import argparse
import pickle
import time
from typing import Any

import numpy as np
import torch

from abstraction.classifiers.training import TrainConfig
from abstraction.compute import cpu_has_bf16_units, resolve_precision, threads
from benchmarks.fit_cache import drn_context, synthetic_pairs
from experiments.results import write_json


def states_per_second(clf: Any, states: dict[str, np.ndarray], precision: str | None, repeats: int) -> float:
    """Best of ``repeats`` timings of ``predict_proba`` over ``states`` (process time)."""
    n = len(states["holding"])
    best = float("inf")
    with clf.inference_precision(precision):
        clf.predict_proba({k: v[:8] for k, v in states.items()})  # warm-up
        for _ in range(repeats):
            t = time.process_time()
            clf.predict_proba(states)
            best = min(best, time.process_time() - t)
    return n / best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", type=int, default=56, help="image side R in pixels (actions = R*R)")
    ap.add_argument("--states", type=int, default=128, help="states predicted per timing")
    ap.add_argument("--blocks", type=int, default=10, help="state-action blocks K")
    ap.add_argument("--repeats", type=int, default=3, help="timings per way (best kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args(argv)
    torch.manual_seed(args.seed)
    r = args.resolution
    with threads(1):
        clf = drn_context(r, TrainConfig(steps=1, batch_size=4, eval_every=1, precision="auto"))
        batch, actions, labels = synthetic_pairs(r, args.states, 4 * args.blocks, args.blocks, args.seed)
        clf.fit(batch, actions, labels % args.blocks, args.blocks, seed=args.seed)
        here = resolve_precision("auto", clf.device)
        clf.precision = "fp32" if here == "bf16" else "bf16"  # as the other kind of machine pickled it
        loaded = pickle.loads(pickle.dumps(clf))
        states, _, _ = synthetic_pairs(r, args.states, args.states, args.blocks, args.seed + 1)
        rates = {"bf16": states_per_second(loaded, states, "bf16", args.repeats),
                 "fp32": states_per_second(loaded, states, "fp32", args.repeats),
                 "unpickled": states_per_second(loaded, states, None, args.repeats)}
    print(f"R={r}  K={args.blocks}  states={args.states}  CPU bf16 units: {cpu_has_bf16_units()}  "
          f"'auto' here: {here}  unpickled precision: {loaded.precision}")
    for way, rate in rates.items():
        print(f"{way:10s}: {rate:8.1f} states/s  ({rates['unpickled'] / rate:5.2f}x slower than unpickled)")
    if args.json:
        write_json(args.json, {"resolution": r, "blocks": args.blocks, "states": args.states,
                               "cpu_bf16_units": cpu_has_bf16_units(), "auto": here,
                               "unpickled_precision": loaded.precision, "states_per_s": rates})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
