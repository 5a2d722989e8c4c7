"""The UR5 with its suction cup in the puck-world scene, under MuJoCo physics.

:class:`ArmSim` owns one :class:`~sim.scene.PuckScene` with the arm added to the same spec, the
top-down IK, and the low-level physical actions the skills are made of: follow a joint
trajectory with the position actuators (optionally stopping at the first contact of a given
geom), switch suction on (activate the weld of the touched puck, relative pose taken at
activation) or off, detect physics instability, snapshot and restore.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Protocol

import mujoco
import numpy as np

from sim.scene import PuckScene
from sim.state import NOT_HELD, WorldState
from sim.workspace import Workspace
from skills import ur5_model
from skills.ik import TopDownIK, build_ik_model
from skills.motion import ConstantSpeedPath, Segment
from skills.results import PhysicsInstability
from skills.ur5_model import NAMES

READY_TCP = (0.0, 0.0, 0.25)
"""TCP of the ready pose [m], world frame: above the workspace centre."""
PARK_TCP = (-0.30, -0.45, 0.25)
"""TCP of the parking pose [m], world frame: the whole arm lies outside the camera's view."""
TIMESTEP = 0.004
"""Physics timestep [s] (the scene's 2 ms halved in cost; stable with the implicit integrator)."""
WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL,
)


class Observer(Protocol):
    """Called every ``observe_every`` physics steps with the simulation (recording hook)."""

    def __call__(self, arm: "ArmSim") -> None: ...


@dataclass
class StepStats:
    """Counters of one skill: physics steps, simulated time [s], IK solves and their wall time [s]."""

    steps: int = 0
    sim_time: float = 0.0
    ik_solves: int = 0
    ik_time: float = 0.0


class ArmSim:
    """The arm, the pucks and the camera in one MuJoCo model.

    Args:
        workspace: the table square.
        num_pucks: pucks in the scene.
        timestep: physics timestep [s].
        sleep: let resting pucks sleep (MuJoCo island sleeping; the arm never sleeps).
    """

    def __init__(self, workspace: Workspace, num_pucks: int, timestep: float = TIMESTEP, sleep: bool = True) -> None:
        self.workspace = workspace
        self.num_pucks = num_pucks
        self.ik = TopDownIK(build_ik_model(table_height=workspace.table_height))
        ready = self.ik.solve(np.array(READY_TCP) + [*workspace.center, workspace.table_height])
        park = self.ik.solve(np.array(PARK_TCP), seed=ready.q)
        if not (ready.converged and park.converged):
            raise ur5_model.UR5ModelError("the ready or parking pose is unreachable")
        self.q_ready, self.q_park = ready.q, park.q
        self.ik.seed = self.q_ready.copy()
        self.ik.set_posture(self.q_ready)
        self.scene = PuckScene(workspace, num_pucks, customize=self._customize)
        m = self.model = self.scene.model
        self.data = self.scene.data
        m.opt.timestep = timestep
        if sleep:
            m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        self.qadr, self.dadr, self.aids = ur5_model.arm_indices(m)
        self.tip_geom = m.geom(NAMES.cup_tip).id
        self.cup_body = m.body(NAMES.cup_body).id
        self.tcp_site = m.site(NAMES.tcp_site).id
        self.table_geom = m.geom("table_top").id
        self.welds = np.array([m.equality(f"suction{i}").id for i in range(num_pucks)])
        self.puck_bodies = np.array([m.body(f"puck{i}/puck").id for i in range(num_pucks)])
        self.geom_to_puck = np.full(m.ngeom, -1)
        self.geom_to_puck[self.scene.puck_geoms] = np.arange(num_pucks)
        self.arm_geoms = ur5_model.arm_geom_ids(m)
        self._tip_contype = int(m.geom_contype[self.tip_geom])
        self.held = NOT_HELD
        self.observers: list[Observer] = []
        self.observe_every = 10
        self.stats = StepStats()
        self.tcp_target = np.full(3, np.nan)
        self.puck_mass = float(m.body_mass[self.puck_bodies[0]]) if num_pucks else 0.0

    # ------------------------------------------------------------------ model
    def _customize(self, spec: mujoco.MjSpec) -> None:
        ur5_model.add_ur5(spec)
        ur5_model.exclude_base_from_table(spec)
        for i in range(self.num_pucks):
            spec.add_equality(
                name=f"suction{i}", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1=NAMES.cup_body, name2=f"puck{i}/puck", active=False,
                solref=[0.01, 1.0], data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0],
            )
        ur5_model.add_keyframe(spec, "ready", self.q_ready)
        ur5_model.add_keyframe(spec, "park", self.q_park)

    # ------------------------------------------------------------------ state
    def reset(self, state: WorldState) -> None:
        """Arm parked at rest, suction off, pucks at their poses in ``state``; a held puck in the cup."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("park").id)
        self.suction_off()
        self.scene.set_pucks(state)
        if state.held != NOT_HELD:
            self._put_in_cup(state.held)
        self.tcp_target = self.tcp_position()

    def _put_in_cup(self, puck: int) -> None:
        """Teleport ``puck`` under the cup, its top face touching the tip, and switch suction on."""
        m, d = self.model, self.data
        rot = d.site_xmat[self.tcp_site].reshape(3, 3)
        centre = d.site_xpos[self.tcp_site] + rot @ np.array([0.0, 0.0, self.scene_puck_half_height])
        adr = self.scene.puck_qpos[puck]
        d.qpos[adr : adr + 3] = centre
        d.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0]
        mujoco.mj_forward(m, d)
        self.suction_on(puck)

    @property
    def scene_puck_half_height(self) -> float:
        return float(self.model.geom_size[self.scene.puck_geoms[0], 1])

    def snapshot(self) -> tuple[np.ndarray, int, np.ndarray]:
        """Full physics state, the held puck and the weld data (for :meth:`restore`)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state, self.held, self.model.eq_data[self.welds].copy()

    def restore(self, snap: tuple[np.ndarray, int, np.ndarray]) -> None:
        """Return to a :meth:`snapshot` (clears warnings)."""
        state, held, eq_data = snap
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.model.eq_data[self.welds] = eq_data
        self.held = held
        self._set_tip_collisions(held == NOT_HELD)
        for w in WARNINGS:
            self.data.warning[w].number = 0
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ sensing
    def q(self) -> np.ndarray:
        """Arm joint angles [rad]."""
        return self.data.qpos[self.qadr].copy()

    def tcp_position(self) -> np.ndarray:
        """TCP position [m], world frame."""
        return self.data.site_xpos[self.tcp_site].copy()

    def contacts_of(self, geom: int) -> list[tuple[int, np.ndarray]]:
        """(other geom, unit normal pointing from the other geom to ``geom``) of each contact of ``geom``."""
        d = self.data
        n = d.ncon
        if n == 0:
            return []
        pairs = d.contact.geom[:n]
        out = []
        for i in np.flatnonzero((pairs[:, 0] == geom) | (pairs[:, 1] == geom)):
            g1, g2 = pairs[i]
            normal = d.contact.frame[i, :3].copy()  # from geom1 to geom2
            if g2 == geom:
                out.append((int(g1), normal))
            else:
                out.append((int(g2), -normal))
        return out

    def weld_force(self, puck: int) -> np.ndarray:
        """Force [N] the active suction weld of ``puck`` transmits (translational rows)."""
        d = self.data
        rows = np.flatnonzero((d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                              & (d.efc_id[: d.nefc] == self.welds[puck]))
        return d.efc_force[rows[:3]].copy() if len(rows) >= 3 else np.zeros(3)

    def check_physics(self) -> None:
        """Raise :class:`PhysicsInstability` on a MuJoCo warning or a non-finite state."""
        d = self.data
        for w in WARNINGS:
            if d.warning[w].number > 0:
                raise PhysicsInstability(f"MuJoCo warning {mujoco.mjtWarning(w).name} at t={d.time:.3f} s")
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise PhysicsInstability(f"non-finite state at t={d.time:.3f} s")

    # ------------------------------------------------------------------ acting
    def solve_ik(self, target: np.ndarray, seed: np.ndarray | None = None):
        """Top-down IK for TCP ``target`` [m], world frame, counted in :attr:`stats`."""
        t0 = time.perf_counter()
        result = self.ik.solve(np.asarray(target, dtype=np.float64), seed=seed)
        self.stats.ik_solves += 1
        self.stats.ik_time += time.perf_counter() - t0
        return result

    def step(self, n: int = 1) -> None:
        """Advance physics ``n`` steps, calling the observers and checking for instability."""
        m, d = self.model, self.data
        for _ in range(n):
            mujoco.mj_step(m, d)
            self.stats.steps += 1
            self.stats.sim_time += m.opt.timestep
            if self.observers and self.stats.steps % self.observe_every == 0:
                for obs in self.observers:
                    obs(self)
        self.check_physics()

    def follow(
        self,
        path: Segment | ConstantSpeedPath,
        stop: Callable[[], bool] | None = None,
        tcp_target: Callable[[float], np.ndarray] | None = None,
    ) -> bool:
        """Track ``path`` with the position actuators; True when ``stop()`` ended it early.

        The actuator targets are ``q_ref + DAMPING_RATIO * qdot_ref`` (velocity feed-forward).
        """
        dt = self.model.opt.timestep
        t = 0.0
        ctrl = self.data.ctrl
        while t < path.duration + 1e-9:
            q_ref, v_ref = path.sample(t)
            ctrl[self.aids] = q_ref + ur5_model.DAMPING_RATIO * v_ref
            self.step()
            t += dt
            if stop is not None and stop():
                ctrl[self.aids] = self.q()
                return True
        ctrl[self.aids] = path.sample(path.duration)[0]
        return False

    def hold(self, duration: float, until_still: float | None = None) -> None:
        """Keep the current actuator targets for up to ``duration`` [s]; stop early once the arm's
        joint speeds are all below ``until_still`` [rad/s] (if given) and it is on target."""
        n = max(int(round(duration / self.model.opt.timestep)), 1)
        for k in range(n):
            self.step()
            if until_still is not None and k % 5 == 4:
                if (np.max(np.abs(self.data.qvel[self.dadr])) < until_still
                        and np.max(np.abs(self.data.ctrl[self.aids] - self.q())) < 2e-4):
                    return

    def suction_on(self, puck: int) -> None:
        """Activate the weld between the cup and ``puck`` at their current relative pose."""
        d, m = self.data, self.model
        cup_pos, cup_quat = d.xpos[self.cup_body], d.xquat[self.cup_body]
        body = self.puck_bodies[puck]
        inv = np.zeros(4)
        mujoco.mju_negQuat(inv, cup_quat)
        rel_pos = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_pos, d.xpos[body] - cup_pos, inv)
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, inv, d.xquat[body])
        eq = self.welds[puck]
        m.eq_data[eq, 0:3] = 0.0
        m.eq_data[eq, 3:6] = rel_pos
        m.eq_data[eq, 6:10] = rel_quat
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1
        self.held = puck
        self._set_tip_collisions(False)

    def suction_off(self) -> None:
        """Deactivate every suction weld."""
        self.data.eq_active[self.welds] = 0
        self.held = NOT_HELD
        self._set_tip_collisions(True)

    def _set_tip_collisions(self, on: bool) -> None:
        # While a puck is held the tip sits on it; its contacts would fight the weld.
        self.model.geom_contype[self.tip_geom] = self._tip_contype if on else 0
        self.model.geom_conaffinity[self.tip_geom] = 1 if on else 0

    def held_offset(self) -> np.ndarray:
        """Held puck centre minus TCP [m], world frame (zero vector when nothing is held)."""
        if self.held == NOT_HELD:
            return np.zeros(3)
        return self.data.xpos[self.puck_bodies[self.held]] - self.tcp_position()

    def heightmap(self) -> np.ndarray:
        """(R, R) float32 heights above the table [m] rendered by MuJoCo's overhead depth camera."""
        return self.scene.render_heightmap()

    def arm_in_view(self, margin: float = 0.005) -> bool:
        """Whether any arm geom's bounding box overlaps the camera's square (in x, y)."""
        ws = self.workspace
        half = ws.size / 2 + margin
        b = ur5_model.arm_xy_bounds(self.model, self.data)
        cx, cy = ws.center
        overlap = (b[:, 0] < cx + half) & (b[:, 2] > cx - half) & (b[:, 1] < cy + half) & (b[:, 3] > cy - half)
        return bool(overlap.any())

    def close(self) -> None:
        self.scene.close()
