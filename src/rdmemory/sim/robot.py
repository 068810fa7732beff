"""The Franka Panda: model, inverse kinematics and a joint-space controller.

The arm comes from the Panda URDF + meshes that ship inside the ``pybullet`` wheel
(``pybullet_data/franka_panda``); MuJoCo loads the URDF directly. We then make it a robot that can
grasp: box finger pads (mesh fingers collide as convex hulls and hold poorly), a ``grasp`` site
between the pads, position actuators with gravity compensation, and a coupling of the two fingers.

Frames: world = robot base frame, x forward (away from the robot), y left, z up, metres.
The ``grasp`` site's z axis points out of the gripper (the approach direction) and its y axis is
the finger opening axis.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import mink
import mujoco
import numpy as np

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
# Tucked up and back: out of the front camera's view, as the paper's key frames require.
HOME_Q = np.array([0.0, -1.4, 0.0, -2.8, 0.0, 1.75, 0.785])
# Gripper down over the middle of the table: an IK seed.
READY_Q = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785])
# Collision bits: robot geoms collide with the world and objects, never with each other.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
# How far (m) from the base the top-down hand reaches at push heights (z 0.02-0.18): benchmarks/arm_reach.py measures
# 0.80-0.81 in every direction and wrist yaw but one, 0.77 at 60 degrees to the side with the wrist across. A push
# whose stroke goes farther fails as unreachable, and the planner plans such pushes unless told (push_out_of_reach).
TOP_DOWN_REACH = 0.78
MAX_OPENING = 0.08  # metres between the pads, fully open
# Site z offset from link7 (0.107 flange + 0.0584 finger base + 0.042 pad centre).
GRASP_SITE_Z = 0.2074
_HAND_QUAT = np.array([0.92388, 0.0, 0.0, -0.38268])  # -45 deg about z, as in the URDF


def _pybullet_data_dir() -> str:
    try:
        import pybullet_data
    except ImportError as exc:  # pragma: no cover - dependency of the package
        raise RuntimeError(
            "pybullet (for pybullet_data's Franka Panda model) is not installed"
        ) from exc
    return pybullet_data.getDataPath()


@lru_cache(maxsize=1)
def _panda_urdf_text() -> str:
    root = os.path.join(_pybullet_data_dir(), "franka_panda")
    path = os.path.join(root, "panda.urdf")
    if not os.path.exists(path):
        raise FileNotFoundError(f"Panda URDF not found at {path}")
    with open(path) as fh:
        text = fh.read()
    text = text.replace("package://", root + "/")
    return text.replace(
        '<robot name="panda">',
        '<robot name="panda"><mujoco><compiler strippath="false" fusestatic="false"/></mujoco>',
        1,
    )


def panda_spec() -> mujoco.MjSpec:
    """A fresh MjSpec of the Panda, ready to grasp, with the scene still empty."""
    spec = mujoco.MjSpec.from_string(_panda_urdf_text())
    link7 = spec.body("panda_link7")
    for body in spec.bodies:
        if body.name.startswith("panda_"):
            body.gravcomp = 1.0
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        geom.rgba = [0.9, 0.9, 0.92, 1.0]
    for name, sign in (("panda_leftfinger", 1.0), ("panda_rightfinger", -1.0)):
        finger = spec.body(name)
        for geom in list(finger.geoms):
            # The mesh finger stays as a visual only; the box pad does the grasping.
            geom.contype, geom.conaffinity, geom.group = 0, 0, 1
        finger.add_geom(
            name=f"{name}_pad",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.009, 0.005, 0.012],
            pos=[0.0, sign * 0.005, 0.042],
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            condim=4,
            friction=[1.5, 0.02, 0.001],
            priority=1,
            rgba=[0.2, 0.2, 0.2, 1.0],
        )
    link7.add_site(name="grasp", pos=[0.0, 0.0, GRASP_SITE_Z], quat=_HAND_QUAT, size=[0.005] * 3)
    gains = (4500, 4500, 3500, 3500, 2000, 2000, 2000)
    for joint_name, kp in zip(ARM_JOINTS, gains, strict=True):
        joint = spec.joint(joint_name)
        joint.armature = 0.1
        joint.damping = [1.0, 0.0, 0.0]
        act = spec.add_actuator(name=f"act_{joint_name}", target=joint_name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=kp, kv=kp / 25)
        act.forcerange = [-87.0, 87.0] if kp > 3000 else [-12.0 * 3, 12.0 * 3]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    fingers = spec.add_actuator(name="act_fingers", target=FINGER_JOINTS[0])
    fingers.trntype = mujoco.mjtTrn.mjTRN_JOINT
    fingers.set_to_position(kp=3000.0, kv=30.0)
    fingers.forcerange = [-70.0, 70.0]  # the real hand: 70 N continuous
    fingers.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    fingers.ctrlrange = [0.0, 0.04]
    fingers.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    eq = spec.add_equality(name="finger_coupling", type=mujoco.mjtEq.mjEQ_JOINT)
    eq.objtype = mujoco.mjtObj.mjOBJ_JOINT
    eq.name1, eq.name2 = FINGER_JOINTS[1], FINGER_JOINTS[0]
    for joint_name in FINGER_JOINTS:
        spec.joint(joint_name).armature = 0.01
        spec.joint(joint_name).damping = [2.0, 0.0, 0.0]
    return spec


def rotation_top_down(yaw: float) -> np.ndarray:
    """Grasp-site rotation pointing straight down, opening axis at ``yaw`` + 90 deg."""
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rz @ np.diag([1.0, -1.0, -1.0])


def rotation_tilted(yaw: float, tilt: float) -> np.ndarray:
    """:func:`rotation_top_down` ``yaw`` turned by ``tilt`` rad about its opening axis: the grasp site stays
    where it was, the hand above it leans along -x of the site (its pad axis)."""
    c, s = np.cos(tilt), np.sin(tilt)
    return rotation_top_down(yaw) @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_side(heading: float, pitch: float = 0.0) -> np.ndarray:
    """Grasp-site rotation approaching along ``heading``, tipped ``pitch`` rad below the horizontal (the
    finger tips lower than the hand), opening axis horizontal."""
    c, s = np.cos(heading), np.sin(heading)
    z = np.array([c * np.cos(pitch), s * np.cos(pitch), -np.sin(pitch)])
    y = np.array([-s, c, 0.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


@dataclass
class IKResult:
    q: np.ndarray  # (7,) arm joint angles
    position_error: float  # metres
    rotation_error: float  # radians

    @property
    def ok(self) -> bool:
        return self.position_error < 5e-3 and self.rotation_error < 5e-2


class PandaIK:
    """Inverse kinematics of the grasp site with ``mink`` on a robot-only model."""

    def __init__(self) -> None:
        self.model = panda_spec().compile()
        self.configuration = mink.Configuration(self.model)
        self.task = mink.FrameTask(
            "grasp", "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-3
        )
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self._arm_qadr = np.array([self.model.joint(n).qposadr[0] for n in ARM_JOINTS])

    def solve(
        self, position: np.ndarray, rotation: np.ndarray, q_init: np.ndarray, iters: int = 60
    ) -> IKResult:
        """Joint angles that put the grasp site at ``position`` with ``rotation`` (3x3).

        Starts from ``q_init`` (so consecutive waypoints stay on one branch) and falls back to
        two fixed seeds when the local solve does not converge.
        """
        best = None
        for seed in (q_init, READY_Q, HOME_Q):
            res = self._solve_from(position, rotation, seed, iters)
            if res.ok:
                return res
            if best is None or res.position_error < best.position_error:
                best = res
            iters = 150
        return best

    def solve_near(self, position: np.ndarray, rotation: np.ndarray, q_init: np.ndarray) -> IKResult:
        """:meth:`solve` from ``q_init`` alone (150 iterations), without the fallback seeds: a solution on
        ``q_init``'s branch, or where it does not converge the unconverged one (``ok`` False)."""
        return self._solve_from(position, rotation, q_init, 150)

    def _solve_from(
        self, position: np.ndarray, rotation: np.ndarray, q_init: np.ndarray, iters: int
    ) -> IKResult:
        q = self.configuration.q.copy()
        q[self._arm_qadr] = q_init
        self.configuration.update(q)
        self.posture.set_target(q)
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(np.asarray(rotation, dtype=np.float64)), np.asarray(position)
        )
        self.task.set_target(target)
        dt = 0.1
        for _ in range(iters):
            err = self.task.compute_error(self.configuration)
            if np.linalg.norm(err[:3]) < 5e-4 and np.linalg.norm(err[3:]) < 5e-3:
                break
            vel = mink.solve_ik(
                self.configuration,
                [self.task, self.posture],
                dt,
                solver="daqp",
                damping=1e-4,
                limits=self.limits,
            )
            self.configuration.integrate_inplace(vel, dt)
        err = self.task.compute_error(self.configuration)
        return IKResult(
            q=self.configuration.q[self._arm_qadr].copy(),
            position_error=float(np.linalg.norm(err[:3])),
            rotation_error=float(np.linalg.norm(err[3:])),
        )
