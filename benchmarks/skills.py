"""Benchmark of the arm skills on one core: wall time per pick / place, sim/wall ratio, IK time,
placement error. Run: MUJOCO_GL=egl .venv/bin/python -m benchmarks.skills [--pairs 40]"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from sim import rules  # noqa: E402
from sim.tasks import Task, sample_start  # noqa: E402
from sim.workspace import Workspace  # noqa: E402
from skills.arm_executor import ArmExecutor  # noqa: E402
from skills.ik import TopDownIK  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=40, help="pick + place pairs")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    ws = Workspace()
    rng = np.random.default_rng(args.seed)
    ik = TopDownIK()
    ready = ik.solve(np.array([0.0, 0.0, 0.25])).q
    t0 = time.perf_counter()
    for _ in range(100):
        ik.solve(np.array([*rng.uniform(-0.2, 0.2, 2), 0.02 * rng.integers(0, 4)]), seed=ready)
    ik_ms = (time.perf_counter() - t0) / 100 * 1000
    ex = ArmExecutor(ws, 4)
    pick_wall, place_wall, sims, errors, render = [], [], [], [], []
    for _ in range(args.pairs):
        state = sample_start(rng, ws, 4, (0.028, 0.044), Task("stack", 4))
        ex.reset(state)
        t = time.perf_counter()
        ex.heightmap(state)
        render.append(time.perf_counter() - t)
        i, j = rng.choice(4, size=2, replace=False)
        t = time.perf_counter()
        out = ex.pick(state, *state.positions[i])
        pick_wall.append(time.perf_counter() - t)
        sims.append((out.info["sim_time"], pick_wall[-1]))
        if not out.succeeded:
            continue
        target = out.state.positions[j] + rng.uniform(-0.005, 0.005, 2)
        if rules.placement_target(out.state, ws, *target) is None:
            continue
        t = time.perf_counter()
        res = ex.place(out.state, *target)
        place_wall.append(time.perf_counter() - t)
        sims.append((res.info["sim_time"], place_wall[-1]))
        if res.succeeded:
            errors.append(res.info["placement_error"])
    sim_t, wall_t = np.array(sims).sum(axis=0)
    report = {
        "ik_solve_ms_from_ready": round(ik_ms, 2),
        "pick_wall_ms_mean": round(1000 * float(np.mean(pick_wall)), 1),
        "place_wall_ms_mean": round(1000 * float(np.mean(place_wall)), 1),
        "sim_over_wall": round(float(sim_t / wall_t), 1),
        "render_ms_mean": round(1000 * float(np.mean(render)), 2),
        "placement_error_mm_mean": round(1000 * float(np.mean(errors)), 2),
        "placement_error_mm_max": round(1000 * float(np.max(errors)), 2),
        "picks": len(pick_wall), "places": len(place_wall),
    }
    print(json.dumps(report, indent=1))
    ex.close()


if __name__ == "__main__":
    main()
