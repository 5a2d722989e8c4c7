"""Renders the README picture: the UR5 above a stack task, and the height map it observes.

    python -m scripts.picture --out assets/pictures/scene.png --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import sim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402

from agents.scripted import scripted_point  # noqa: E402
from sim.atomic import atomic_path  # noqa: E402
from sim.seeding import make_rng  # noqa: E402
from sim.tasks import Task, sample_start  # noqa: E402
from sim.workspace import Workspace  # noqa: E402
from skills.arm_executor import ArmExecutor  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("assets/pictures/scene.png"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ws, task, rng = Workspace(), Task("stack", 3), make_rng(args.seed)
    executor = ArmExecutor(ws, 3)
    state = sample_start(rng, ws, 3, (0.028, 0.044), task)
    executor.reset(state)
    for _ in range(3):  # pick, place, pick: the arm ends holding a puck above the table
        state = executor.execute(state, *scripted_point(state, task, ws, rng)).state
    heights = executor.heightmap(state)
    model, data = executor.arm.model, executor.arm.data
    renderer = mujoco.Renderer(model, 480, 640)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = [0.0, -0.15, 0.15]
    camera.distance, camera.azimuth, camera.elevation = 1.5, 35.0, -30.0
    renderer.update_scene(data, camera=camera)
    rgb = renderer.render()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.5, 1]})
    axes[0].imshow(rgb)
    axes[0].set_title("UR5 with suction cup (MuJoCo), holding a puck")
    im = axes[1].imshow(heights * 100, cmap="viridis")
    axes[1].set_title("observation: 112 x 112 height map [cm]")
    fig.colorbar(im, ax=axes[1], fraction=0.046)
    for ax in axes:
        ax.set_xticks([]), ax.set_yticks([])
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    executor.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
