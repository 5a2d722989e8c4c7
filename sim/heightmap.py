"""Exact analytic height map of the pucks: the fast path beside the MuJoCo depth render.

A pixel takes the height of the highest puck top whose disc contains the pixel centre, which
is what an orthographic depth ray through that centre sees. ``tests/test_heightmap.py`` holds
it to the MuJoCo render on random scenes (within 1 mm away from puck edges).
"""

from __future__ import annotations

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


def puck_box(state: WorldState, workspace: Workspace, i: int) -> tuple[int, int, int, int]:
    """Pixel box (row0, row1, col0, col1), end-exclusive and clipped, that holds puck ``i``'s disc."""
    res = workspace.resolution
    x, y = state.positions[i]
    row_c, col_c = workspace.world_to_pixel(x, y)
    span = state.radii[i] / workspace.pixel_size
    r0, r1 = max(int(np.floor(row_c - span)), 0), min(int(np.ceil(row_c + span)) + 1, res)
    c0, c1 = max(int(np.floor(col_c - span)), 0), min(int(np.ceil(col_c + span)) + 1, res)
    return r0, r1, c0, c1


def repaint(
    state: WorldState,
    workspace: Workspace,
    heights: np.ndarray,
    top: np.ndarray,
    box: tuple[int, int, int, int],
) -> None:
    """Redraw the pixels of ``box`` (row0, row1, col0, col1) in place from ``state``.

    After a pick or a place only the moved puck's box changes, so the env repaints just that.
    """
    b0, b1, d0, d1 = box
    heights[b0:b1, d0:d1] = 0.0
    top[b0:b1, d0:d1] = -1
    # Paint bottom-up so that higher pucks overwrite lower ones.
    for i in np.argsort(state.levels, kind="stable"):
        if state.levels[i] < 0:
            continue
        r0, r1, c0, c1 = puck_box(state, workspace, i)
        r0, r1, c0, c1 = max(r0, b0), min(r1, b1), max(c0, d0), min(c1, d1)
        if r0 >= r1 or c0 >= c1:
            continue
        row_c, col_c = workspace.world_to_pixel(*state.positions[i])
        span = state.radii[i] / workspace.pixel_size
        rows = np.arange(r0, r1, dtype=np.float64)[:, None] - row_c
        cols = np.arange(c0, c1, dtype=np.float64)[None, :] - col_c
        inside = rows * rows + cols * cols <= span * span
        heights[r0:r1, c0:c1][inside] = np.float32((state.levels[i] + 1) * state.puck_height)
        top[r0:r1, c0:c1][inside] = i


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
