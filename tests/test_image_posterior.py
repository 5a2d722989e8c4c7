"""sim.image_posterior: every draw renders the observation it was drawn for and obeys the world
rules; the held radius is redrawn from its prior and decides placements the image does not."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sim import rules
from sim.heightmap import rasterize
from sim.image_posterior import posterior_draws
from sim.state import WorldState
from sim.tasks import COMPONENT_GAP, Task, sample_start
from sim.workspace import Workspace

RADII = (0.028, 0.044)


def _scene(seed: int, moves: int, ws: Workspace) -> WorldState:
    """A start state of 3 pucks after ``moves`` picks and places near the pucks (stacks, holding)."""
    rng = np.random.default_rng(seed)
    state = sample_start(rng, ws, 3, RADII, Task("stack", 3))
    for _ in range(moves):
        i = int(rng.integers(3))
        x, y = state.positions[i] + rng.normal(0, 0.01, 2)
        state, _ = rules.apply(state, ws, float(x), float(y))
    return state


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 6), st.sampled_from([56, 112]), st.booleans())
def test_every_draw_renders_the_same_height_map_and_obeys_the_rules(seed, moves, res, visible) -> None:
    ws = Workspace(resolution=res)
    state = _scene(seed, moves, ws)
    image = rasterize(state, ws)[0]
    for draw in posterior_draws(state, ws, RADII, np.random.default_rng(seed), 4, visible=visible):
        assert np.array_equal(rasterize(draw, ws)[0], image)
        assert draw.held == state.held
        assert np.array_equal(draw.support, state.support) and np.array_equal(draw.levels, state.levels)
        rules.check_invariants(draw, ws)
        for i in np.flatnonzero(draw.levels > 0):  # stacked pucks as stable as a placement leaves them
            below = int(draw.support[i])
            assert np.hypot(*(draw.positions[i] - draw.positions[below])) \
                <= draw.radii[below] - rules.STABILITY_MARGIN + 1e-12
        assert np.all((RADII[0] <= draw.radii) & (draw.radii <= RADII[1]))
        if not visible:
            shown = draw.levels >= 0
            assert np.array_equal(draw.positions[shown], state.positions[shown])
            assert np.array_equal(draw.radii[shown], state.radii[shown])


def test_visible_pucks_move_within_their_pixels() -> None:
    ws = Workspace(resolution=56)
    state = _scene(3, 0, ws)
    draws = list(posterior_draws(state, ws, RADII, np.random.default_rng(0), 8))
    moved = [np.abs(d.positions - state.positions).max() for d in draws]
    assert max(moved) > 0.0  # the walk accepts moves ...
    assert max(moved) < 2 * ws.pixel_size  # ... that stay within the pixels the pucks cover
    assert len({d.positions.tobytes() for d in draws}) > 1


def test_the_held_radius_decides_a_placement_the_image_does_not_show() -> None:
    """Holding a puck beside one table puck: whether a placement at some distance joins the two
    into a component (Task("component", 2)) depends on the held radius, which every draw takes
    from the prior, so the draws of one observation disagree on that action's outcome."""
    ws = Workspace(resolution=56)
    table = WorldState.on_table(np.array([[0.0, 0.0], [0.15, 0.15]]), np.array([0.035, 0.03]))
    holding, ok = rules.pick(table, 0.15, 0.15)
    assert ok and holding.held == 1
    x = 0.035 + COMPONENT_GAP + 0.036  # within the gap for a held radius >= 0.036 m only
    component = Task("component", 2)
    joined = []
    for draw in posterior_draws(holding, ws, RADII, np.random.default_rng(0), 32):
        placed, ok = rules.place(draw, ws, x, 0.0)
        assert ok  # on the table either way
        joined.append(component.is_goal(placed))
    assert any(joined) and not all(joined)
    assert not component.is_goal(rules.place(holding, ws, x, 0.0)[0])  # the true radius, 0.03 m


def test_bad_arguments_are_refused_by_value() -> None:
    ws = Workspace(resolution=56)
    state = _scene(0, 0, ws)
    with pytest.raises(ValueError, match="radius_range"):
        next(posterior_draws(state, ws, (0.05, 0.01), np.random.default_rng(0), 1))
    with pytest.raises(ValueError, match="draws"):
        next(posterior_draws(state, ws, RADII, np.random.default_rng(0), -1))
