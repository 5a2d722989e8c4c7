"""pick_at / place_at on random scenes: table, stacks of 1 and 2; drift after release; bad input."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401  (registers the gymnasium ids)
from sim import rules
from sim.state import WorldState
from sim.tasks import Task, sample_start
from sim.workspace import PUCK_HEIGHT, Workspace
from skills.arm_executor import ArmExecutor
from skills.pick_place import pick_at
from skills.results import FailureReason

WS = Workspace()


@pytest.fixture(scope="module")
def executor():
    ex = ArmExecutor(WS, 3)
    yield ex
    ex.close()


@pytest.mark.parametrize("height", [0, 1, 2])
def test_pick_then_place_and_drift(executor: ArmExecutor, height: int) -> None:
    rng = np.random.default_rng(100 + height)
    for trial in range(2):
        state = sample_start(rng, WS, 3, (0.03, 0.04), Task("stack", 3))
        # build a stack of `height` pucks on puck 0 from pucks 1..height
        for k in range(1, height):
            picked, _ = rules.pick(state, *state.positions[k])
            state, ok = rules.place(picked, WS, *state.positions[0])
            assert ok
        mover = 2
        executor.reset(state)
        out = executor.pick(state, *state.positions[mover])
        assert out.succeeded, out.reason
        assert out.state.held == mover
        held_state = out.state
        if height == 0:
            target = _free_spot(rng, held_state)
        else:
            top = [s for s in held_state.stacks() if s[0] == 0][0][-1]
            target = held_state.positions[top] + rng.uniform(-0.004, 0.004, 2)
        expected, ok = rules.place(held_state, WS, *target)
        assert ok
        out = executor.place(held_state, *target)
        assert out.succeeded, out.reason
        assert out.state.levels[mover] == expected.levels[mover]
        assert out.state.support[mover] == expected.support[mover]
        err = np.hypot(*(out.state.positions[mover] - target))
        assert err < 3e-3, f"placement error {err * 1000:.2f} mm"
        arm = executor.arm
        before = arm.scene.puck_positions()[mover].copy()
        arm.hold(2.0)
        drift = np.linalg.norm(arm.scene.puck_positions()[mover] - before)
        assert drift <= 1e-3, f"drift {drift * 1000:.2f} mm in 2 s"
        assert abs(before[2] - (expected.levels[mover] + 0.5) * PUCK_HEIGHT) < 2e-3


def _free_spot(rng: np.random.Generator, state: WorldState) -> np.ndarray:
    r = state.radii[state.held]
    for _ in range(1000):
        p = rng.uniform(-WS.size / 2 + r + 0.01, WS.size / 2 - r - 0.01, 2)
        if rules.placement_target(state, WS, *p) == -1:
            return p
    raise RuntimeError("no free spot")


def test_unreachable_target_fails_with_reason(executor: ArmExecutor) -> None:
    state = WorldState.on_table(np.array([[0.0, 0.0], [0.1, 0.1], [-0.1, 0.1]]), np.full(3, 0.03))
    executor.reset(state)
    result = pick_at(executor.arm, 1.5, 0.0, None)
    assert not result.succeeded and result.reason is FailureReason.UNREACHABLE
    assert result.physics_steps == 0


def test_physics_instability_is_reported_and_env_recovers() -> None:
    env = gymnasium.make("pucks/Stack-v0", executor="arm")
    obs, info = env.reset(seed=3)
    ex = env.unwrapped.executor
    state = env.unwrapped.state

    def explode(arm) -> None:
        arm.data.qvel[arm.dadr[1]] = np.nan

    ex.arm.observers.append(explode)
    out = ex.pick(state, *state.positions[0])
    assert not out.succeeded and out.reason is FailureReason.PHYSICS_WARNING
    ex.arm.observers.remove(explode)
    assert np.all(np.isfinite(ex.arm.data.qpos))
    obs, info = env.reset(seed=4)
    state = env.unwrapped.state
    action = env.unwrapped.world_to_action(*state.positions[0])
    obs, reward, term, trunc, info = env.step(action)
    assert info["action_succeeded"] and obs["holding"] == 1
    env.close()


def test_check_env_arm() -> None:
    env = gymnasium.make("pucks/Stack-v0", executor="arm")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_arm_parked_outside_camera_view(executor: ArmExecutor) -> None:
    state = WorldState.on_table(np.array([[0.0, 0.0], [0.1, 0.1], [-0.1, 0.1]]), np.full(3, 0.03))
    executor.reset(state)
    assert not executor.arm.arm_in_view()
    out = executor.pick(state, 0.0, 0.0)
    assert out.succeeded
    assert not executor.arm.arm_in_view()
    hm = executor.heightmap(out.state)
    assert hm.max() < 0.021 and hm.max() > 0.019  # two pucks on the table, nothing of the arm
