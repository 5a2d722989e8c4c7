"""The ``arm`` executor: the UR5 runs pick_at / place_at under MuJoCo physics.

What is decided and what is simulated:

- pick: simulated entirely. The cup descends until its first contact; a flat contact with a
  puck seals, the table or an edge/side contact does not; the weld-force payload check refuses
  a puck that carries another. The picked puck and the scene are read back from physics.
- place: the rule's placement decision (``sim.rules.placement_target``) is consulted first as
  a safety check -- an outside, overhanging or colliding placement is refused before the arm
  moves (``info['decided_by'] = 'rules'``). An allowed placement is then executed by physics
  (guarded descent, release on the first flat contact) and verified: the settled puck must be
  flat, on a whole stack level, resting on a puck under its centre (or the table), inside the
  workspace; otherwise the skill fails as an unstable placement. With
  ``place_check='physics'`` the safety check is skipped and physics alone decides.
- a failed skill is a no-op: the simulation is restored to its state before the skill (the
  measured disturbance is reported in ``info['disturbance']`` [m]) and the input state returned.

The observation is MuJoCo's overhead depth render with the arm parked outside the view.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sim import rules
from sim.state import NOT_HELD, WorldState
from sim.workspace import Workspace
from skills.arm_sim import TIMESTEP, ArmSim, Observer
from skills.executor import Executor, ExecutorError, SkillOutcome
from skills.pick_place import pick_at, place_at
from skills.readback import ReadbackError, read_state
from skills.results import FailureReason, SkillResult

PLACE_CHECKS = ("rules", "physics")


class ArmExecutor(Executor):
    """Pick and place with the simulated UR5.

    Args:
        workspace: the table square.
        num_pucks: pucks in the scene.
        timestep: physics timestep [s].
        place_check: ``"rules"`` (refuse disallowed placements before moving) or ``"physics"``.
        observers: recording hooks called every ``observe_every`` physics steps.
        observe_every: physics steps between observer calls.
    """

    name = "arm"

    def __init__(
        self,
        workspace: Workspace,
        num_pucks: int,
        timestep: float = TIMESTEP,
        place_check: str = "rules",
        observers: list[Observer] | None = None,
        observe_every: int = 10,
    ) -> None:
        if place_check not in PLACE_CHECKS:
            raise ExecutorError(f"place_check must be one of {PLACE_CHECKS}, got {place_check!r}")
        if not (isinstance(timestep, float) and 0 < timestep <= 0.01):
            raise ExecutorError(f"timestep must be a float in (0, 0.01] s, got {timestep!r}")
        super().__init__(workspace, num_pucks)
        self.arm = ArmSim(workspace, num_pucks, timestep=timestep)
        self.arm.observers = list(observers or [])
        self.arm.observe_every = int(observe_every)
        self.place_check = place_check
        self._heightmap: np.ndarray | None = None
        self.last_result: SkillResult | None = None

    def reset(self, state: WorldState) -> None:
        self.arm.reset(state)
        self._heightmap = None

    def _observe(self) -> np.ndarray:
        if self._heightmap is None:
            self._heightmap = self.arm.heightmap()
        return self._heightmap

    def heightmap(self, state: WorldState) -> np.ndarray:
        """MuJoCo depth render [m above the table] with the arm parked (it always is between skills)."""
        return self._observe().copy()

    def pick(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        return self._run(state, x, y, pick_at)

    def place(self, state: WorldState, x: float, y: float) -> SkillOutcome:
        if self.place_check == "rules" and rules.placement_target(state, self.workspace, x, y) is None:
            why = _placement_refusal(state, self.workspace, x, y)
            return SkillOutcome(False, FailureReason.NOT_ALLOWED, why, state=state,
                                info={"decided_by": "rules", "sim_time": 0.0, "physics_steps": 0})
        return self._run(state, x, y, place_at)

    def _run(self, state: WorldState, x: float, y: float, skill) -> SkillOutcome:
        arm = self.arm
        hm = self._observe()
        snap = arm.snapshot()
        before = arm.scene.puck_positions().copy()
        t0 = time.perf_counter()
        result = skill(arm, x, y, hm)
        wall = time.perf_counter() - t0
        self.last_result = result
        self.last_wall_time = wall
        info: dict[str, Any] = {
            "decided_by": "physics", "sim_time": result.sim_time, "physics_steps": result.physics_steps,
            "ik_solves": result.ik_solves,
        }
        if np.isfinite(result.placement_error):
            info["placement_error"] = result.placement_error
        if result.succeeded:
            try:
                new = read_state(result.puck_positions, result.puck_quaternions, state.radii, arm.held,
                                 self.workspace, state.puck_height)
            except ReadbackError as exc:
                result.succeeded, result.reason, result.detail = False, FailureReason.UNSTABLE_PLACEMENT, str(exc)
            else:
                self._heightmap = None
                return SkillOutcome(True, state=new, info=info)
        moved = np.linalg.norm(arm.scene.puck_positions() - before, axis=1)
        if state.held != NOT_HELD:
            moved[state.held] = 0.0
        info["disturbance"] = float(moved.max()) if len(moved) else 0.0
        arm.restore(snap)
        return SkillOutcome(False, result.reason, result.detail, state=state, info=info)

    def close(self) -> None:
        self.arm.close()


def _placement_refusal(state: WorldState, workspace: Workspace, x: float, y: float) -> str:
    """Which rule refuses a place at (x, y) [m]: outside, collision or overhang."""
    r = state.radii[state.held]
    if not workspace.contains_disc(x, y, r):
        return "footprint outside the workspace"
    top = rules.surface_puck_at(state, x, y)
    if top < 0:
        return "collision with a puck"
    return "overhang or collision on the stack"
