"""The rerun recorder writes an .rrd while the arm runs a skill."""

from __future__ import annotations

import numpy as np

from sim.state import WorldState
from sim.workspace import Workspace
from skills.arm_executor import ArmExecutor
from skills.recording import RerunRecorder


def test_recording_writes_file(tmp_path) -> None:
    path = tmp_path / "arm.rrd"
    recorder = RerunRecorder(path)
    ex = ArmExecutor(Workspace(), 2, observers=[recorder], observe_every=25)
    state = WorldState.on_table(np.array([[0.0, 0.0], [0.1, 0.1]]), np.full(2, 0.03))
    ex.reset(state)
    out = ex.pick(state, 0.0, 0.0)
    recorder.log_step(1, ex.arm, ex.heightmap(out.state))
    recorder.close()
    ex.close()
    assert out.succeeded
    assert path.stat().st_size > 1000
