"""Grasping: where and how the hand closes on an object, lifts it and lets it go.

A top-down grasp closes across the object's narrower side, or at the first of a few other yaws (then tilts)
whose way down touches nothing but the object and the table, checked on a scratch copy of the state
(:meth:`Controller.path_contacts`). A container is grasped from the side by its tab. Every function here leaves
the outcome in a :class:`SkillStatus`; none of them teleports anything.
"""

from __future__ import annotations

import numpy as np

from rdmemory.sim.assets import CONTAINER_GEOMETRY
from rdmemory.sim.robot import HOME_Q, READY_Q, rotation_side, rotation_tilted, rotation_top_down
from rdmemory.sim.skills.control import Controller
from rdmemory.sim.skills.status import SkillStatus
from rdmemory.sim.world import World

CARRY_HEIGHT = 0.30  # grasp-site height while carrying (over the shelf board at 0.21)
# A side grasp (container tab) cannot reach 0.30 over the table's near half: the IK fails there.
SIDE_CARRY_HEIGHT = 0.25
PLACE_LIFT = 0.012  # m above the surface the bottom of a placed object is let go


def carry_height(obj) -> float:
    return SIDE_CARRY_HEIGHT if obj.is_container else CARRY_HEIGHT


# Where the hand must be to close on the object: farther than this from the target after a move, something
# (the shelf board's edge, mostly) stopped the arm, and closing there grasps the air above the object.
REACH_TOLERANCE = 0.02  # m
# Top-down grasp yaws tried after the narrow-side rule, as offsets from it (the first that fits and touches
# nothing but the object and the table wins): the other pair of sides, then oblique ones. Fingers closing
# obliquely on a box can squeeze it out (a cube beside the shelf board: 3 of 5 yaws held, where the rule's
# yaw, stuck on the board, held 1), but that beats a hand that cannot get down.
GRASP_YAW_OFFSETS = np.radians([90.0, 45.0, -45.0, 30.0, -30.0, 60.0, -60.0])
MAX_GRASP_WIDTH = 0.075  # m across the fingers; they open to 0.08
# How far under the object's top the grasp site closes (m; no lower than its centre). Shallower, the pads hold a
# mesh's rounded top and drop it on the way: at 1.8 cm twice as many scripted test picks dropped their object as at
# 2.5 cm (benchmarks/skill_reliability.py).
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



def yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def grasp_yaw(world: World, i: int) -> float:
    """Yaw of the finger opening axis: across the object's narrower horizontal side."""
    obj = world.scene.objects[i]
    yaw = yaw_of(world.object_quat(i))
    hx, hy, _ = obj.half_extents
    # rotation_top_down(yaw) opens along its y axis = world direction yaw + 90 deg.
    return yaw if hx >= hy else yaw + np.pi / 2


def wrap_yaw(yaw: float) -> float:
    """Equivalent grasp yaw (the gripper is symmetric) closest to the home wrist angle."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def segment_box(world: World, i: int) -> np.ndarray:
    return world.segment_boxes()[world.scene.n_env + i]


def width_across(world: World, i: int, yaw: float) -> float:
    """Full width of object i across the fingers of a top-down grasp at ``yaw``, in its current pose: its
    geoms' extent along the opening axis (``World.segment_interval``), not the width of its box turned with it:
    that is up to 1.4 times a tilted mesh's, so that for a 6 cm mesh resting on a slant only one yaw fitted, and
    beside the shelf that hand came down on the board."""
    lo, hi = world.segment_interval(world.scene.n_env + i, np.array([-np.sin(yaw), np.cos(yaw), 0.0]))
    return hi - lo  # along the opening axis, yaw + 90 deg


def tilted(rot: np.ndarray) -> bool:
    """Whether a grasp-site rotation is a top-down one tilted (:func:`rotation_tilted`), not upright or side."""
    return -0.99 < rot[2, 2] < -0.5


def top_grasp_rotation(ctrl: Controller, i: int, target: np.ndarray, place: np.ndarray | None = None,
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
    base = grasp_yaw(w, i)
    yaws = [base] + [base + o for o in GRASP_YAW_OFFSETS if width_across(w, i, base + o) < MAX_GRASP_WIDTH]
    yaws = [wrap_yaw(y) for y in yaws]
    yaws.sort(key=lambda y: any(abs(wrap_yaw(y - a)) < REGRASP_YAW_GAP for a in avoid))  # stable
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
    return fallback if planned else rotation_top_down(wrap_yaw(base))


def grasp_top(ctrl: Controller, i: int, place: np.ndarray | None = None) -> tuple[bool, str, np.ndarray]:
    """Top-down grasp of object i and lift; returns (held, status, rotation). ``place``: the surface point
    (x, y, z) the object will be set down on, for a hand that also gets down there (``top_grasp_rotation``).
    Where the fingers slip off, the hand opens, rises and tries again (``GRASP_ATTEMPTS`` in all) at another
    yaw, aimed at where the object now lies."""
    tried: list[float] = []
    for attempt in range(GRASP_ATTEMPTS):
        held, status, rot = grasp_top_once(ctrl, i, place, tuple(tried))
        if status != SkillStatus.GRASP_MISSED or attempt == GRASP_ATTEMPTS - 1:
            break
        tried.append(float(np.arctan2(rot[1, 0], rot[0, 0])))
        ctrl.set_gripper(0.04, 0.25)
        pos, _ = ctrl.site_pose()
        back = pos - rot[:, 2] * TILT_BACKOUT if tilted(rot) else pos
        if not ctrl.move(np.array([back[0], back[1], max(back[2], min(pos[2] + 0.1, CARRY_HEIGHT))]), rot):
            break
        ctrl.settle(0.2)  # let what the fingers knocked over come to rest before aiming again
    return held, status, rot


def grasp_top_once(ctrl: Controller, i: int, place: np.ndarray | None,
                    avoid: tuple[float, ...]) -> tuple[bool, str, np.ndarray]:
    """One top-down grasp and lift (see :func:`grasp_top`), avoiding the yaws ``avoid`` where it can."""
    w = ctrl.world
    obj = w.scene.objects[i]
    ctrl.set_gripper(0.04, 0.05)
    # Aim again from above when the object has moved meanwhile (it rolls, or rocks on a curved side).
    for _ in range(3):
        box = segment_box(w, i)
        centre = (box[0] + box[1]) / 2
        z = float(max(centre[2], box[1, 2] - GRASP_DEPTH, 0.014))
        target = np.array([centre[0], centre[1], z])
        site_place = None if place is None else place + [0.0, 0.0, z - box[0, 2] + PLACE_LIFT]
        rot = top_grasp_rotation(ctrl, i, target, site_place, avoid)
        if rot is None:
            return False, SkillStatus.BLOCKED, rotation_top_down(wrap_yaw(grasp_yaw(w, i)))
        if not ctrl.move(target - rot[:, 2] * 0.15, rot, tolerance=REACH_TOLERANCE):
            return False, ctrl.failure, rot
        if np.linalg.norm(w.object_position(i)[:2] - centre[:2]) < RETARGET_DISTANCE:
            break
    if not ctrl.move(target, rot, step=0.05, tolerance=REACH_TOLERANCE):
        return False, ctrl.failure, rot
    ctrl.set_gripper(0.0, 0.35)
    if ctrl.finger_opening() < 0.004:
        return False, SkillStatus.GRASP_MISSED, rot
    z0 = w.object_position(i)[2]
    lift = target.copy()
    if tilted(rot):
        # A tilted hand backs out along its approach first: lifted straight up, its finger tips (ahead of the
        # site, towards what it leaned away from) caught the tall box beside the object and toppled it.
        lift = target - rot[:, 2] * TILT_BACKOUT
        if not ctrl.move(lift, rot):
            return False, SkillStatus.UNREACHABLE, rot
    if not ctrl.move(np.array([lift[0], lift[1], CARRY_HEIGHT]), rot):
        return False, SkillStatus.UNREACHABLE, rot
    if w.object_position(i)[2] - z0 < 0.5 * (CARRY_HEIGHT - z) or obj is None:
        return False, SkillStatus.GRASP_MISSED, rot
    return True, SkillStatus.OK, rot


def lies_on_side(world: World, i: int) -> bool:
    """Whether container object i lies on its side as the tab grasp judges it: its tab's outward direction more
    than 0.3 vertical, so no side grasp reaches the tab (``NOT_GRASPABLE``) and no skill can pick or dump it."""
    rmat = world.data.body(world.scene.objects[i].name).xmat.reshape(3, 3)
    return bool(abs((rmat @ np.array([-1.0, 0.0, 0.0]))[2]) > 0.3)


def grasp_tab(ctrl: Controller, i: int) -> tuple[bool, str, np.ndarray]:
    """Side grasp of a container's tab and lift; returns (held, status, rotation)."""
    w = ctrl.world
    obj = w.scene.objects[i]
    g = CONTAINER_GEOMETRY[obj.shape]
    body = w.data.body(obj.name)
    rmat = body.xmat.reshape(3, 3)
    tab = body.xpos + rmat @ g.tab_centre()
    outward = rmat @ np.array([-1.0, 0.0, 0.0])
    if lies_on_side(w, i):
        return False, SkillStatus.NOT_GRASPABLE, np.eye(3)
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
        return False, SkillStatus.BLOCKED if planned else SkillStatus.UNREACHABLE, rot
    ctrl.move_joints(q_above)
    if not ctrl.move(pre, rot, tolerance=REACH_TOLERANCE):
        return False, ctrl.failure, rot
    if not ctrl.move(tab + outward * 0.002, rot, step=0.03, tolerance=REACH_TOLERANCE, slowdown=TAB_SLOWDOWN):
        return False, ctrl.failure, rot
    ctrl.set_gripper(0.0, 0.35)
    if ctrl.finger_opening() < 0.004:
        return False, SkillStatus.GRASP_MISSED, rot
    z0 = w.object_position(i)[2]
    lift = tab + outward * 0.002
    lift[2] = SIDE_CARRY_HEIGHT
    if not ctrl.move(lift, rot):
        return False, SkillStatus.UNREACHABLE, rot
    if w.object_position(i)[2] - z0 < 0.5 * (SIDE_CARRY_HEIGHT - tab[2]):
        return False, SkillStatus.GRASP_MISSED, rot
    return True, SkillStatus.OK, rot


def grasp(ctrl: Controller, i: int, place: np.ndarray | None = None) -> tuple[bool, str, np.ndarray]:
    if ctrl.world.scene.objects[i].is_container:
        return grasp_tab(ctrl, i)
    if not ctrl.world.scene.objects[i].graspable:
        return False, SkillStatus.NOT_GRASPABLE, np.eye(3)
    return grasp_top(ctrl, i, place)


def release_and_home(ctrl: Controller, rot: np.ndarray) -> None:
    # Open just past the held object: fully open fingers wedge against a pitcher's inner walls when the
    # object was set down inside it, and the pitcher rides up with the hand.
    ctrl.set_gripper(min(0.04, ctrl.finger_opening() / 2 + 0.012), 0.25)
    pos, _ = ctrl.site_pose()
    back = pos - rot[:, 2] * 0.08  # retreat along the approach axis
    back[2] = max(back[2], pos[2]) + 0.05
    ctrl.move(back, rot)
    if tilted(rot):
        # Upright and up first: from the tilted posture the joint-space way home swept through the tall box the
        # hand had leaned away from.
        ctrl.move(np.array([back[0], back[1], max(back[2], CARRY_HEIGHT)]),
                  rotation_top_down(float(np.arctan2(rot[1, 0], rot[0, 0]))))
    ctrl.go_home()


def carry_offset(ctrl: Controller, i: int) -> np.ndarray:
    """Object centre minus grasp-site position, now (while held)."""
    site, _ = ctrl.site_pose()
    return ctrl.world.object_position(i) - site
