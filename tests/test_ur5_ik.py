"""Top-down IK of the UR5 over the workspace at table and stack heights."""

from __future__ import annotations

import numpy as np

from sim.workspace import PUCK_HEIGHT, Workspace
from skills.ik import TopDownIK, top_down_rotation
from skills.arm_sim import READY_TCP

WS = Workspace()


def test_random_top_down_targets_converge() -> None:
    ik = TopDownIK()
    ready = ik.solve(np.array(READY_TCP))
    assert ready.converged
    rng = np.random.default_rng(5)
    half = WS.size / 2
    worst_pos, worst_rot = 0.0, 0.0
    for _ in range(100):
        target = np.array([*rng.uniform(-half, half, 2), PUCK_HEIGHT * rng.integers(0, 4)])
        result = ik.solve(target, seed=ready.q)
        assert result.converged, result.reason
        pos, rot = ik.tcp_pose(result.q)
        pos_err = np.linalg.norm(pos - target)
        rot_err = np.arccos(np.clip((np.trace(rot.T @ top_down_rotation()) - 1) / 2, -1, 1))
        worst_pos, worst_rot = max(worst_pos, pos_err), max(worst_rot, rot_err)
        assert pos_err < 1e-3 and rot_err < np.deg2rad(1.0)
        assert ik.within_limits(result.q), result.q
        assert ik.table_distance(result.q) > 0.0, "arm link penetrates the table"
    print(f"worst IK error {worst_pos * 1000:.3f} mm, {np.rad2deg(worst_rot):.3f} deg")


def test_unreachable_target_is_a_result_not_an_exception() -> None:
    ik = TopDownIK()
    for target in ([2.0, 0.0, 0.0], [0.0, -0.45, -0.3], [0.0, 0.0, 1.5]):
        result = ik.solve(np.array(target))
        assert not result.converged
        assert "unreachable" in result.reason or "failed" in result.reason
