"""World state read back from simulated puck poses: which puck rests on which, by geometry."""

from __future__ import annotations

import numpy as np

from sim.errors import PucksError
from sim.state import NOT_HELD, ON_TABLE, WorldState
from sim.workspace import Workspace

TILT_TOLERANCE = np.deg2rad(5.0)
"""A puck tilted more than this [rad] is not resting flat."""
LEVEL_TOLERANCE = 0.004
"""Largest distance [m] of a puck's height from a whole stack level."""


class ReadbackError(PucksError, RuntimeError):
    """The simulated pucks are not in a world-rule configuration (tilted, floating, outside)."""


def read_state(
    positions: np.ndarray,
    quaternions: np.ndarray,
    radii: np.ndarray,
    held: int,
    workspace: Workspace,
    puck_height: float,
) -> WorldState:
    """A :class:`WorldState` from puck poses.

    Args:
        positions: (N, 3) puck centres [m], world frame.
        quaternions: (N, 4) puck orientations (w, x, y, z).
        radii: (N,) radii [m].
        held: index of the puck in the cup, ``NOT_HELD`` if none.
        workspace: the table square.
        puck_height: puck height [m].

    Raises:
        ReadbackError: a puck is tilted, between levels, outside the workspace, or rests on
            nothing below it.
    """
    n = len(radii)
    levels = np.zeros(n, dtype=np.int64)
    support = np.full(n, ON_TABLE, dtype=np.int64)
    xy = positions[:, :2].copy()
    for i in range(n):
        if i == held:
            levels[i] = -1
            continue
        w, qx, qy, _ = quaternions[i]
        up_z = 1 - 2 * (qx * qx + qy * qy)  # world z of the puck's axis
        if up_z < np.cos(TILT_TOLERANCE):
            raise ReadbackError(f"puck {i} is tilted {np.rad2deg(np.arccos(np.clip(up_z, -1, 1))):.1f} deg")
        level_f = (positions[i, 2] - workspace.table_height) / puck_height - 0.5
        level = int(round(level_f))
        if level < 0 or abs(level_f - level) * puck_height > LEVEL_TOLERANCE:
            raise ReadbackError(f"puck {i} at height {positions[i, 2]:.4f} m is between stack levels")
        levels[i] = level
        if not workspace.contains_disc(xy[i, 0], xy[i, 1], radii[i] - 1e-3):
            raise ReadbackError(f"puck {i} at {np.round(xy[i], 4).tolist()} m lies outside the workspace")
    for i in range(n):
        if i == held or levels[i] == 0:
            continue
        below = [j for j in range(n) if j != held and levels[j] == levels[i] - 1]
        dist = np.array([np.hypot(*(xy[i] - xy[j])) for j in below])
        inside = [j for j, dj in zip(below, dist) if dj <= radii[j] + 1e-3]
        if not inside:
            raise ReadbackError(f"puck {i} at level {levels[i]} rests on no puck below its centre")
        support[i] = min(inside, key=lambda j: np.hypot(*(xy[i] - xy[j])))
    return WorldState(xy, np.asarray(radii, dtype=np.float64).copy(), support, levels,
                      held if held is not None else NOT_HELD, puck_height)
