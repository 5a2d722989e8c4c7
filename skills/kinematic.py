"""The kinematic executor: applies the world rules by setting puck poses directly."""

from __future__ import annotations

from typing import Any

from sim import rules
from sim.state import WorldState
from sim.workspace import Workspace
from skills.executor import Executor, ExecutorError, SkillOutcome


class KinematicExecutor(Executor):
    """No physics: the outcome of each skill is the rule's decision (for learning at speed)."""

    name = "kinematic"

    def __init__(self, workspace: Workspace, num_pucks: int, **options: Any) -> None:
        if options:
            raise ExecutorError(f"the kinematic executor takes no options, got {sorted(options)}")
        super().__init__(workspace, num_pucks)

    def pick(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        new, ok = rules.pick(state, x, y)
        return SkillOutcome(new, ok, "" if ok else "nothing pickable under the cup")

    def place(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        new, ok = rules.place(state, self.workspace, x, y)
        return SkillOutcome(new, ok, "" if ok else "placement not allowed (overhang, collision or outside)")
