"""g's cost at 112 px: the DRN on the full height map against the DRN on its 2 x 2 average.

``input_pool=2`` (the kind ``drn_context_pool2``, beyond the thesis) runs the network on the
height map averaged over 2 x 2 pixels and upsamples its logits back to every pixel, so it still
scores all R*R pixel actions. Measured in one run, alternating the two so that a load on the
machine falls on both alike, in core-seconds (``time.process_time``), for ``drn_context``'s
layout (row / column channels, global context) at batch 64 in the machine's ``auto`` precision:

* training steps per core-second: forward, the cross-entropy of one pixel action per state,
  backward and a momentum-SGD step;
* projection states per core-second: the batch-norm-folded network scoring every pixel action
  of 64 states, as OPI's projection does.

Accuracy is not measured here: ``benchmarks/g_accuracy.py --classifiers drn_context_pool2``.

Run: .venv/bin/python -m benchmarks.drn_pool [--resolution 112] [--steps 10] [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from abstraction.classifiers.drn import DRN, fold_batch_norms
from abstraction.compute import autocast, channels_last, resolve_precision
from experiments.results import write_json

POOLS = (1, 2)
NUM_BLOCKS = 10  # component's reference partition


def _model(pool: int) -> DRN:
    torch.manual_seed(0)
    return DRN(NUM_BLOCKS, coord_channels=True, global_context=True, input_pool=pool).to(
        memory_format=torch.channels_last)


def train_rate(model: DRN, images: torch.Tensor, holding: torch.Tensor, actions: torch.Tensor,
               labels: torch.Tensor, precision: str, steps: int) -> float:
    opt = torch.optim.SGD(model.parameters(), lr=0.1, momentum=0.9)
    model.train()
    device = images.device

    def step() -> None:
        with autocast(precision, device):
            logits = model(images, holding)
        picked = logits.float()[torch.arange(len(actions)), actions]
        loss = F.cross_entropy(picked, labels)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()  # warm-up
    t = time.process_time()
    for _ in range(steps):
        step()
    return steps / (time.process_time() - t)


def projection_rate(model: DRN, images: torch.Tensor, holding: torch.Tensor, precision: str, repeats: int) -> float:
    folded = fold_batch_norms(model)
    with torch.no_grad(), autocast(precision, images.device):
        folded(images, holding)  # warm-up
        t = time.process_time()
        for _ in range(repeats):
            folded(images, holding)
    return repeats * len(images) / (time.process_time() - t)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=112, help="height-map side R [px]")
    parser.add_argument("--steps", type=int, default=10, help="timed training steps per repeat")
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats (the median is reported)")
    parser.add_argument("--batch", type=int, default=64, help="states per step")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    device = torch.device("cpu")
    precision = resolve_precision("auto", device)
    rng = np.random.default_rng(0)
    r = args.resolution
    images = channels_last(torch.from_numpy(rng.uniform(0.0, 0.06, (args.batch, 1, r, r)).astype(np.float32)))
    holding = torch.from_numpy(rng.integers(0, 2, args.batch))
    actions = torch.from_numpy(rng.integers(0, r * r, args.batch))
    labels = torch.from_numpy(rng.integers(0, NUM_BLOCKS, args.batch))
    models = {p: _model(p) for p in POOLS}
    raw: dict[int, dict[str, list[float]]] = {p: {"train_steps_per_core_s": [], "projected_states_per_core_s": []}
                                              for p in POOLS}
    for _ in range(args.repeats):
        for p, model in models.items():
            raw[p]["train_steps_per_core_s"].append(
                train_rate(model, images, holding, actions, labels, precision, args.steps))
            raw[p]["projected_states_per_core_s"].append(projection_rate(model, images, holding, precision, 2))
    rows = {f"input_pool={p}": {k: float(np.median(v)) for k, v in raw[p].items()} for p in POOLS}
    plain, pooled = rows["input_pool=1"], rows["input_pool=2"]
    ratios = {k: pooled[k] / plain[k] for k in plain}
    out = {"what": f"drn_context at {r} px, batch {args.batch}, full map vs 2 x 2 average", "resolution": r,
           "precision": precision, "threads": args.threads, "repeats": args.repeats, "rows": rows,
           "pool2_over_full": ratios}
    print(f"{'network':14} {'train steps/core-s':>19} {'projected states/core-s':>24}")
    for name, row in rows.items():
        print(f"{name:14} {row['train_steps_per_core_s']:19.2f} {row['projected_states_per_core_s']:24.1f}")
    print("pool 2 / full: " + ", ".join(f"{k} {v:.2f}x" for k, v in ratios.items()))
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
