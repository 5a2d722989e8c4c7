"""Exact analytic height map of the pucks: the fast path beside the MuJoCo depth render.

A pixel takes the height of the highest puck top whose disc contains the pixel centre, which
is what an orthographic depth ray through that centre sees. ``tests/test_heightmap.py`` holds
it to the MuJoCo render on random scenes (within 1 mm away from puck edges).
"""

from __future__ import annotations

import math
from functools import lru_cache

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


@lru_cache(maxsize=8)
def _pixel_axes(workspace: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """x of every column centre and y of every row centre [m]."""
    idx = np.arange(workspace.resolution)
    x, _ = workspace.pixel_to_world(0, idx)
    _, y = workspace.pixel_to_world(idx, 0)
    return x, y


@lru_cache(maxsize=8)
def _grid(workspace: Workspace) -> tuple[float, float, float, int]:
    return workspace.x_min, workspace.y_max, workspace.pixel_size, workspace.resolution


def _box(cx: float, cy: float, r: float, workspace: Workspace) -> tuple[int, int, int, int]:
    # Plain float arithmetic (the inverse of Workspace.pixel_to_world): this runs for every
    # puck on every state change.
    x_min, y_max, p, res = _grid(workspace)
    col = (cx - x_min) / p - 0.5
    row = (y_max - cy) / p - 0.5
    span = r / p
    return (max(math.floor(row - span), 0), min(math.ceil(row + span) + 1, res),
            max(math.floor(col - span), 0), min(math.ceil(col + span) + 1, res))


def puck_box(state: WorldState, workspace: Workspace, i: int) -> tuple[int, int, int, int]:
    """Pixel box (row0, row1, col0, col1), end-exclusive and clipped, that holds puck ``i``'s disc."""
    x, y = state.positions[i]
    return _box(float(x), float(y), float(state.radii[i]), workspace)


def repaint(
    state: WorldState,
    workspace: Workspace,
    heights: np.ndarray,
    top: np.ndarray,
    box: tuple[int, int, int, int],
) -> None:
    """Redraw the pixels of ``box`` (row0, row1, col0, col1) in place from ``state``.

    After a pick or a place only the moved puck's box changes, so the env repaints just that.
    A pixel shows a puck when its centre lies in the puck's disc, the same test as the rules'.
    """
    b0, b1, d0, d1 = box
    heights[b0:b1, d0:d1] = 0.0
    top[b0:b1, d0:d1] = -1
    xs, ys = _pixel_axes(workspace)
    levels = state.levels.tolist()
    positions = state.positions.tolist()
    radii = state.radii.tolist()
    # Paint bottom-up so that higher pucks overwrite lower ones.
    for i in sorted((i for i in range(len(levels)) if levels[i] >= 0), key=levels.__getitem__):
        (x, y), r = positions[i], radii[i]
        r0, r1, c0, c1 = _box(x, y, r, workspace)
        r0, r1, c0, c1 = max(r0, b0), min(r1, b1), max(c0, d0), min(c1, d1)
        if r0 >= r1 or c0 >= c1:
            continue
        dx = xs[c0:c1] - x
        dy = ys[r0:r1] - y
        inside = np.add.outer(dy * dy, dx * dx) <= r * r
        np.copyto(heights[r0:r1, c0:c1], (levels[i] + 1) * state.puck_height, where=inside)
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
