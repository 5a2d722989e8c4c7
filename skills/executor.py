"""The interface every executor implements, and the factory the envs use."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.state import WorldState
from sim.workspace import Workspace


class ExecutorError(ValueError):
    """An unknown executor name or bad executor option."""


@dataclass
class SkillOutcome:
    """What one pick or place did.

    Attributes:
        state: the world state afterwards (the input state object on a no-op).
        succeeded: whether the skill changed the world (picked or placed a puck).
        reason: why it did not succeed, empty on success.
        info: executor-specific details (simulated seconds, physics steps, ...).
    """

    state: WorldState
    succeeded: bool
    reason: str = ""
    info: dict[str, Any] = field(default_factory=dict)


class Executor(ABC):
    """Executes pick-at / place-at on a world state.

    An executor may keep a simulation of its own; :meth:`reset` brings it to ``state``.
    """

    name: str = ""

    def __init__(self, workspace: Workspace, num_pucks: int) -> None:
        self.workspace = workspace
        self.num_pucks = num_pucks

    def reset(self, state: WorldState) -> None:
        """Synchronise the executor with ``state`` at the start of an episode."""

    @abstractmethod
    def pick(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        """Pick at table point (x, y) [m], world frame."""

    @abstractmethod
    def place(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        """Place the held puck at table point (x, y) [m], world frame."""

    def execute(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        """Pick with an empty hand, place while holding."""
        return self.pick(state, x, y) if state.holding == 0 else self.place(state, x, y)

    def heightmap(self, state: WorldState) -> np.ndarray | None:
        """A height map observed by the executor's own camera, or None to rasterise ``state``."""
        return None

    def close(self) -> None:
        """Release renderers and simulations."""


def make_executor(name: str, workspace: Workspace, num_pucks: int, **options: Any) -> Executor:
    """Build the executor called ``name`` (``"kinematic"`` or ``"arm"``)."""
    if name not in EXECUTORS:
        raise ExecutorError(f"unknown executor {name!r}; choose one of {sorted(EXECUTORS)}")
    if name == "kinematic":
        from skills.kinematic import KinematicExecutor

        return KinematicExecutor(workspace, num_pucks, **options)
    from skills.arm_executor import ArmExecutor

    return ArmExecutor(workspace, num_pucks, **options)


EXECUTORS = ("kinematic", "arm")
