"""Builds an executor by name; the one place that knows every implementation."""

from __future__ import annotations

from typing import Any

from sim.workspace import Workspace
from skills.executor import Executor, ExecutorError

EXECUTORS = ("kinematic", "arm")
"""Names :func:`make_executor` accepts."""


def make_executor(name: str, workspace: Workspace, num_pucks: int, **options: Any) -> Executor:
    """Build the executor called ``name`` (``"kinematic"`` or ``"arm"``).

    The arm is imported only when asked for: it loads MuJoCo, mink and the UR5 model.
    """
    if name not in EXECUTORS:
        raise ExecutorError(f"unknown executor {name!r}; choose one of {sorted(EXECUTORS)}")
    if name == "kinematic":
        from skills.kinematic import KinematicExecutor

        return KinematicExecutor(workspace, num_pucks, **options)
    from skills.arm_executor import ArmExecutor

    return ArmExecutor(workspace, num_pucks, **options)
