"""Exact analytic height map of the pucks: the fast path beside the MuJoCo depth render.

A pixel takes the height of the highest puck top whose disc contains the pixel centre, which
is what an orthographic depth ray through that centre sees. ``tests/test_heightmap.py`` holds
it to the MuJoCo render on random scenes (within 1 mm away from puck edges).
"""

from __future__ import annotations

import math

import numpy as np

from sim.state import WorldState
from sim.workspace import Workspace


def rasterize(state: WorldState, workspace: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """Height map and top-puck map of ``state``.

    Returns:
        heights: (R, R) float32, metres above the table.
        top: (R, R) int16, index of the puck seen at each pixel, -1 for the table.
    """
    res = workspace.resolution
    heights = np.zeros((res, res), dtype=np.float32)
    top = np.full((res, res), -1, dtype=np.int16)
    repaint(state, workspace, heights, top, (0, res, 0, res))
    return heights, top


def _box(cx: float, cy: float, r: float, x_min: float, y_max: float, p: float, res: int) -> tuple[int, int, int, int]:
    # Plain float arithmetic (the inverse of Workspace.pixel_to_world): this runs for every
    # puck on every state change.
    col = (cx - x_min) / p - 0.5
    row = (y_max - cy) / p - 0.5
    span = r / p
    return (max(math.floor(row - span), 0), min(math.ceil(row + span) + 1, res),
            max(math.floor(col - span), 0), min(math.ceil(col + span) + 1, res))


def puck_box(state: WorldState, workspace: Workspace, i: int) -> tuple[int, int, int, int]:
    """Pixel box (row0, row1, col0, col1), end-exclusive and clipped, that holds puck ``i``'s disc."""
    x, y = state.positions[i]
    return _box(float(x), float(y), float(state.radii[i]), workspace.x_min, workspace.y_max,
                workspace.pixel_size, workspace.resolution)


def repaint(
    state: WorldState,
    workspace: Workspace,
    heights: np.ndarray,
    top: np.ndarray,
    box: tuple[int, int, int, int],
) -> None:
    """Redraw the pixels of ``box`` (row0, row1, col0, col1) in place from ``state``.

    After a pick only the picked puck's box changes, so the env repaints just that.
    """
    b0, b1, d0, d1 = box
    heights[b0:b1, d0:d1] = 0.0
    top[b0:b1, d0:d1] = -1
    levels = state.levels.tolist()
    # Paint bottom-up so that higher pucks overwrite lower ones.
    for i in sorted((i for i in range(len(levels)) if levels[i] >= 0), key=levels.__getitem__):
        paint_puck(state, workspace, heights, top, i, box)


def paint_puck(
    state: WorldState,
    workspace: Workspace,
    heights: np.ndarray,
    top: np.ndarray,
    i: int,
    box: tuple[int, int, int, int] | None = None,
) -> None:
    """Draw puck ``i`` over what is there, clipped to ``box``.

    A pixel shows the puck when its centre lies in the puck's disc, the same test as the
    rules'. A placed puck is the highest surface in its footprint (the rules forbid any
    collision at its level or above), so after a place the env only paints that puck.
    """
    (x, y), r = state.positions[i].tolist(), float(state.radii[i])
    r0, r1, c0, c1 = _box(x, y, r, workspace.x_min, workspace.y_max, workspace.pixel_size, workspace.resolution)
    if box is not None:
        r0, r1, c0, c1 = max(r0, box[0]), min(r1, box[1]), max(c0, box[2]), min(c1, box[3])
    if r0 >= r1 or c0 >= c1:
        return
    xs, ys = workspace.pixel_axes
    dx = xs[c0:c1] - x
    dy = ys[r0:r1] - y
    inside = np.add.outer(dy * dy, dx * dx) <= r * r
    np.copyto(heights[r0:r1, c0:c1], (int(state.levels[i]) + 1) * state.puck_height, where=inside)
    np.copyto(top[r0:r1, c0:c1], i, where=inside)


def edge_mask(state: WorldState, workspace: Workspace, margin_px: float = 1.0) -> np.ndarray:
    """(R, R) bool, True for pixels within ``margin_px`` pixels of any puck's rim."""
    xs, ys = workspace.pixel_centers()
    mask = np.zeros(xs.shape, dtype=bool)
    band = margin_px * workspace.pixel_size
    for i in range(state.num_pucks):
        if state.levels[i] < 0:
            continue
        d = np.hypot(xs - state.positions[i, 0], ys - state.positions[i, 1])
        mask |= np.abs(d - state.radii[i]) <= band
    return mask
