"""World states that the top-down height map and the hand flag cannot tell apart.

An observation (height map, holding) leaves two things of the world state unknown:

- the held puck's radius: a held puck is not in the image. Radii are drawn independently and
  uniformly from the env's range at reset, so given the image the held radius is still uniform
  over that range;
- where within a pixel each visible puck's centre and rim lie: a pixel shows a puck when its
  centre lies in the puck's disc (:mod:`sim.heightmap`), so every (x, y, r) that covers the same
  pixel centres renders the same map.

:func:`posterior_draws` samples world states consistent with an observation: the held radius
from its prior exactly, the visible pucks by a Metropolis walk under a uniform prior that accepts
a move only when the height map is unchanged and the state obeys the world rules. Labelling each
draw with the world rules gives, pixel by pixel, how sure any classifier of the observation can
be of an action's outcome: the ceiling of g's input (``benchmarks/g_accuracy.py``,
``--image-ceiling``).

The uniform prior is exact for pucks never moved since the reset; a placed puck's centre is an
action point (a pixel centre), which the walk does not assume, so for scenes with placed pucks the
draws are wider than the true posterior.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from sim import rules
from sim.heightmap import rasterize
from sim.state import NOT_HELD, ON_TABLE, WorldState
from sim.workspace import Workspace


def obeys_world_rules(state: WorldState, workspace: Workspace, margin: float = rules.STABILITY_MARGIN) -> bool:
    """The world rules' invariants, with a stacked puck's centre ``margin`` [m] inside every rim
    below it (as :func:`sim.rules.place` requires of a placement)."""
    try:
        rules.check_invariants(state, workspace)
    except AssertionError:
        return False
    for i in np.flatnonzero(state.levels > 0):
        below = int(state.support[i])
        while below != ON_TABLE:
            if np.hypot(*(state.positions[i] - state.positions[below])) > state.radii[below] - margin:
                return False
            below = int(state.support[below])
    return True


def posterior_draws(state: WorldState, workspace: Workspace, radius_range: tuple[float, float],
                    rng: np.random.Generator, draws: int, *, visible: bool = True, step: float = 0.25,
                    sweeps: int = 3, tries: int = 10) -> Iterator[WorldState]:
    """``draws`` world states with ``state``'s height map and hand flag.

    Args:
        state: the true world state (a valid one).
        workspace: its workspace (pixel size, bounds).
        radius_range: (min, max) puck radius [m], the env's prior.
        rng: the draws' random source.
        draws: how many states to yield.
        visible: also move the visible pucks within their pixels (False: only the held radius is
            redrawn, every visible puck exact).
        step: the walk's proposal half-width, in pixels, for a centre coordinate and the radius.
        sweeps: walk sweeps over the visible pucks before the first draw and between two draws.
        tries: proposals per puck and sweep (the first accepted one is kept).
    """
    lo, hi = radius_range
    if not 0 < lo <= hi:
        raise ValueError(f"radius_range must satisfy 0 < min <= max, got {radius_range!r} m")
    if draws < 0:
        raise ValueError(f"draws must be >= 0, got {draws!r}")
    image = rasterize(state, workspace)[0]
    scale = step * workspace.pixel_size
    current = state.copy()
    shown = np.flatnonzero(current.levels >= 0) if visible else np.zeros(0, np.int64)

    def walk() -> None:
        nonlocal current
        for _ in range(sweeps):
            for i in shown:
                for _ in range(tries):
                    moved = current.copy()
                    moved.positions[i] += rng.uniform(-scale, scale, 2)
                    moved.radii[i] += rng.uniform(-scale, scale)
                    if lo <= moved.radii[i] <= hi and obeys_world_rules(moved, workspace) \
                            and np.array_equal(rasterize(moved, workspace)[0], image):
                        current = moved
                        break

    for k in range(draws):
        if shown.size:
            walk()
        out = current.copy()
        if out.held != NOT_HELD:
            out.radii[out.held] = rng.uniform(lo, hi)
        yield out
