"""The kinematic executor: applies the world rules by setting puck poses directly."""

from __future__ import annotations

from typing import Any

from sim import rules
from sim.state import WorldState
from sim.workspace import Workspace
from skills.executor import Executor, ExecutorError, SkillOutcome
from skills.results import FailureReason


class KinematicExecutor(Executor):
    """No physics: the outcome of each skill is the rule's decision (for learning at speed)."""

    name = "kinematic"
    applies_rules_exactly = True

    def __init__(self, workspace: Workspace, num_pucks: int, **options: Any) -> None:
        if options:
            raise ExecutorError(f"the kinematic executor takes no options, got {sorted(options)}")
        super().__init__(workspace, num_pucks)

    def pick(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        new, ok = rules.pick(state, x, y)
        return SkillOutcome(ok, None if ok else FailureReason.NOTHING_PICKABLE, state=new)

    def place(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        new, ok = rules.place(state, self.workspace, x, y)
        return SkillOutcome(ok, None if ok else FailureReason.NOT_ALLOWED,
                            "" if ok else "overhang, collision or outside", state=new)
