"""The symmetries of the square table: the dihedral group D4 (four rotations, four reflections).

The world rules (:mod:`sim.rules`) and every task's goal depend only on distances between puck
centres, radii and stack levels, and the workspace is a square centred on the image centre, so
a rotation by a multiple of 90 degrees or a reflection of the whole table maps a world state, an
action and its outcome onto a world state, action and outcome of the same task, and the height
map onto the transformed height map (pixel centres map onto pixel centres).
``tests/test_symmetry.py`` checks this on random states. It is what lets a classifier of
(state, action) blocks learn from transformed copies of its data (``TrainConfig.augment``).

Element ``k`` in ``range(8)`` (:data:`D4`): first a reflection of the columns when ``k >= 4``,
then ``k % 4`` counter-clockwise quarter turns of the image, as ``np.flip(a, -1)`` then
``np.rot90(a, k % 4)``. In pixel indices one quarter turn sends (row, col) to
(R - 1 - col, row); a reflection sends (row, col) to (row, R - 1 - col).
"""

from __future__ import annotations

import numpy as np

from sim.errors import UsageError
from sim.state import WorldState
from sim.workspace import Workspace

D4: tuple[int, ...] = tuple(range(8))
"""The eight elements: 0-3 rotations by 0, 90, 180, 270 degrees; 4-7 the same after a reflection."""


def decompose(k: int) -> tuple[bool, int]:
    """``(reflect the columns first, counter-clockwise quarter turns)`` of element ``k``."""
    if k not in D4:
        raise UsageError(f"a D4 element is an integer in 0..7, got {k!r}")
    return k >= 4, k % 4


def inverse(k: int) -> int:
    """The element that undoes ``k``."""
    reflect, turns = decompose(k)
    return k if reflect else (4 - turns) % 4  # a reflection (with its turns) is its own inverse


def transform_image(image: np.ndarray, k: int) -> np.ndarray:
    """``image`` (..., R, R) under element ``k`` (a view where numpy allows)."""
    reflect, turns = decompose(k)
    if image.shape[-1] != image.shape[-2]:
        raise UsageError(f"D4 acts on square images, got shape {image.shape}")
    out = np.flip(image, -1) if reflect else image
    return np.rot90(out, turns, axes=(-2, -1))


def transform_pixel(row: np.ndarray | float, col: np.ndarray | float, k: int,
                    resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Where pixel (``row``, ``col``) of an R x R image lands under ``k``; fractional pixels
    (the coordinates of :meth:`Workspace.world_to_pixel`) allowed."""
    reflect, turns = decompose(k)
    r = np.asarray(row, dtype=np.float64)
    c = np.asarray(col, dtype=np.float64)
    last = resolution - 1
    if reflect:
        c = last - c
    for _ in range(turns):
        r, c = last - c, r
    return r, c


def transform_action(action: np.ndarray | int, k: int, resolution: int) -> np.ndarray:
    """Pixel action index ``row * R + col`` under ``k``."""
    a = np.asarray(action, dtype=np.int64)
    r, c = transform_pixel(a // resolution, a % resolution, k, resolution)
    return (np.rint(r) * resolution + np.rint(c)).astype(np.int64)


def transform_point(x: float, y: float, k: int, workspace: Workspace) -> tuple[float, float]:
    """Table point (x, y) [m], world frame, under ``k`` (about the workspace centre)."""
    row, col = workspace.world_to_pixel(x, y)
    r, c = transform_pixel(row, col, k, workspace.resolution)
    tx, ty = workspace.pixel_to_world(r, c)
    return float(tx), float(ty)


def transform_state(state: WorldState, k: int, workspace: Workspace) -> WorldState:
    """``state`` with every puck centre moved by ``k``; radii, stacking and the hand unchanged."""
    out = state.copy()
    for i, (x, y) in enumerate(state.positions):
        out.positions[i] = transform_point(float(x), float(y), k, workspace)
    return out
