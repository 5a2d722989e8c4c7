"""The world rules' two forms side by side: the scalar rule at every pixel against the map form.

Labelling a state for the g benchmark (``benchmarks/g_accuracy.py``: the reference partition,
the input's ceiling) asks the rules about every pixel action, 3,136 at 56 px and 12,544 at 112
px. The scalar forms (:func:`sim.rules.can_pick`, :func:`sim.rules.placement_target`) are built
for one point per env step; the map forms (:func:`sim.rules.pick_targets`,
:func:`sim.rules.placement_targets`) answer every point in one numpy pass. Per resolution, on
states reached from the component task's starts by random picks and places (hand empty and
holding): core-milliseconds per state of each form, their ratio, the same for one point (the env
step's case), and whether the two forms agreed at every pixel. Core-seconds
(``time.process_time``), so other jobs on a busy machine weigh less than on a wall clock.

Run: .venv/bin/python -m benchmarks.rule_maps [--states 20] [--repeats 3] [--seed 0] [--json PATH]
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Callable

import numpy as np

from experiments.results import write_json
from sim import rules
from sim.seeding import make_rng
from sim.state import NOT_HELD, WorldState
from sim.tasks import Task, sample_start
from sim.workspace import Workspace

RADIUS_RANGE = (0.028, 0.044)
"""Puck radii [m] of the states measured (the pixel world's range)."""


def reached_states(workspace: Workspace, count: int, holding: bool, rng: np.random.Generator) -> list[WorldState]:
    """``count`` states with the hand empty or holding, reached from 3-puck starts by random
    picks and places aimed at the pucks (so that stacks occur)."""
    out: list[WorldState] = []
    while len(out) < count:
        state = sample_start(rng, workspace, 3, RADIUS_RANGE, Task("component", 3))
        for _ in range(int(rng.integers(0, 8))):
            i = int(rng.integers(3))
            x, y = state.positions[i] + rng.uniform(-1, 1, size=2) * state.radii[i]
            state, _ = rules.apply(state, workspace, float(x), float(y))
        if (state.held != NOT_HELD) == holding:
            out.append(state)
    return out


def scalar_map(state: WorldState, workspace: Workspace, points: list[tuple[float, float]]) -> np.ndarray:
    if state.held == NOT_HELD:
        return np.array([rules.can_pick(state, x, y) for x, y in points])
    return np.array([rules.NO_PLACE if t is None else t
                     for t in (rules.placement_target(state, workspace, x, y) for x, y in points)])


def vector_map(state: WorldState, workspace: Workspace, points: np.ndarray) -> np.ndarray:
    if state.held == NOT_HELD:
        return rules.pick_targets(state, points)
    return rules.placement_targets(state, workspace, points)


def core_ms(fn: Callable[[], Any], repeats: int) -> float:
    """Best of ``repeats`` core-milliseconds of ``fn()``."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best * 1e3


def measure(resolution: int, states: int, repeats: int, seed: int) -> list[dict[str, Any]]:
    ws = Workspace(resolution=resolution)
    xs, ys = ws.pixel_centers()
    points = np.column_stack([xs.ravel(), ys.ravel()])
    point_list = [tuple(p) for p in points.tolist()]
    rows = []
    for holding in (False, True):
        batch = reached_states(ws, states, holding, make_rng(seed * 100 + resolution + holding))
        agree = all(np.array_equal(scalar_map(s, ws, point_list), vector_map(s, ws, points)) for s in batch)
        scalar = core_ms(lambda: [scalar_map(s, ws, point_list) for s in batch], repeats) / states
        vector = core_ms(lambda: [vector_map(s, ws, points) for s in batch], repeats) / states
        one = points[:1]
        scalar_one = core_ms(lambda: [scalar_map(s, ws, point_list[:1]) for s in batch * 50], repeats) / (50 * states)
        vector_one = core_ms(lambda: [vector_map(s, ws, one) for s in batch * 50], repeats) / (50 * states)
        rows.append({"resolution": resolution, "hand": "holding" if holding else "empty", "points": len(points),
                     "scalar_ms": scalar, "map_ms": vector, "map_speedup": scalar / vector,
                     "one_point_scalar_us": scalar_one * 1e3, "one_point_map_us": vector_one * 1e3,
                     "agree": agree})
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=20, help="states per (resolution, hand)")
    parser.add_argument("--repeats", type=int, default=3, help="timings per row; the best is kept")
    parser.add_argument("--seed", type=int, default=0, help="seed of the states measured")
    parser.add_argument("--json", type=str, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    if args.states < 1 or args.repeats < 1:
        parser.error(f"--states and --repeats must be >= 1, got {args.states} and {args.repeats}")
    rows = [row for res in (56, 112) for row in measure(res, args.states, args.repeats, args.seed)]
    print(f"{'px':>4} {'hand':>8} {'scalar ms/state':>16} {'map ms/state':>13} {'map speed-up':>13} "
          f"{'1 point: scalar us':>19} {'map us':>7} {'agree':>6}")
    for r in rows:
        print(f"{r['resolution']:>4} {r['hand']:>8} {r['scalar_ms']:>16.2f} {r['map_ms']:>13.3f} "
              f"{r['map_speedup']:>12.1f}x {r['one_point_scalar_us']:>19.1f} {r['one_point_map_us']:>7.1f} "
              f"{str(r['agree']):>6}")
    if args.json:
        write_json(args.json, {"rows": rows, "config": vars(args)})


if __name__ == "__main__":
    main()
