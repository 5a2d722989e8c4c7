"""MuJoCo scene of the puck world, composed with MjSpec from the MJCF files in ``assets/``.

The scene holds a table sized to the workspace, the top-down orthographic depth camera
``overhead`` that covers exactly the workspace, and N pucks on free joints named
``puck{i}/joint``. Other executors (the UR5) add their models to the same spec before it is
compiled, so there is one scene description.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)
import numpy as np  # noqa: E402

from sim.state import WorldState  # noqa: E402
from sim.workspace import PUCK_HEIGHT, Workspace  # noqa: E402

ASSETS = Path(__file__).resolve().parent.parent / "assets"
CAMERA = "overhead"
CAMERA_HEIGHT = 1.0
"""Camera height above the table top [m]."""
TABLE_MARGIN = 0.3
"""Table extends this far beyond the workspace on each side [m]."""
HIDDEN_Z = -2.0
"""Where a puck that is out of play waits (below the floor) [m]."""

PUCK_COLOURS = np.array(
    [[0.85, 0.2, 0.2, 1], [0.2, 0.45, 0.85, 1], [0.25, 0.7, 0.3, 1], [0.9, 0.75, 0.15, 1],
     [0.6, 0.3, 0.75, 1], [0.95, 0.5, 0.1, 1], [0.2, 0.75, 0.75, 1], [0.5, 0.5, 0.5, 1]]
)


def build_spec(workspace: Workspace, num_pucks: int, max_radius: float = 0.044) -> mujoco.MjSpec:
    """The puck-world MjSpec: table, camera and ``num_pucks`` pucks (not yet compiled)."""
    spec = mujoco.MjSpec.from_file(str(ASSETS / "puck_world.xml"))
    cx, cy = workspace.center
    top = workspace.table_height
    half = workspace.size / 2 + TABLE_MARGIN
    table = spec.geom("table_top")
    table.size = [half, half, 0.375]
    table.pos = [0.0, 0.0, -0.375]
    spec.body("table").pos = [cx, cy, top]
    camera = spec.camera(CAMERA)
    camera.pos = [cx, cy, top + CAMERA_HEIGHT]
    camera.fovy = workspace.size
    for i in range(num_pucks):
        puck = mujoco.MjSpec.from_file(str(ASSETS / "puck.xml"))
        puck.geom("geom").size = [max_radius, PUCK_HEIGHT / 2, 0]
        puck.geom("geom").rgba = PUCK_COLOURS[i % len(PUCK_COLOURS)]
        frame = spec.worldbody.add_frame()
        frame.pos = [cx + 0.1 * i, cy, HIDDEN_Z - 0.1 * i]
        spec.attach(puck, prefix=f"puck{i}/", frame=frame)
    return spec


class PuckScene:
    """A compiled puck-world model with its data and a depth renderer.

    Args:
        workspace: the table square the camera covers.
        num_pucks: number of pucks in the scene.
        customize: called with the spec before compilation (the UR5 executor adds the arm).
    """

    def __init__(
        self,
        workspace: Workspace,
        num_pucks: int,
        customize: Callable[[mujoco.MjSpec], None] | None = None,
    ) -> None:
        self.workspace = workspace
        self.num_pucks = num_pucks
        self.spec = build_spec(workspace, num_pucks)
        if customize is not None:
            customize(self.spec)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
        self.puck_geoms = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"puck{i}/geom") for i in range(num_pucks)]
        )
        joints = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"puck{i}/joint") for i in range(num_pucks)]
        self.puck_qpos = np.array([self.model.jnt_qposadr[j] for j in joints])
        self.puck_qvel = np.array([self.model.jnt_dofadr[j] for j in joints])
        self._depth: mujoco.Renderer | None = None
        self._rgb: dict[tuple[int, int], mujoco.Renderer] = {}
        mujoco.mj_forward(self.model, self.data)

    def set_radii(self, radii: np.ndarray) -> None:
        """Resize the puck cylinders to ``radii`` [m] (bounding spheres follow)."""
        for g, r in zip(self.puck_geoms, radii):
            self.model.geom_size[g, 0] = r
            self.model.geom_rbound[g] = float(np.hypot(r, PUCK_HEIGHT / 2))

    def set_pucks(self, state: WorldState) -> None:
        """Put every puck at its pose in ``state`` at rest; a held puck is hidden."""
        self.set_radii(state.radii)
        for i in range(state.num_pucks):
            adr = self.puck_qpos[i]
            if i == state.held:
                pos = [self.workspace.center[0] + 0.1 * i, self.workspace.center[1], HIDDEN_Z - 0.1 * i]
            else:
                x, y = state.positions[i]
                pos = [x, y, self.workspace.table_height + (state.levels[i] + 0.5) * state.puck_height]
            self.data.qpos[adr : adr + 3] = pos
            self.data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0]
            self.data.qvel[self.puck_qvel[i] : self.puck_qvel[i] + 6] = 0
        mujoco.mj_forward(self.model, self.data)

    def puck_positions(self) -> np.ndarray:
        """(N, 3) puck centres [m], world frame, from the simulation."""
        return np.stack([self.data.qpos[a : a + 3] for a in self.puck_qpos])

    def puck_quaternions(self) -> np.ndarray:
        """(N, 4) puck orientations (w, x, y, z), world frame."""
        return np.stack([self.data.qpos[a + 3 : a + 7] for a in self.puck_qpos])

    def render_heightmap(self) -> np.ndarray:
        """(R, R) float32 heights above the table [m] from MuJoCo's depth buffer."""
        res = self.workspace.resolution
        if self._depth is None:
            self._depth = mujoco.Renderer(self.model, res, res)
            self._depth.enable_depth_rendering()
        self._depth.update_scene(self.data, camera=self.camera_id)
        depth = self._depth.render()
        return np.maximum(CAMERA_HEIGHT - depth, 0.0).astype(np.float32)

    def render_rgb(self, height: int = 224, width: int = 224, camera: str | int | None = None) -> np.ndarray:
        """(H, W, 3) uint8 colour picture from ``camera`` (default: the overhead camera)."""
        key = (height, width)
        if key not in self._rgb:
            self._rgb[key] = mujoco.Renderer(self.model, height, width)
        renderer = self._rgb[key]
        renderer.update_scene(self.data, camera=self.camera_id if camera is None else camera)
        return renderer.render().copy()

    def close(self) -> None:
        for r in [self._depth, *self._rgb.values()]:
            if r is not None:
                r.close()
        self._depth, self._rgb = None, {}
