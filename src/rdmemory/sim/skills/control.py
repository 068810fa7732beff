"""Arm control: the Panda of one :class:`World` driven through Cartesian waypoints, with physics on.

IK (``mink``) is solved at each waypoint and every few centimetres along straight segments; the arm then tracks
a smooth joint-space interpolation with its position actuators while MuJoCo steps. Collision checks run on a
scratch copy of the state, so planning a move never disturbs the scene.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from rdmemory.sim.robot import HOME_Q, PandaIK
from rdmemory.sim.skills.status import SkillStatus
from rdmemory.sim.world import ROBOT_SEGMENT, World

CONTROL_DT = 0.02  # seconds between joint targets
SPEED = 0.6  # m/s of the grasp site along a waypoint segment
MIN_SEGMENT_TIME = 0.25  # s
JOINT_SPEED = 1.5  # rad/s of the fastest joint; the Panda's limit is about 2.2


class Controller:
    """Drives the Panda of one :class:`World` through Cartesian waypoints."""

    def __init__(self, world: World, ik: PandaIK | None = None) -> None:
        self.world = world
        self.ik = ik or PandaIK()
        self.steps_per_tick = max(1, round(CONTROL_DT / world.model.opt.timestep))
        self.gripper_target = 0.04
        # Called every control tick, e.g. to record a video frame; None in data generation.
        self.on_tick: Callable[[], None] | None = None
        self.failure = SkillStatus.UNREACHABLE  # why the last move() returned False: UNREACHABLE or BLOCKED
        self._probe: mujoco.MjData | None = None  # scratch state for collision checks

    # -- low level -----------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        return self.world.data.qpos[self.world.arm_qadr].copy()

    def site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        site = self.world.data.site("grasp")
        return site.xpos.copy(), site.xmat.reshape(3, 3).copy()

    def track(self, q_path: list[np.ndarray], durations: list[float]) -> None:
        """Follow joint waypoints, each reached with a smooth (cosine) profile."""
        w = self.world
        q_prev = w.data.ctrl[: w.n_arm_act].copy()
        for q_next, dur in zip(q_path, durations, strict=True):
            n = max(1, int(np.ceil(dur / CONTROL_DT)))
            for k in range(1, n + 1):
                s = 0.5 - 0.5 * np.cos(np.pi * k / n)
                w.data.ctrl[: w.n_arm_act] = q_prev + s * (q_next - q_prev)
                w.data.ctrl[w.n_arm_act] = self.gripper_target
                w.step(self.steps_per_tick)
                if self.on_tick is not None:
                    self.on_tick()
            q_prev = q_next
        w.data.ctrl[: w.n_arm_act] = q_prev

    def track_smooth(self, q_path: list[np.ndarray], seconds: float) -> None:
        """Follow joint waypoints (equally spaced along a Cartesian line, as :meth:`plan_line` lays them) in one
        smooth (cosine) profile over all of them, ``seconds`` long: the hand slows once, at the end, not at every
        waypoint as :meth:`track` does."""
        w = self.world
        path = np.stack([w.data.ctrl[: w.n_arm_act].copy(), *q_path])  # (n + 1, 7)
        n = max(1, int(np.ceil(seconds / CONTROL_DT)))
        for k in range(1, n + 1):
            u = (0.5 - 0.5 * np.cos(np.pi * k / n)) * (len(path) - 1)  # place along the path, in waypoints
            j = min(int(u), len(path) - 2)
            w.data.ctrl[: w.n_arm_act] = path[j] + (u - j) * (path[j + 1] - path[j])
            w.data.ctrl[w.n_arm_act] = self.gripper_target
            w.step(self.steps_per_tick)
            if self.on_tick is not None:
                self.on_tick()
        w.data.ctrl[: w.n_arm_act] = path[-1]

    def settle(self, seconds: float) -> None:
        self.world.data.ctrl[self.world.n_arm_act] = self.gripper_target
        for _ in range(max(1, int(round(seconds / CONTROL_DT)))):
            self.world.step(self.steps_per_tick)
            if self.on_tick is not None:
                self.on_tick()

    def set_gripper(self, half_width: float, seconds: float = 0.3) -> None:
        self.gripper_target = float(np.clip(half_width, 0.0, 0.04))
        self.settle(seconds)

    def finger_opening(self) -> float:
        return float(self.world.data.qpos[self.world.finger_qadr].sum())

    def plan_line(
        self, start: np.ndarray, end: np.ndarray, rot: np.ndarray, q0: np.ndarray, step: float
    ) -> tuple[list[np.ndarray], list[float]] | None:
        """IK along the straight segment start -> end; None if any point is unreachable."""
        dist = float(np.linalg.norm(end - start))
        n = max(1, int(np.ceil(dist / step)))
        qs, q = [], q0
        for k in range(1, n + 1):
            res = self.ik.solve(start + (end - start) * k / n, rot, q)
            if not res.ok:
                return None
            q = res.q
            qs.append(q)
        joint_travel = float(np.abs(qs[-1] - q0).max())
        total = max(MIN_SEGMENT_TIME, dist / SPEED, joint_travel / JOINT_SPEED)
        return qs, [total / n] * n

    def move(self, target: np.ndarray, rot: np.ndarray, step: float = 1.0, tolerance: float | None = None,
             slowdown: float = 1.0) -> bool:
        """Move the grasp site to ``target`` with rotation ``rot``, ``slowdown`` times slower than the default
        speeds; False if the IK finds no way there (``failure`` "unreachable") or, given a ``tolerance``, the
        site ends farther than that from the target ("blocked": the arm ran into something)."""
        start, _ = self.site_pose()
        target = np.asarray(target, float)
        plan = self.plan_line(start, target, rot, self.q, step)
        if plan is None:
            self.failure = SkillStatus.UNREACHABLE
            return False
        self.track(plan[0], [d * slowdown for d in plan[1]])
        if tolerance is not None and np.linalg.norm(self.site_pose()[0] - target) > tolerance:
            self.failure = SkillStatus.BLOCKED
            return False
        return True

    def path_contacts(self, waypoints: list[tuple[np.ndarray, float]], rot: np.ndarray, depth: float = 0.0,
                      start: tuple[np.ndarray, np.ndarray] | None = None) -> set[int] | None:
        """Segments the arm would touch (fingers open, by more than ``depth``) going from where it is, or from
        ``start`` = (site position, arm angles), through ``waypoints``, each (target, IK step) as :meth:`move`
        takes them, with rotation ``rot``; None where the IK finds no way."""
        if start is None:
            q, pos, hit = self.q, self.site_pose()[0], set()
        else:
            pos, q = start
            hit = self.contacts_at(q, depth=depth)
        for target, step in waypoints:
            line = self.plan_line(pos, target, rot, q, step)
            if line is None:
                return None
            for qk in line[0]:
                hit |= self.contacts_at(qk, depth=depth)
            q, pos = line[0][-1], target
        return hit

    def contacts_at(self, q: np.ndarray, opening: float = 0.04, depth: float = 0.0) -> set[int]:
        """Segments (table, shelf, objects) the robot would touch with its arm at ``q`` and the fingers
        ``opening`` apart each, by more than ``depth`` metres, the scene as it is now. Nothing moves: this is
        a scratch copy."""
        w = self.world
        if self._probe is None:
            self._probe = mujoco.MjData(w.model)
        p = self._probe
        p.qpos[:] = w.data.qpos
        p.qpos[w.arm_qadr] = q
        p.qpos[w.finger_qadr] = opening
        mujoco.mj_fwdPosition(w.model, p)
        hit = set()
        for c in p.contact[: p.ncon]:
            if c.dist > -depth:
                continue
            a, b = int(w.geom_segment[c.geom1]), int(w.geom_segment[c.geom2])
            if a == ROBOT_SEGMENT and b >= 0:
                hit.add(b)
            elif b == ROBOT_SEGMENT and a >= 0:
                hit.add(a)
        return hit

    def move_joints(self, q: np.ndarray) -> None:
        """Go to arm angles ``q`` by a joint-space path (as to the first waypoint of every skill)."""
        dist = float(np.abs(q - self.world.data.ctrl[: self.world.n_arm_act]).max())
        self.track([np.asarray(q, float).copy()], [max(MIN_SEGMENT_TIME, dist / JOINT_SPEED)])

    def go_home(self) -> None:
        dist = float(np.abs(HOME_Q - self.world.data.ctrl[: self.world.n_arm_act]).max())
        self.track([HOME_Q.copy()], [max(0.5, dist / JOINT_SPEED)])
        self.settle(0.3)

    # -- helpers -------------------------------------------------------------------------------
    def support_height(self, x: float, y: float, exclude_body: int) -> float:
        """Height of the highest surface under (x, y), ignoring the robot and one body."""
        w = self.world
        geomid = np.zeros(1, dtype=np.int32)
        # Group mask: robot geoms are in group 0 too, so cast from below the hand's reach.
        best = 0.0
        for dx, dy in ((0, 0), (0.01, 0), (-0.01, 0), (0, 0.01), (0, -0.01)):
            dist = mujoco.mj_ray(
                w.model, w.data, np.array([x + dx, y + dy, 0.28]), np.array([0.0, 0.0, -1.0]),
                None, 1, exclude_body, geomid,
            )
            if dist >= 0 and w.geom_segment[geomid[0]] >= 0:
                best = max(best, 0.28 - dist)
        return best
