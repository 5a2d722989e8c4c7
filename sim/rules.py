"""The world rules, implemented once and shared by every executor.

- pick at p: the puck whose top face is the highest surface at p is taken if nothing rests on
  it; on the bare table, or on the exposed rim of a puck that carries another: no-op.
- place at p holding a puck of radius r: the footprint disc (p, r) must lie inside the
  workspace. If it touches no puck, the puck goes on the table at p. If p lies on the top disc
  of a stack, the placement is stable and the footprint collides with no puck at the new
  puck's level or above, it goes on top of that stack at p. Stable means p lies at least
  ``STABILITY_MARGIN`` (2 mm) inside the rim of every puck under it: a puck balanced on the
  very rim is a knife-edge equilibrium that physics tips over (the arm executor's agreement
  test found it). Anything else is a no-op.

A no-op returns the input state unchanged (the same object) and ``False``.

Each rule comes in two forms, one per cost regime: a scalar form for one point (every env step:
plain float loops over a handful of pucks, several times faster than numpy's per-call overhead)
and a map form for many points at once (:func:`pick_targets`, :func:`placement_targets`: every
pixel of a state, as the reference partition and the image ceiling label them, where numpy over
all points is many times faster than the scalar loop; ``benchmarks/rule_maps.py``). The two are
held to the same answer on every pixel of random states by a property test
(``tests/test_rule_maps.py``).
"""

from __future__ import annotations

import numpy as np

from sim.errors import UsageError
from sim.state import NOT_HELD, ON_TABLE, WorldState
from sim.workspace import Workspace

STABILITY_MARGIN = 0.002
"""How far inside the rim of every puck below a placed puck's centre must lie [m]."""

NO_PLACE = -2
"""What :func:`placement_targets` returns for a place that is a no-op (``None`` in the scalar form)."""


# The rules run on every env step for a handful of pucks, where plain float loops beat numpy's
# per-call overhead several times over; hence lists rather than array expressions.


def _surface(positions: list, radii: list, levels: list, x: float, y: float) -> int:
    best, best_level = -1, -1
    for i, ((px, py), r, level) in enumerate(zip(positions, radii, levels)):
        if level > best_level:
            dx, dy = px - x, py - y
            if dx * dx + dy * dy <= r * r:
                best, best_level = i, level
    return best


def surface_puck_at(state: WorldState, x: float, y: float) -> int:
    """Index of the puck whose top face is the highest surface at (x, y) [m], or -1 (table)."""
    return _surface(state.positions.tolist(), state.radii.tolist(), state.levels.tolist(), x, y)


def can_pick(state: WorldState, x: float, y: float) -> int:
    """The puck a pick at (x, y) would take, or -1 when the pick is a no-op."""
    if state.held != NOT_HELD:
        raise UsageError("pick while holding a puck")
    top = surface_puck_at(state, x, y)
    if top < 0 or top in state.support.tolist():
        return -1
    return top


def placement_target(state: WorldState, workspace: Workspace, x: float, y: float,
                     margin: float = STABILITY_MARGIN) -> int | None:
    """Where a place at (x, y) would put the held puck.

    ``margin`` [m] is how far inside every rim below the centre must lie (the original's plain
    radius test is 0). Returns ``ON_TABLE`` (-1) for the table, the index of the supporting puck
    for a stack, or ``None`` when the place is a no-op.
    """
    held = state.held
    if held == NOT_HELD:
        raise UsageError("place with an empty hand")
    positions, radii = state.positions.tolist(), state.radii.tolist()
    levels, support = state.levels.tolist(), state.support.tolist()
    r = radii[held]
    if not workspace.contains_disc(x, y, r):
        return None
    d2 = [(px - x) ** 2 + (py - y) ** 2 for px, py in positions]
    touching = [i for i in range(len(radii)) if levels[i] >= 0 and d2[i] < (radii[i] + r) ** 2]
    if not touching:
        return ON_TABLE
    top = _surface(positions, radii, levels, x, y)
    if top < 0 or top in support:
        return None
    new_level = levels[top] + 1
    if any(levels[i] >= new_level for i in touching):
        return None
    below = top
    while below != ON_TABLE:
        if d2[below] > (radii[below] - margin) ** 2:
            return None
        below = support[below]
    return top


def _points(xy: np.ndarray) -> np.ndarray:
    points = np.asarray(xy, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise UsageError(f"points must be an (N, 2) array of (x, y) [m], got shape {points.shape}")
    return points


def _surface_map(state: WorldState, d2: np.ndarray) -> np.ndarray:
    """:func:`_surface` for every point: ``d2`` (N, n) squared distances to the puck centres."""
    covers = (d2 <= state.radii ** 2) & (state.levels >= 0)
    score = np.where(covers, state.levels, -1)
    top = np.argmax(score, axis=1)  # the first of the highest, as the scalar form's strict ">"
    return np.where(np.take_along_axis(score, top[:, None], axis=1)[:, 0] >= 0, top, -1)


def _squared_distances(state: WorldState, points: np.ndarray) -> np.ndarray:
    dx = state.positions[None, :, 0] - points[:, 0:1]
    dy = state.positions[None, :, 1] - points[:, 1:2]
    return dx * dx + dy * dy


def _carries(state: WorldState) -> np.ndarray:
    """(n + 1,) whether each puck carries another; the last entry, False, is the table (-1)."""
    carries = np.zeros(state.num_pucks + 1, dtype=bool)
    carries[state.support[state.support >= 0]] = True
    return carries


def pick_targets(state: WorldState, xy: np.ndarray) -> np.ndarray:
    """:func:`can_pick` at every point of ``xy`` ((N, 2) table points [m]): (N,) puck indices, -1
    where the pick is a no-op."""
    if state.held != NOT_HELD:
        raise UsageError("pick while holding a puck")
    points = _points(xy)
    top = _surface_map(state, _squared_distances(state, points))
    return np.where(_carries(state)[top], -1, top)


def placement_targets(state: WorldState, workspace: Workspace, xy: np.ndarray,
                      margin: float = STABILITY_MARGIN) -> np.ndarray:
    """:func:`placement_target` at every point of ``xy`` ((N, 2) table points [m]): (N,) of
    ``ON_TABLE`` (-1), the supporting puck's index, or ``NO_PLACE`` (-2) for a no-op."""
    held = state.held
    if held == NOT_HELD:
        raise UsageError("place with an empty hand")
    points = _points(xy)
    n = state.num_pucks
    radii, levels, support = state.radii, state.levels, state.support
    r = radii[held]
    half = workspace.size / 2
    inside = ((np.abs(points[:, 0] - workspace.center[0]) + r <= half + 1e-12)
              & (np.abs(points[:, 1] - workspace.center[1]) + r <= half + 1e-12))
    d2 = _squared_distances(state, points)
    touching = (levels >= 0) & (d2 < (radii + r) ** 2)
    top = _surface_map(state, d2)
    new_level = levels[top] + 1  # unused where top is -1
    blocked = (touching & (levels[None, :] >= new_level[:, None])).any(axis=1)
    stable = np.ones(len(points), dtype=bool)
    below = top.copy()
    rows = np.arange(len(points))
    for _ in range(n):  # down the stack under ``top``: at most n pucks
        active = below >= 0
        if not active.any():
            break
        at = np.where(active, below, 0)
        stable &= ~active | (d2[rows, at] <= (radii[at] - margin) ** 2)
        below = np.where(active, support[at], -1)
    on_stack = (top >= 0) & ~_carries(state)[top] & ~blocked & stable
    out = np.where(touching.any(axis=1), np.where(on_stack, top, NO_PLACE), ON_TABLE)
    return np.where(inside, out, NO_PLACE)


def pick(state: WorldState, x: float, y: float) -> tuple[WorldState, bool]:
    """Apply a pick at table point (x, y) [m]; returns (new state, succeeded)."""
    target = can_pick(state, x, y)
    if target < 0:
        return state, False
    new = state.copy()
    new.held = target
    new.support[target] = ON_TABLE
    new.levels[target] = -1
    return new, True


def place(state: WorldState, workspace: Workspace, x: float, y: float,
          margin: float = STABILITY_MARGIN) -> tuple[WorldState, bool]:
    """Apply a place at table point (x, y) [m]; returns (new state, succeeded)."""
    target = placement_target(state, workspace, x, y, margin)
    if target is None:
        return state, False
    new = state.copy()
    held = new.held
    new.positions[held] = (x, y)
    new.support[held] = target
    new.levels[held] = 0 if target == ON_TABLE else new.levels[target] + 1
    new.held = NOT_HELD
    return new, True


def apply(state: WorldState, workspace: Workspace, x: float, y: float) -> tuple[WorldState, bool]:
    """Pick when the hand is empty, place when it holds a puck."""
    if state.held == NOT_HELD:
        return pick(state, x, y)
    return place(state, workspace, x, y)


def check_invariants(state: WorldState, workspace: Workspace, atol: float = 1e-9) -> None:
    """Raise ``AssertionError`` if the state breaks a world rule (used by tests and executors)."""
    n = state.num_pucks
    held = state.held
    assert held == NOT_HELD or 0 <= held < n, f"held index {held} out of range"
    assert int((state.levels < 0).sum()) == int(held != NOT_HELD), "levels disagree with held"
    for i in range(n):
        if i == held:
            assert state.support[i] == ON_TABLE and state.levels[i] == -1
            continue
        s = int(state.support[i])
        if s == ON_TABLE:
            assert state.levels[i] == 0, f"puck {i} on the table at level {state.levels[i]}"
        else:
            assert s != held and state.levels[i] == state.levels[s] + 1, f"puck {i} badly supported"
            assert np.sum(state.support == s) == 1, f"puck {s} carries two pucks"
            dist = np.hypot(*(state.positions[i] - state.positions[s]))
            assert dist <= state.radii[s] + atol, f"puck {i} overhangs puck {s}"
        assert workspace.contains_disc(*state.positions[i], state.radii[i]), f"puck {i} outside"
    present = np.flatnonzero(state.levels >= 0)
    for a in present:
        for b in present:
            if a < b and state.levels[a] == state.levels[b]:
                dist = np.hypot(*(state.positions[a] - state.positions[b]))
                assert dist >= state.radii[a] + state.radii[b] - atol, f"pucks {a} and {b} overlap"
