"""The analytic height map against MuJoCo's depth render, and the pixel <-> world mapping."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sim import rules
from sim.heightmap import edge_mask, rasterize
from sim.scene import PuckScene
from sim.state import WorldState
from sim.tasks import Task, sample_start
from sim.workspace import PUCK_HEIGHT, Workspace

WS = Workspace()


@pytest.fixture(scope="module")
def scene():
    s = PuckScene(WS, 4)
    yield s
    s.close()


def test_known_puck_at_known_pixels(scene):
    # A puck of radius 0.03 m centred on pixel (40, 70), carrying a second puck of radius 0.02 m.
    x, y = WS.pixel_to_world(40, 70)
    state = WorldState.on_table([[x, y], [0.15, 0.15], [-0.15, -0.15], [0.15, -0.15]], [0.03, 0.02, 0.03, 0.03])
    state, ok = rules.pick(state, 0.15, 0.15)
    assert ok
    state, ok = rules.place(state, WS, float(x), float(y))
    assert ok
    scene.set_pucks(state)
    rendered = scene.render_heightmap()
    assert abs(rendered[40, 70] - 2 * PUCK_HEIGHT) < 1e-3
    # 6 px from the centre (2.4 cm) lies on the lower puck only, 9 px (3.6 cm) on the table
    assert abs(rendered[40, 76] - PUCK_HEIGHT) < 1e-3
    assert abs(rendered[40, 79]) < 1e-3
    analytic, top = rasterize(state, WS)
    assert top[40, 70] == 1 and top[40, 76] == 0 and top[40, 79] == -1


def test_mujoco_and_analytic_agree_on_random_scenes(scene):
    rng = np.random.default_rng(0)
    task = Task("stack", 4)
    for _ in range(25):
        state = sample_start(rng, WS, 4, (0.028, 0.044), task)
        for _ in range(int(rng.integers(0, 8))):
            i = int(rng.integers(4))
            x, y = state.positions[i] + rng.normal(0, 0.01, 2)
            state, _ = rules.apply(state, WS, x, y)
        scene.set_pucks(state)
        rendered = scene.render_heightmap()
        analytic, _ = rasterize(state, WS)
        away = ~edge_mask(state, WS, margin_px=1.0)
        assert np.abs(rendered - analytic)[away].max() < 1e-3


@given(st.floats(0, 111), st.floats(0, 111), st.integers(4, 256), st.floats(0.05, 2.0))
def test_pixel_world_round_trip(row, col, res, size):
    ws = Workspace(size=size, resolution=res)
    row, col = row * (res - 1) / 111, col * (res - 1) / 111
    x, y = ws.pixel_to_world(row, col)
    r2, c2 = ws.world_to_pixel(x, y)
    assert abs(r2 - row) < 1e-9 and abs(c2 - col) < 1e-9
    ri, ci = int(round(row)), int(round(col))
    xi, yi = ws.pixel_to_world(ri, ci)
    assert ws.world_to_pixel_index(float(xi), float(yi)) == (ri, ci)


def test_pixel_axes():
    # rows run along -y, columns along +x, pixel (0, 0) at the (x_min, y_max) corner
    x0, y0 = WS.pixel_to_world(0, 0)
    x1, _ = WS.pixel_to_world(0, 1)
    _, y1 = WS.pixel_to_world(1, 0)
    assert x1 > x0 and y1 < y0
    assert abs(x0 - (-0.224 + 0.002)) < 1e-12 and abs(y0 - (0.224 - 0.002)) < 1e-12


@pytest.mark.parametrize("env_id", ["pucks/Stack-v0", "pucks/TwoStacks-v0", "pucks/Stairs-v0"])
def test_incremental_repaint_equals_full_rasterisation(env_id):
    import gymnasium as gym

    import envs  # noqa: F401  (registers the gymnasium ids)
    from agents.scripted import scripted_action

    env = gym.make(env_id).unwrapped
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for i in range(1500):
        action = scripted_action(env, rng) if i % 3 == 0 else int(rng.integers(env.action_space.n))
        obs, _, term, trunc, _ = env.step(action)
        full, _ = rasterize(env.state, env.workspace)
        assert np.array_equal(obs["heightmap"], full)
        if term or trunc:
            env.reset()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6))
def test_top_map_is_the_pick_rule(seed):
    # The env answers bare-table picks from the top-puck map; it must equal the rule everywhere.
    rng = np.random.default_rng(seed)
    state = sample_start(rng, WS, 4, (0.028, 0.044), Task("stack", 4))
    for _ in range(6):
        i = int(rng.integers(4))
        state, _ = rules.apply(state, WS, *(state.positions[i] + rng.normal(0, 0.01, 2)))
    if state.held >= 0:
        state, _ = rules.place(state, WS, *state.positions[state.held])
    _, top = rasterize(state, WS)
    xs, ys = WS.pixel_centers()
    rows = rng.integers(0, WS.resolution, 300)
    cols = rng.integers(0, WS.resolution, 300)
    for r, c in zip(rows, cols):
        assert top[r, c] == rules.surface_puck_at(state, float(xs[r, c]), float(ys[r, c]))
