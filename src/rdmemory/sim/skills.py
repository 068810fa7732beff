"""The three skills (push, pick-and-place, pick-and-dump), executed by the arm with physics on.

Each skill is a list of Cartesian waypoints for the grasp site. IK (``mink``) is solved at each
waypoint (and every few centimetres along straight segments such as the push stroke); the arm
then tracks a smooth joint-space interpolation with its position actuators while MuJoCo steps.
Nothing is teleported: a missed grasp or a dropped object is reported in :class:`SkillResult` and
the world stays as physics left it. Grasps first check the planned arm for collisions on a scratch copy
of the state (:meth:`Controller.contacts_at`) and pick a grasp yaw, a tilt of the hand or an arm posture
that keeps off the shelf, the table and (where it can) other objects; where none does, or a move ends short
of its target, the skill stops with status "blocked" before closing the hand. A top-down pick whose fingers
slip off closes once more at another yaw before it reports "grasp_missed"; a push opens the fingers before the
hand lifts, so that nothing wedged between the pads rides home ("carried" if it still does). Every skill ends
with the arm back at its home pose, where the key frame is taken.

Skill parameters (``theta`` in the paper), all in the world frame, metres / radians:
- push(object, direction, length): push the object along heading ``direction`` by ``length``.
- pick_and_place(object, x, y[, z]): put the object's centre at (x, y); ``z`` is the height of its
  bottom (default: on whatever surface is under (x, y), found by a ray cast).
- pick_and_dump(container, x, y): carry the container to (x, y), turn joint 7 by 180 degrees so its
  contents fall out, turn back, set it down there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from rdmemory.sim.assets import CONTAINER_GEOMETRY
from rdmemory.sim.robot import HOME_Q, READY_Q, PandaIK, rotation_side, rotation_tilted, rotation_top_down
from rdmemory.sim.world import ROBOT_SEGMENT, World

SKILLS = ("push", "pick_and_place", "pick_and_dump")
CONTROL_DT = 0.02  # seconds between joint targets
CARRY_HEIGHT = 0.30  # grasp-site height while carrying (over the shelf board at 0.21)
# A side grasp (container tab) cannot reach 0.30 over the table's near half: the IK fails there.
SIDE_CARRY_HEIGHT = 0.25
DUMP_SETBACK = 0.10  # m between where contents are dumped and where the container is set down
RIM_CLEARANCE = 0.015  # m between a container's rim and the bottom of an object let go into it
PLACE_LIFT = 0.012  # m above the surface the bottom of a placed object is let go


def _carry_height(obj) -> float:
    return SIDE_CARRY_HEIGHT if obj.is_container else CARRY_HEIGHT
SPEED = 0.6  # m/s of the grasp site along a waypoint segment
MIN_SEGMENT_TIME = 0.25  # s
JOINT_SPEED = 1.5  # rad/s of the fastest joint; the Panda's limit is about 2.2
# Where the hand must be to close on the object: farther than this from the target after a move, something
# (the shelf board, mostly) stopped the arm. In the v3 test episodes, 1 missed grasp in 4 was a hand stuck on
# the shelf board's edge, closing 15 cm above the object.
REACH_TOLERANCE = 0.02  # m
# Top-down grasp yaws tried after the narrow-side rule, as offsets from it (the first that fits and touches
# nothing but the object and the table wins): the other pair of sides, then oblique ones. Fingers closing
# obliquely on a box can squeeze it out (a cube beside the shelf board: 3 of 5 yaws held, where the rule's
# yaw, stuck on the board, held 1), but that beats a hand that cannot get down.
GRASP_YAW_OFFSETS = np.radians([90.0, 45.0, -45.0, 30.0, -30.0, 60.0, -60.0])
MAX_GRASP_WIDTH = 0.075  # m across the fingers; they open to 0.08
# How far under the object's top the grasp site closes (m; no lower than its centre). At 1.8 cm (until
# 2026-12-15) 31 of 587 scripted test picks dropped the object on the way (20 of 306 meshes: the pads held a
# rounded top); at 2.5 cm 14 (2 meshes), and pick_and_place went 0.87 -> 0.91 (benchmarks/skill_reliability.py).
GRASP_DEPTH = 0.025
# Tilts (rad) of the hand about its opening axis tried where no upright yaw gets down clear of other objects and
# the shelf: the finger tips close where they would upright, the hand leans away from what it would touch.
# Beside the pitcher or the tall box the upright hand landed on it 2-8 cm up and the pick was "blocked".
# (Grasp points off the object's centre instead cleared the hand but the fingers, closing on a curved side,
# squeezed the object out: 3 of 3 such grasps in failed planning trials missed.)
GRASP_TILTS = np.radians([25.0, 40.0])
# Closes of the hand per top-down pick. Fingers slip off some meshes at one yaw and hold at another (a
# six-armed test mesh near the robot: 3 of 8 yaws held); the retry prefers yaws at least REGRASP_YAW_GAP from
# those that slipped.
GRASP_ATTEMPTS = 2
REGRASP_YAW_GAP = np.radians(40.0)
TILT_BACKOUT = 0.06  # m
# The side approach to a container's tab, slower than free motion: at full speed near the robot the wrist
# lagged, the hand sank 3.5 cm and the finger tips caught on the table.
TAB_SLOWDOWN = 3.0
TAB_CONTACT_DEPTH = 0.01  # m
# Arm postures to start the tab approach from when the IK's first one would hit the table: the elbow turned
# to either side (the Panda's seventh joint leaves it free).
TAB_IK_SEEDS = (HOME_Q + [0.0, 0.3, 1.0, 0.5, 0.0, 0.0, 0.0], READY_Q + [0.8, 0.0, -0.8, 0.0, 0.0, 0.0, 0.0],
                HOME_Q + [0.0, 0.3, -1.0, 0.5, 0.0, 0.0, 0.0], READY_Q + [-0.8, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0])
RETARGET_DISTANCE = 0.01  # m the object may have moved while the hand came above it


@dataclass
class SkillResult:
    skill: str
    object: str
    params: tuple[float, ...]
    success: bool
    status: str  # "ok", "unreachable", "grasp_missed", "dropped", "not_graspable", ...

    def to_dict(self) -> dict:
        d = asdict(self)
        d["params"] = list(self.params)
        return d


class Controller:
    """Drives the Panda of one :class:`World` through Cartesian waypoints."""

    def __init__(self, world: World, ik: PandaIK | None = None) -> None:
        self.world = world
        self.ik = ik or PandaIK()
        self.steps_per_tick = max(1, round(CONTROL_DT / world.model.opt.timestep))
        self.gripper_target = 0.04
        # Called every control tick, e.g. to record a video frame; None in data generation.
        self.on_tick: Callable[[], None] | None = None
        self.failure = "unreachable"  # why the last move() returned False: "unreachable" or "blocked"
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
            self.failure = "unreachable"
            return False
        self.track(plan[0], [d * slowdown for d in plan[1]])
        if tolerance is not None and np.linalg.norm(self.site_pose()[0] - target) > tolerance:
            self.failure = "blocked"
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


def _yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _grasp_yaw(world: World, i: int) -> float:
    """Yaw of the finger opening axis: across the object's narrower horizontal side."""
    obj = world.scene.objects[i]
    yaw = _yaw_of(world.object_quat(i))
    hx, hy, _ = obj.half_extents
    # rotation_top_down(yaw) opens along its y axis = world direction yaw + 90 deg.
    return yaw if hx >= hy else yaw + np.pi / 2


def _wrap_yaw(yaw: float) -> float:
    """Equivalent grasp yaw (the gripper is symmetric) closest to the home wrist angle."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def _segment_box(world: World, i: int) -> np.ndarray:
    return world.segment_boxes()[world.scene.n_env + i]


def push(ctrl: Controller, name: str, direction: float, length: float) -> SkillResult:
    """Push ``name`` along heading ``direction`` (rad, world frame) by ``length`` metres."""
    w = ctrl.world
    i = w.object_index(name)
    result = SkillResult("push", name, (float(direction), float(length)), False, "unreachable")
    box = _segment_box(w, i)
    centre = (box[0] + box[1]) / 2
    d = np.array([np.cos(direction), np.sin(direction), 0.0])
    # Distance from the centre to the box side facing the pusher, along d.
    half = np.abs(d[:2]) @ ((box[1] - box[0])[:2] / 2)
    z = float(np.clip(box[0, 2] + 0.02, 0.02, 0.05))
    start = centre - d * (half + PUSH_GAP)
    start[2] = z
    end = start + d * length
    # Two pads 3 cm apart across the stroke push straight; closed fingers let objects slip off.
    rot = rotation_top_down(_wrap_yaw(direction))
    if _ends_under_shelf(w, end):
        # A top-down hand cannot follow an object under the board: push with the finger tips, opening
        # across the stroke, the hand along it and tipped down so that its underside clears the table (held
        # level, or rolled with the opening vertical as before, it stopped on the table 9 cm above the push
        # height and passed over the object: 31 of 260 test pushes missed).
        rot = rotation_side(direction, SHELF_PUSH_PITCH)
        start, end = start - d * SHELF_PUSH_BACK, end - d * SHELF_PUSH_BACK
    above = start + np.array([0, 0, 0.15])
    # The hand is long across the stroke: beside the shelf it can land on a leg or panel on its way down, stop
    # there and stroke through the air above the object (a planning run pushed so 3 times in a row, 12 cm up):
    # stopped short of the start by more than PUSH_REACH_TOLERANCE, the push is "blocked". (A scratch-copy check
    # of the way down, as the grasps have, or the grasps' 2 cm tolerance refused 20-21 of 272 scripted test
    # pushes, about half of them pushes that had succeeded.)
    ctrl.set_gripper(0.015, 0.05)
    if not ctrl.move(above, rot) or not ctrl.move(start, rot, tolerance=PUSH_REACH_TOLERANCE):
        result.status = ctrl.failure
        ctrl.go_home()
        return result
    stroke = ctrl.plan_line(start, end, rot, ctrl.q, step=0.03)
    if stroke is None:
        ctrl.go_home()
        return result
    qs, durs = stroke
    # Push slower than free motion so the object stays in front of the pads.
    ctrl.track(qs, [d_ * 2.0 for d_ in durs])
    # Open before lifting: an object narrower than the pads' gap can wedge between them, and the hand carried
    # one home on its way up (a planning set-up; the object hung 43 cm up for the rest of the trial).
    ctrl.set_gripper(0.04, 0.15)
    ctrl.move(end + np.array([0, 0, 0.12]), rot)
    ctrl.go_home()
    moved = float(np.linalg.norm((w.object_position(i) - centre)[:2]))
    result.success = moved > 0.3 * length
    result.status = "ok" if result.success else "missed"
    if w.object_position(i)[2] > centre[2] + 0.05:
        result.success, result.status = False, "carried"  # still in the hand, at home
    return result


SHELF_PUSH_PITCH = np.radians(20.0)
PUSH_GAP = 0.03  # m between the pads and the object's near side where a stroke starts
# How far short of a stroke's start the hand may stop (m). On 51 pushes of 60 scripted test-objects episodes it
# stopped 0.8-2.5 cm short, and once 16.7 cm (on the shelf): benchmarks/push_reach.py.
PUSH_REACH_TOLERANCE = 0.05
SHELF_PUSH_BACK = 0.02  # m further back for the tipped hand of a push under the shelf


def _ends_under_shelf(world: World, point: np.ndarray) -> bool:
    shelf = world.scene.shelf
    if shelf is None:
        return False
    return shelf.covers(point[0], point[1], margin=0.08)


def _width_across(world: World, i: int, yaw: float) -> float:
    """Full width of object i across the fingers of a top-down grasp at ``yaw``, in its current pose: its
    geoms' extent along the opening axis (``World.segment_interval``). Until 2026-12-15 it was the
    width of the object's box turned with it, up to 1.4 times a tilted mesh's: for a 6 cm mesh resting on a
    slant only one yaw fitted, and beside the shelf that hand came down on the board."""
    lo, hi = world.segment_interval(world.scene.n_env + i, np.array([-np.sin(yaw), np.cos(yaw), 0.0]))
    return hi - lo  # along the opening axis, yaw + 90 deg


def _tilted(rot: np.ndarray) -> bool:
    """Whether a grasp-site rotation is a top-down one tilted (:func:`rotation_tilted`), not upright or side."""
    return -0.99 < rot[2, 2] < -0.5


def _top_grasp_rotation(ctrl: Controller, i: int, target: np.ndarray, place: np.ndarray | None = None,
                        avoid: tuple[float, ...] = ()) -> np.ndarray | None:
    """The grasp-site rotation for a top-down grasp of object i at ``target``: the first of the narrow-side
    rule's yaw and the yaws of ``GRASP_YAW_OFFSETS`` that fit, upright, whose approach from 15 cm above to
    ``target`` touches nothing but the object and the table, and given the grasp site's ``place`` (x, y, z)
    where the object will be set down, whose way down there is clear too; else the first clear at the grasp;
    else the first of those yaws tilted by one of ``GRASP_TILTS`` clear at the grasp. Where every one touches
    the shelf on its way to the grasp, None: the hand cannot get there. Where they only touch other objects,
    the rule's yaw upright (a nudge rarely spoils the grasp). Yaws within ``REGRASP_YAW_GAP`` of one in
    ``avoid`` (where the fingers already slipped off) go last."""
    w = ctrl.world
    base = _grasp_yaw(w, i)
    yaws = [base] + [base + o for o in GRASP_YAW_OFFSETS if _width_across(w, i, base + o) < MAX_GRASP_WIDTH]
    yaws = [_wrap_yaw(y) for y in yaws]
    yaws.sort(key=lambda y: any(abs(_wrap_yaw(y - a)) < REGRASP_YAW_GAP for a in avoid))  # stable
    own = {w.scene.n_env + i, 0}  # the object and the table (segment 0)

    def clear(rot: np.ndarray, at: np.ndarray) -> set[int] | None:
        hit = ctrl.path_contacts([(at - rot[:, 2] * 0.15, 1.0), (at, 0.05)], rot)
        return None if hit is None else hit - own

    fallback, clear_here, planned = None, None, False
    for rot in (rotation_top_down(y) for y in yaws):
        hit = clear(rot, target)
        planned |= hit is not None
        if hit is None:
            continue
        if not hit:
            if place is None or clear(rot, place) == set():
                return rot
            clear_here = rot if clear_here is None else clear_here
        elif fallback is None and all(s >= w.scene.n_env for s in hit):
            fallback = rot
    if clear_here is not None:
        return clear_here
    # A tilted hand is not checked at the place: the check leaves out the object it holds, and a tilted placement
    # it passed, 2 cm from the tall box, toppled the box.
    for rot in (rotation_tilted(y, sign * t) for t in GRASP_TILTS for y in yaws for sign in (1, -1)):
        hit = clear(rot, target)
        planned |= hit is not None
        if hit == set():
            return rot
    # No rotation the IK can plan: the rule's, and the move reports it unreachable.
    return fallback if planned else rotation_top_down(_wrap_yaw(base))


def _grasp_top(ctrl: Controller, i: int, place: np.ndarray | None = None) -> tuple[bool, str, np.ndarray]:
    """Top-down grasp of object i and lift; returns (held, status, rotation). ``place``: the surface point
    (x, y, z) the object will be set down on, for a hand that also gets down there (``_top_grasp_rotation``).
    Where the fingers slip off, the hand opens, rises and tries again (``GRASP_ATTEMPTS`` in all) at another
    yaw, aimed at where the object now lies."""
    tried: list[float] = []
    for attempt in range(GRASP_ATTEMPTS):
        held, status, rot = _grasp_top_once(ctrl, i, place, tuple(tried))
        if status != "grasp_missed" or attempt == GRASP_ATTEMPTS - 1:
            break
        tried.append(float(np.arctan2(rot[1, 0], rot[0, 0])))
        ctrl.set_gripper(0.04, 0.25)
        pos, _ = ctrl.site_pose()
        back = pos - rot[:, 2] * TILT_BACKOUT if _tilted(rot) else pos
        if not ctrl.move(np.array([back[0], back[1], max(back[2], min(pos[2] + 0.1, CARRY_HEIGHT))]), rot):
            break
        ctrl.settle(0.2)  # let what the fingers knocked over come to rest before aiming again
    return held, status, rot


def _grasp_top_once(ctrl: Controller, i: int, place: np.ndarray | None,
                    avoid: tuple[float, ...]) -> tuple[bool, str, np.ndarray]:
    """One top-down grasp and lift (see :func:`_grasp_top`), avoiding the yaws ``avoid`` where it can."""
    w = ctrl.world
    obj = w.scene.objects[i]
    ctrl.set_gripper(0.04, 0.05)
    # Aim again from above when the object has moved meanwhile (it rolls, or rocks on a curved side).
    for _ in range(3):
        box = _segment_box(w, i)
        centre = (box[0] + box[1]) / 2
        z = float(max(centre[2], box[1, 2] - GRASP_DEPTH, 0.014))
        target = np.array([centre[0], centre[1], z])
        site_place = None if place is None else place + [0.0, 0.0, z - box[0, 2] + PLACE_LIFT]
        rot = _top_grasp_rotation(ctrl, i, target, site_place, avoid)
        if rot is None:
            return False, "blocked", rotation_top_down(_wrap_yaw(_grasp_yaw(w, i)))
        if not ctrl.move(target - rot[:, 2] * 0.15, rot, tolerance=REACH_TOLERANCE):
            return False, ctrl.failure, rot
        if np.linalg.norm(w.object_position(i)[:2] - centre[:2]) < RETARGET_DISTANCE:
            break
    if not ctrl.move(target, rot, step=0.05, tolerance=REACH_TOLERANCE):
        return False, ctrl.failure, rot
    ctrl.set_gripper(0.0, 0.35)
    if ctrl.finger_opening() < 0.004:
        return False, "grasp_missed", rot
    z0 = w.object_position(i)[2]
    lift = target.copy()
    if _tilted(rot):
        # A tilted hand backs out along its approach first: lifted straight up, its finger tips (ahead of the
        # site, towards what it leaned away from) caught the tall box beside the object and toppled it.
        lift = target - rot[:, 2] * TILT_BACKOUT
        if not ctrl.move(lift, rot):
            return False, "unreachable", rot
    if not ctrl.move(np.array([lift[0], lift[1], CARRY_HEIGHT]), rot):
        return False, "unreachable", rot
    if w.object_position(i)[2] - z0 < 0.5 * (CARRY_HEIGHT - z) or obj is None:
        return False, "grasp_missed", rot
    return True, "ok", rot


def _grasp_tab(ctrl: Controller, i: int) -> tuple[bool, str, np.ndarray]:
    """Side grasp of a container's tab and lift; returns (held, status, rotation)."""
    w = ctrl.world
    obj = w.scene.objects[i]
    g = CONTAINER_GEOMETRY[obj.shape]
    body = w.data.body(obj.name)
    rmat = body.xmat.reshape(3, 3)
    tab = body.xpos + rmat @ g.tab_centre()
    outward = rmat @ np.array([-1.0, 0.0, 0.0])
    if abs(outward[2]) > 0.3:
        return False, "not_graspable", np.eye(3)  # container lies on its side
    outward[2] = 0.0
    outward /= np.linalg.norm(outward)
    heading = float(np.arctan2(-outward[1], -outward[0]))
    rot = rotation_side(heading)
    ctrl.set_gripper(0.04, 0.05)
    pre = tab + outward * 0.12
    # The arm folds for tabs near the robot, and on the IK's first arm posture its forearm can reach down
    # into the table: take the first posture whose approach stays clear of the table and the shelf.
    # (Grazes of a few millimetres do no harm; nor, mostly, does the hand nudging an object aside.)
    above = pre + [0, 0, 0.1]
    q_above, planned = None, False
    for seed in (ctrl.q, *TAB_IK_SEEDS):
        ik = ctrl.ik.solve(above, rot, seed)
        hit = ctrl.path_contacts([(pre, 1.0), (tab + outward * 0.002, 0.03)], rot, depth=TAB_CONTACT_DEPTH,
                                 start=(above, ik.q)) if ik.ok else None
        planned |= hit is not None
        if hit is not None and not any(s < w.scene.n_env for s in hit):
            q_above = ik.q
            break
    if q_above is None:
        return False, "blocked" if planned else "unreachable", rot
    ctrl.move_joints(q_above)
    if not ctrl.move(pre, rot, tolerance=REACH_TOLERANCE):
        return False, ctrl.failure, rot
    if not ctrl.move(tab + outward * 0.002, rot, step=0.03, tolerance=REACH_TOLERANCE, slowdown=TAB_SLOWDOWN):
        return False, ctrl.failure, rot
    ctrl.set_gripper(0.0, 0.35)
    if ctrl.finger_opening() < 0.004:
        return False, "grasp_missed", rot
    z0 = w.object_position(i)[2]
    lift = tab + outward * 0.002
    lift[2] = SIDE_CARRY_HEIGHT
    if not ctrl.move(lift, rot):
        return False, "unreachable", rot
    if w.object_position(i)[2] - z0 < 0.5 * (SIDE_CARRY_HEIGHT - tab[2]):
        return False, "grasp_missed", rot
    return True, "ok", rot


def _grasp(ctrl: Controller, i: int, place: np.ndarray | None = None) -> tuple[bool, str, np.ndarray]:
    if ctrl.world.scene.objects[i].is_container:
        return _grasp_tab(ctrl, i)
    if not ctrl.world.scene.objects[i].graspable:
        return False, "not_graspable", np.eye(3)
    return _grasp_top(ctrl, i, place)


def _release_and_home(ctrl: Controller, rot: np.ndarray) -> None:
    # Open just past the held object: fully open fingers wedge against a pitcher's inner walls when the
    # object was set down inside it, and the pitcher rides up with the hand.
    ctrl.set_gripper(min(0.04, ctrl.finger_opening() / 2 + 0.012), 0.25)
    pos, _ = ctrl.site_pose()
    back = pos - rot[:, 2] * 0.08  # retreat along the approach axis
    back[2] = max(back[2], pos[2]) + 0.05
    ctrl.move(back, rot)
    if _tilted(rot):
        # Upright and up first: from the tilted posture the joint-space way home swept through the tall box the
        # hand had leaned away from.
        ctrl.move(np.array([back[0], back[1], max(back[2], CARRY_HEIGHT)]),
                  rotation_top_down(float(np.arctan2(rot[1, 0], rot[0, 0]))))
    ctrl.go_home()


def _container_rim(world: World, i: int, x: float, y: float) -> float | None:
    """Rim height of the upright container (other than object i) whose opening (x, y) lies over, if any."""
    for k, obj in enumerate(world.scene.objects):
        if k == i or not obj.is_container:
            continue
        g = CONTAINER_GEOMETRY[obj.shape]
        body = world.data.body(obj.name)
        rmat = body.xmat.reshape(3, 3)
        if rmat[2, 2] < 0.9:
            continue  # on its side or upside down: no opening above
        cavity = body.xpos + rmat @ g.cavity_centre()
        if np.hypot(x - cavity[0], y - cavity[1]) < g.radius:
            return float(_segment_box(world, k)[1, 2])
    return None


def _carry_offset(ctrl: Controller, i: int) -> np.ndarray:
    """Object centre minus grasp-site position, now (while held)."""
    site, _ = ctrl.site_pose()
    return ctrl.world.object_position(i) - site


def pick_and_place(
    ctrl: Controller, name: str, x: float, y: float, z: float | None = None
) -> SkillResult:
    """Grasp ``name``, carry it, and set its centre down at (x, y) with its bottom at ``z``."""
    w = ctrl.world
    i = w.object_index(name)
    params = (float(x), float(y)) if z is None else (float(x), float(y), float(z))
    body = w.data.body(name).id
    support = ctrl.support_height(x, y, body) if z is None else z
    rim = _container_rim(w, i, x, y)
    # Into a container the hand stays above the rim, and touching the container there is not checked.
    held, status, rot = _grasp(ctrl, i, np.array([x, y, support]) if rim is None else None)
    result = SkillResult("pick_and_place", name, params, False, status)
    if not held:
        ctrl.set_gripper(0.04, 0.1)
        ctrl.go_home()
        return result
    offset = _carry_offset(ctrl, i)
    box = _segment_box(w, i)
    bottom_below_centre = w.object_position(i)[2] - box[0, 2]
    site_target = np.array([x, y, support + bottom_below_centre + PLACE_LIFT]) - offset
    if rim is not None:
        # Let go above the rim: fingers lowered into a pitcher wedge against its walls, and the pitcher
        # rides up with the hand (1 placement into a pitcher in 8 in the v3 test-carry episodes).
        site_target[2] = max(site_target[2], rim + bottom_below_centre + RIM_CLEARANCE - offset[2])
    carry = site_target.copy()
    carry[2] = max(_carry_height(w.scene.objects[i]), site_target[2])
    if not ctrl.move(carry, rot) or not ctrl.move(site_target, rot, step=0.05):
        result.status = "unreachable"
        _release_and_home(ctrl, rot)
        return result
    if np.linalg.norm(_carry_offset(ctrl, i) - offset) > 0.03:
        result.status = "dropped"
    _release_and_home(ctrl, rot)
    if result.status == "ok":
        err = float(np.linalg.norm(w.object_position(i)[:2] - [x, y]))
        result.success = err < 0.05
        result.status = "ok" if result.success else "misplaced"
    return result


def pick_and_dump(ctrl: Controller, name: str, x: float, y: float) -> SkillResult:
    """Carry container ``name`` to (x, y), turn joint 7 by 180 deg, turn back, set it down."""
    w = ctrl.world
    i = w.object_index(name)
    result = SkillResult("pick_and_dump", name, (float(x), float(y)), False, "not_a_container")
    if not w.scene.objects[i].is_container:
        ctrl.go_home()
        return result
    held, status, rot = _grasp(ctrl, i)
    result.status = status
    if not held:
        ctrl.set_gripper(0.04, 0.1)
        ctrl.go_home()
        return result
    offset = _carry_offset(ctrl, i)
    # As high as the side grasp reaches there: the contents fall clear of the turned container.
    for height in (CARRY_HEIGHT, SIDE_CARRY_HEIGHT):
        if ctrl.move(np.array([x, y, height]) - [offset[0], offset[1], 0.0], rot):
            break
    else:
        result.status = "unreachable"
        _release_and_home(ctrl, rot)
        return result
    q = ctrl.q
    q7_lo, q7_hi = -2.9, 2.9
    turn = np.pi if q[6] + np.pi <= q7_hi else -np.pi
    if not (q7_lo <= q[6] + turn <= q7_hi):
        turn = (q7_hi - q[6]) if (q7_hi - q[6]) > (q[6] - q7_lo) else (q7_lo - q[6])
    dumped = q.copy()
    dumped[6] += turn
    ctrl.track([dumped], [1.0])
    ctrl.settle(0.4)
    ctrl.track([q], [1.0])
    box = _segment_box(w, i)
    bottom_below_centre = w.object_position(i)[2] - box[0, 2]
    offset = _carry_offset(ctrl, i)
    # Set it down a hand's length back along the approach (towards the tab side), not onto what just fell
    # out of it.
    x, y = np.array([x, y]) - rot[:2, 2] * DUMP_SETBACK
    down = np.array([x, y, ctrl.support_height(x, y, w.data.body(name).id) + bottom_below_centre])
    down = down + [0, 0, PLACE_LIFT] - offset
    if not ctrl.move(down, rot, step=0.05):
        result.status = "unreachable"
    _release_and_home(ctrl, rot)
    if result.status == "ok":
        result.success = abs(turn) > 0.8 * np.pi
        result.status = "ok" if result.success else "partial_turn"
    return result


def execute(ctrl: Controller, skill: str, name: str, params: tuple[float, ...]) -> SkillResult:
    """Run ``skill`` on object ``name`` with its continuous parameters."""
    if skill == "push":
        if len(params) != 2:
            raise ValueError(f"push takes (direction, length), got {params!r}")
        return push(ctrl, name, *params)
    if skill == "pick_and_place":
        if len(params) not in (2, 3):
            raise ValueError(f"pick_and_place takes (x, y[, z]), got {params!r}")
        return pick_and_place(ctrl, name, *params)
    if skill == "pick_and_dump":
        if len(params) != 2:
            raise ValueError(f"pick_and_dump takes (x, y), got {params!r}")
        return pick_and_dump(ctrl, name, *params)
    raise ValueError(f"unknown skill {skill!r}; use one of {SKILLS}")
