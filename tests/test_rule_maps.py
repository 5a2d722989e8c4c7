"""The map forms of the world rules give the scalar forms' answer at every point."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from sim import rules
from sim.errors import UsageError
from sim.state import NOT_HELD, WorldState
from sim.tasks import Task, sample_start
from sim.workspace import Workspace

WS = Workspace(resolution=56)


def reached_state(seed: int, n: int, moves: list[tuple[int, float, float]]) -> WorldState:
    """A state the rules reach from a random start by picks and places aimed near pucks."""
    rng = np.random.default_rng(seed)
    state = sample_start(rng, WS, n, (0.028, 0.044), Task("stack", n))
    for puck, dx, dy in moves:
        i = puck % n
        x, y = state.positions[i] + np.array([dx, dy]) * 1.3 * state.radii[i]
        state, _ = rules.apply(state, WS, float(x), float(y))
    return state


def probe_points(state: WorldState, rng: np.random.Generator) -> np.ndarray:
    """Every pixel centre, and points on and just inside every rim and margin, where the rules'
    comparisons are closest to a tie."""
    x, y = WS.pixel_centers()
    points = [np.stack([x.ravel(), y.ravel()], axis=1)]
    angles = rng.uniform(0, 2 * np.pi, size=16)
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for p, r in zip(state.positions, state.radii):
        for dist in (r, r - rules.STABILITY_MARGIN, np.nextafter(r, 0), r + 0.03):
            points.append(p + dist * unit)
    return np.concatenate(points)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6), st.integers(2, 5),
       st.lists(st.tuples(st.integers(0, 4), st.floats(-1, 1), st.floats(-1, 1)), min_size=0, max_size=30),
       st.sampled_from([0.0, rules.STABILITY_MARGIN, 0.01]))
def test_rule_maps_agree_with_the_scalar_rules(seed, n, moves, margin):
    state = reached_state(seed, n, moves)
    points = probe_points(state, np.random.default_rng(seed))
    if state.held == NOT_HELD:
        got = rules.pick_targets(state, points)
        want = [rules.can_pick(state, x, y) for x, y in points]
    else:
        got = rules.placement_targets(state, WS, points, margin)
        want = [rules.NO_PLACE if t is None else t
                for t in (rules.placement_target(state, WS, x, y, margin) for x, y in points)]
    assert got.shape == (len(points),)
    np.testing.assert_array_equal(got, np.asarray(want))


def test_rule_maps_see_stacks_and_the_margin():
    # puck 1 on puck 0; puck 2 held; puck 3 apart on the table
    state = WorldState.on_table([[0.0, 0.0], [0.005, 0.0], [0.12, 0.12], [-0.1, 0.0]], [0.04, 0.03, 0.03, 0.03])
    state.support[1], state.levels[1] = 0, 1
    empty = state.copy()
    state.held, state.levels[2] = 2, -1
    points = np.array([[0.005, 0.0],     # on top of puck 1: a stack
                       [0.0325, 0.0],    # 27.5 mm from puck 1's centre: 2.5 mm inside its rim
                       [0.0345, 0.0],    # 1.5 mm inside puck 1's rim: inside the margin, a no-op
                       [0.15, -0.15],    # the bare table, far from every puck
                       [0.21, 0.0]])     # the footprint leaves the workspace
    np.testing.assert_array_equal(rules.placement_targets(state, WS, points),
                                  [1, 1, rules.NO_PLACE, rules.ON_TABLE, rules.NO_PLACE])
    np.testing.assert_array_equal(rules.placement_targets(state, WS, points, margin=0.0)[2], 1)
    # picks: the top of the stack, its base's exposed rim (a no-op), the lone puck, the table
    np.testing.assert_array_equal(
        rules.pick_targets(empty, np.array([[0.005, 0.0], [-0.038, 0.0], [-0.1, 0.0], [0.15, -0.15]])),
        [1, -1, 3, -1])


def test_rule_maps_refuse_bad_points_and_hands():
    state = WorldState.on_table([[0.0, 0.0]], [0.04])
    with pytest.raises(UsageError, match=r"\(N, 2\).*\(3,\)"):
        rules.pick_targets(state, np.zeros(3))
    with pytest.raises(UsageError, match="empty hand"):
        rules.placement_targets(state, WS, np.zeros((1, 2)))
    state.held, state.levels[0] = 0, -1
    with pytest.raises(UsageError, match="holding"):
        rules.pick_targets(state, np.zeros((1, 2)))


def test_rule_maps_benchmark_runs_and_finds_the_forms_agree(tmp_path):
    import json

    from benchmarks import rule_maps

    out = tmp_path / "rule_maps.json"
    rule_maps.main(["--states", "1", "--repeats", "1", "--json", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [(r["resolution"], r["hand"]) for r in rows] == [(56, "empty"), (56, "holding"),
                                                             (112, "empty"), (112, "holding")]
    assert all(r["agree"] and r["map_ms"] > 0 and r["scalar_ms"] > 0 for r in rows)
    with pytest.raises(SystemExit):
        rule_maps.main(["--states", "0"])
