"""The classic UR5 from the installed ``example-robot-data`` package, built into an MjSpec.

The URDF ``ur5_robot.urdf`` of ``example-robot-data`` is parsed with :mod:`xml.etree` and its
kinematic chain (link inertials, joint origins, axes and limits) is rebuilt body by body in a
:class:`mujoco.MjSpec`. MuJoCo cannot read the package's DAE visuals, so the package's STL
collision meshes (located at run time in the installed package, never copied) serve as both
visual and collision geometry. The project then adds what the URDF lacks: position actuators,
joint damping and armature, gravity compensation (``gravcomp = 1`` on every arm body), and a
suction tool on the flange (``tool0``) with a TCP site at the tip of the cup.

Frames: the arm's base frame is the URDF ``base_link``; it is placed at :data:`BASE_POS`
[m], world frame, rotated by :data:`BASE_YAW` [rad] about world z. The TCP site's z axis points
out of the flange (down at the ready pose); a top-down tool pose is TCP z = world -z.
"""

from __future__ import annotations

import os
import site
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sim.errors import PucksError

PACKAGE_SUBDIR = Path("cmeel.prefix/share/example-robot-data/robots/ur_description")
URDF_NAME = "urdf/ur5_robot.urdf"
PREFIX = "ur5/"
"""Prefix of every name the arm adds to a spec (bodies, joints, geoms, actuators, sites)."""

ARM_JOINTS = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
    "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
)
ARM_LINKS = (
    "base_link", "shoulder_link", "upper_arm_link", "forearm_link",
    "wrist_1_link", "wrist_2_link", "wrist_3_link",
)
MESH_OF_LINK = {
    "base_link": "base", "shoulder_link": "shoulder", "upper_arm_link": "upperarm",
    "forearm_link": "forearm", "wrist_1_link": "wrist1", "wrist_2_link": "wrist2",
    "wrist_3_link": "wrist3",
}

BASE_POS = (0.0, -0.45, 0.0)
"""Base of the arm [m], world frame: behind the workspace's -y edge, on the table top."""
BASE_YAW = np.pi / 2
"""Rotation of the base about world z [rad]."""

KP = (5000.0, 5000.0, 4000.0, 1000.0, 1000.0, 1000.0)
"""Position-actuator stiffness per joint [N m / rad]."""
DAMPING_RATIO = 0.02
"""Joint damping over stiffness [s], equal for all joints so that velocity feed-forward
(``ctrl = q_ref + DAMPING_RATIO * qdot_ref``) turns each actuator into a PD tracker."""
DAMPING = tuple(DAMPING_RATIO * k for k in KP)
"""Joint damping [N m s / rad]."""
ARMATURE = (0.5, 0.5, 0.3, 0.1, 0.1, 0.1)
"""Joint armature (reflected rotor inertia) [kg m^2]."""

CUP_SHAFT_LENGTH = 0.10
"""Length of the suction cup's shaft from the flange [m]."""
CUP_SHAFT_RADIUS = 0.005
"""Radius of the shaft [m]."""
CUP_TIP_RADIUS = 0.006
"""Radius of the spherical cup tip [m]; the TCP is its lowest point."""
TCP_OFFSET = CUP_SHAFT_LENGTH + CUP_TIP_RADIUS
"""Distance from the flange (tool0) to the TCP along tool0 z [m]."""

READY_Q = (0.0, -1.9, 1.9, -1.5708, -1.5708, 0.0)
"""Seed of the ready pose [rad]; :func:`ready_configuration` refines it by IK."""

ARM_GEOM_GROUP = 2
"""Render group of the arm geoms."""
CONTYPE_ARM = 2
"""contype bit of arm geoms: they touch pucks and the table, not each other."""


class UR5ModelError(PucksError, RuntimeError):
    """The example-robot-data package or its UR5 files cannot be found or read."""


@dataclass(frozen=True)
class ArmNames:
    """Names the arm adds to a spec (all carry :data:`PREFIX`)."""

    joints: tuple[str, ...] = tuple(PREFIX + j for j in ARM_JOINTS)
    actuators: tuple[str, ...] = tuple(PREFIX + j.replace("_joint", "") for j in ARM_JOINTS)
    bodies: tuple[str, ...] = tuple(PREFIX + b for b in ARM_LINKS)
    link_geoms: tuple[str, ...] = tuple(PREFIX + b + "_geom" for b in ARM_LINKS)
    cup_body: str = PREFIX + "cup"
    cup_tip: str = PREFIX + "cup_tip"
    cup_shaft: str = PREFIX + "cup_shaft"
    tcp_site: str = PREFIX + "tcp"
    flange_body: str = PREFIX + "tool0"


NAMES = ArmNames()


def package_dir() -> Path:
    """The installed ``ur_description`` directory of example-robot-data."""
    roots = [Path(p) for p in (*site.getsitepackages(), site.getusersitepackages(), *sys.path) if p]
    for root in roots:
        candidate = root / PACKAGE_SUBDIR
        if (candidate / URDF_NAME).is_file():
            return candidate
    raise UR5ModelError(
        "example-robot-data's ur_description was not found under site-packages "
        f"({PACKAGE_SUBDIR}); install example-robot-data"
    )


def _floats(text: str | None, n: int = 3) -> np.ndarray:
    return np.zeros(n) if text is None else np.array([float(v) for v in text.split()])


def rpy_to_quat(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] (fixed axes x, y, z) -> quaternion (w, x, y, z)."""
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.asarray(rpy, dtype=np.float64), "XYZ")
    return quat


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: origin in the parent link frame [m, rad], axis, limits [rad]."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    effort: float


@dataclass(frozen=True)
class UrdfInertial:
    """Mass [kg], centre of mass [m] in the link frame, diagonal inertia [kg m^2]."""

    mass: float
    xyz: np.ndarray
    diag: np.ndarray


def parse_urdf(path: Path) -> tuple[dict[str, UrdfInertial], dict[str, UrdfJoint]]:
    """Inertials by link name and joints by child link name from a URDF file."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise UR5ModelError(f"cannot read URDF {path}: {exc}") from exc
    inertials: dict[str, UrdfInertial] = {}
    for link in root.findall("link"):
        node = link.find("inertial")
        if node is None:
            continue
        origin = node.find("origin")
        inertia = node.find("inertia").attrib
        inertials[link.get("name")] = UrdfInertial(
            float(node.find("mass").get("value")),
            _floats(origin.get("xyz") if origin is not None else None),
            np.array([float(inertia[k]) for k in ("ixx", "iyy", "izz")]),
        )
    joints: dict[str, UrdfJoint] = {}
    for joint in root.findall("joint"):
        origin = joint.find("origin")
        axis = joint.find("axis")
        limit = joint.find("limit")
        child = joint.find("child").get("link")
        joints[child] = UrdfJoint(
            name=joint.get("name"),
            kind=joint.get("type"),
            parent=joint.find("parent").get("link"),
            child=child,
            xyz=_floats(origin.get("xyz") if origin is not None else None),
            rpy=_floats(origin.get("rpy") if origin is not None else None),
            axis=_floats(axis.get("xyz") if axis is not None else "1 0 0"),
            lower=float(limit.get("lower")) if limit is not None else 0.0,
            upper=float(limit.get("upper")) if limit is not None else 0.0,
            effort=float(limit.get("effort")) if limit is not None else 0.0,
        )
    return inertials, joints


def add_ur5(
    spec: mujoco.MjSpec,
    base_pos: tuple[float, float, float] = BASE_POS,
    base_yaw: float = BASE_YAW,
    actuators: bool = True,
) -> ArmNames:
    """Build the UR5 with its suction cup into ``spec`` (under the worldbody).

    Args:
        spec: the spec to extend (not yet compiled).
        base_pos: base_link origin [m], world frame.
        base_yaw: base rotation about world z [rad].
        actuators: add the position actuators (the IK-only model leaves them out).

    Returns:
        The names of the added elements.
    """
    pkg = package_dir()
    inertials, joints = parse_urdf(pkg / URDF_NAME)
    for link, mesh in MESH_OF_LINK.items():
        stl = pkg / "meshes/ur5/collision" / f"{mesh}.stl"
        if not stl.is_file():
            raise UR5ModelError(f"UR5 mesh {stl} is missing from example-robot-data")
        spec.add_mesh(name=PREFIX + mesh, file=str(stl))

    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 0.0, 1.0]), base_yaw)
    parent = spec.worldbody.add_body(name=PREFIX + "base_link", pos=list(base_pos), quat=list(quat))
    bodies = {"base_link": parent}
    _add_link_geometry(parent, "base_link", inertials)
    link = "base_link"
    arm_joint_index = 0
    while True:
        nxt = [j for j in joints.values() if j.parent == link and j.child in ARM_LINKS]
        if not nxt:
            break
        j = nxt[0]
        body = bodies[link].add_body(name=PREFIX + j.child, pos=list(j.xyz), quat=list(rpy_to_quat(j.rpy)))
        k = arm_joint_index
        unit = 180.0 / np.pi if spec.compiler.degree else 1.0
        body.add_joint(
            name=PREFIX + j.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(j.axis),
            range=[j.lower * unit, j.upper * unit], damping=DAMPING[k], armature=ARMATURE[k],
            actfrcrange=[-j.effort, j.effort], actfrclimited=True,
        )
        if actuators:
            act = spec.add_actuator(name=NAMES.actuators[k], target=PREFIX + j.name,
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=KP[k])
            act.ctrlrange = [j.lower, j.upper]
            act.ctrllimited = True
            act.forcerange = [-j.effort, j.effort]
            act.forcelimited = True
        _add_link_geometry(body, j.child, inertials)
        if arm_joint_index == 0:
            body.sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER  # the arm's tree never sleeps
        bodies[j.child] = body
        link = j.child
        arm_joint_index += 1
    if arm_joint_index != len(ARM_JOINTS):
        raise UR5ModelError(f"expected a chain of {len(ARM_JOINTS)} joints, found {arm_joint_index}")

    flange_joint = joints["tool0"]
    flange = bodies["wrist_3_link"].add_body(
        name=NAMES.flange_body, pos=list(flange_joint.xyz), quat=list(rpy_to_quat(flange_joint.rpy))
    )
    flange.gravcomp = 1.0
    _add_cup(flange)
    # The base sits on the table; keep the table from pushing it.
    return NAMES


def _add_link_geometry(body: mujoco.MjsBody, link: str, inertials: dict[str, UrdfInertial]) -> None:
    inertial = inertials[link]
    body.mass = inertial.mass
    body.ipos = list(inertial.xyz)
    body.inertia = list(np.maximum(inertial.diag, 1e-5))
    body.explicitinertial = True
    body.gravcomp = 1.0
    body.add_geom(
        name=PREFIX + link + "_geom", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=PREFIX + MESH_OF_LINK[link],
        contype=CONTYPE_ARM, conaffinity=1, group=ARM_GEOM_GROUP, rgba=[0.7, 0.72, 0.75, 1.0],
        density=0.0, mass=0.0,
    )


def _add_cup(flange: mujoco.MjsBody) -> None:
    """Suction cup along flange z: a shaft, a spherical tip, the TCP site at the tip's bottom."""
    cup = flange.add_body(name=NAMES.cup_body)
    cup.mass = 0.05
    cup.inertia = [1e-5, 1e-5, 1e-5]
    cup.ipos = [0, 0, CUP_SHAFT_LENGTH / 2]
    cup.explicitinertial = True
    cup.gravcomp = 1.0
    cup.add_geom(
        name=NAMES.cup_shaft, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[CUP_SHAFT_RADIUS, CUP_SHAFT_LENGTH / 2, 0], pos=[0, 0, CUP_SHAFT_LENGTH / 2],
        contype=CONTYPE_ARM, conaffinity=1, group=ARM_GEOM_GROUP, rgba=[0.15, 0.15, 0.15, 1], mass=0.0,
    )
    cup.add_geom(
        name=NAMES.cup_tip, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[CUP_TIP_RADIUS, 0, 0],
        pos=[0, 0, CUP_SHAFT_LENGTH], contype=CONTYPE_ARM, conaffinity=1, group=ARM_GEOM_GROUP,
        rgba=[0.1, 0.5, 0.9, 1], mass=0.0, condim=3, friction=[1.0, 0.005, 0.0001],
    )
    cup.add_site(name=NAMES.tcp_site, pos=[0, 0, TCP_OFFSET], size=[0.004, 0, 0], group=ARM_GEOM_GROUP)


def exclude_base_from_table(spec: mujoco.MjSpec, table_body: str = "table") -> None:
    """No contacts between the table and the base / shoulder links (the base is bolted on)."""
    for link in ("base_link", "shoulder_link"):
        spec.add_exclude(bodyname1=table_body, bodyname2=PREFIX + link)


def arm_indices(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos addresses, dof addresses, actuator ids) of the six arm joints in ``model``."""
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in NAMES.joints]
    if min(jids) < 0:
        raise UR5ModelError("the model has no UR5 joints; build it with add_ur5")
    qadr = np.array([model.jnt_qposadr[j] for j in jids])
    dadr = np.array([model.jnt_dofadr[j] for j in jids])
    aids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in NAMES.actuators])
    return qadr, dadr, aids


def add_keyframe(spec: mujoco.MjSpec, name: str, arm_q: np.ndarray) -> None:
    """Add keyframe ``name`` with the arm at ``arm_q`` [rad] and everything else at qpos0.

    Compiles ``spec`` once to learn the qpos layout.
    """
    model = spec.compile()
    qpos = model.qpos0.copy()
    qadr, _, aids = arm_indices(model)
    qpos[qadr] = arm_q
    ctrl = np.zeros(model.nu)
    if len(aids) and min(aids) >= 0:
        ctrl[aids] = arm_q
    spec.add_key(name=name, qpos=list(qpos), ctrl=list(ctrl))


def arm_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of every geom on an arm body (links and cup)."""
    bodies = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
              for n in (*NAMES.bodies, NAMES.flange_body, NAMES.cup_body)}
    return np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies])


def arm_xy_bounds(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(G, 4) world-frame (x_min, y_min, x_max, y_max) [m] of each arm geom's bounding box."""
    out = []
    for g in arm_geom_ids(model):
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half + centre
        world = corners @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        out.append([*world[:, :2].min(axis=0), *world[:, :2].max(axis=0)])
    return np.array(out)
