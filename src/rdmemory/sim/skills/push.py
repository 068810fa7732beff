"""push(object, direction, length): the object pushed along heading ``direction`` (rad) by ``length`` (m).

Two finger pads 3 cm apart, across the stroke, push straight (closed fingers let objects slip off). Under the
shelf board a top-down hand cannot follow, so the finger tips push with the hand tipped down. The fingers open
before the hand lifts, so that nothing wedged between the pads rides home (``CARRIED`` if it still does).

The stroke starts ``PUSH_GAP`` from the object's own near side (farther for the tilted and the tipped hand) and
runs in one smooth profile. An object taller than ``TALL_PUSH_HEIGHT`` (the tall box, an upright pitcher) is pushed
with the hand leaning back from the stroke, lowered beside it in a straight line, so that the hand's housing and
wrist stay behind the pads.
"""

from __future__ import annotations

import itertools

import numpy as np

from rdmemory.sim.robot import TOP_DOWN_REACH, rotation_side, rotation_tilted, rotation_top_down
from rdmemory.sim.skills.control import Controller
from rdmemory.sim.skills.grasping import segment_box, wrap_yaw
from rdmemory.sim.skills.status import SkillResult, SkillStatus
from rdmemory.sim.world import World

SHELF_PUSH_PITCH = np.radians(20.0)
PUSH_GAP = 0.03  # m between the pads and the object's near side where a stroke starts
# How far short of a stroke's start the hand may stop (m). On 51 pushes of 60 scripted test-objects episodes it
# stopped 0.8-2.5 cm short, and once 16.7 cm (on the shelf): benchmarks/push_reach.py.
PUSH_REACH_TOLERANCE = 0.05
SHELF_PUSH_BACK = 0.02  # m further back for the tipped hand of a push under the shelf
# The half-size along the stroke that push_out_of_reach assumes (m): the pads start this + PUSH_GAP behind the
# object's centre. Most test objects are 5-8 cm across.
NOMINAL_HALF = 0.03
# A top-down hand's housing leads its pads by 2 cm, 6 cm up, and its wrist (panda_link5-7) leans out over them 13-24
# cm up: an object taller than TALL_PUSH_HEIGHT meets them before the pads and topples. Such an object is pushed
# with the hand leaning TALL_PUSH_TILT back from the stroke, the pads leading (benchmarks/tall_box_pushes.py).
TALL_PUSH_HEIGHT = 0.12
PUSH_DECELERATION = 0.2  # m/s^2: the most a stroke slows down (every push, tall or not)
TALL_PUSH_TILT = np.radians(30.0)
TALL_PUSH_BACK = 0.01  # m further back for the tilted hand


def push(ctrl: Controller, name: str, direction: float, length: float) -> SkillResult:
    """Push ``name`` along heading ``direction`` (rad, world frame) by ``length`` metres."""
    w = ctrl.world
    i = w.object_index(name)
    result = SkillResult("push", name, (float(direction), float(length)), False, SkillStatus.UNREACHABLE)
    box = segment_box(w, i)
    centre = (box[0] + box[1]) / 2
    d = np.array([np.cos(direction), np.sin(direction), 0.0])
    # Distance from the centre to the object's near side along d, from its geoms: the projection of its world box
    # (what a turned object spans) set the start up to 5 cm farther back, and the object moved that much less.
    half = float(d @ centre - w.segment_interval(w.scene.n_env + i, d)[0])
    z = float(np.clip(box[0, 2] + 0.02, 0.02, 0.05))
    start = centre - d * (half + PUSH_GAP)
    start[2] = z
    end = start + d * length
    # Two pads 3 cm apart across the stroke push straight; closed fingers let objects slip off.
    yaw = wrap_yaw(direction)
    rot = rotation_top_down(yaw)
    tall = box[1, 2] - box[0, 2] > TALL_PUSH_HEIGHT
    if tall:
        # The tilted pads' lower edges lead the site by 1.4 cm, against 0.9 upright: on the way down they met
        # the object's side.
        start, end = start - d * TALL_PUSH_BACK, end - d * TALL_PUSH_BACK
        rot = tall_push_rotation(ctrl, yaw, direction, [start + np.array([0, 0, box[1, 2] + 0.10 - z]), start, end])
    if ends_under_shelf(w, end):
        # A top-down hand cannot follow an object under the board: push with the finger tips, opening
        # across the stroke, the hand along it and tipped down so that its underside clears the table (held
        # level, or rolled with the opening vertical as before, it stopped on the table 9 cm above the push
        # height and passed over the object: 31 of 260 test pushes missed).
        rot = rotation_side(direction, SHELF_PUSH_PITCH)
        start, end = start - d * SHELF_PUSH_BACK, end - d * SHELF_PUSH_BACK
    # Down to the start from above the object's top: 15 cm above a 2 cm stroke is lower than a tall box's top,
    # and a hand coming from there swept the box over.
    above = start + np.array([0, 0, max(0.15, box[1, 2] + 0.10 - z)])
    # The hand is long across the stroke: beside the shelf it can land on a leg or panel on its way down, stop
    # there and stroke through the air above the object (a planning run pushed so 3 times in a row, 12 cm up):
    # stopped short of the start by more than PUSH_REACH_TOLERANCE, the push is "blocked". (A scratch-copy check
    # of the way down, as the grasps have, or the grasps' 2 cm tolerance refused 20-21 of 272 scripted test
    # pushes, about half of them pushes that had succeeded.)
    ctrl.set_gripper(0.015, 0.05)
    # A joint-space way between two points bows out from the line: coming down to the start so, the pads swept
    # a tall box over from above. Beside a tall object the hand comes down in a straight line.
    # The IK's way from home to a tilted hand can take a contorted branch that the stroke's IK then leaves (the
    # arm swung through the box): the hand gets there upright and tilts in place.
    down = 0.03 if tall else 1.0
    approach = [rotation_top_down(yaw), rot] if tall else [rot]
    if not all(ctrl.move(above, r) for r in approach) \
            or not ctrl.move(start, rot, step=down, tolerance=PUSH_REACH_TOLERANCE):
        result.status = ctrl.failure
        ctrl.go_home()
        return result
    stroke = ctrl.plan_line(start, end, rot, ctrl.q, step=0.03)
    if stroke is None:
        ctrl.go_home()
        return result
    qs, durs = stroke
    # One smooth profile over the stroke, its slowing down at most PUSH_DECELERATION: where the pads slow faster
    # than friction slows the object, the object slides on alone, and a tall one tips over its leading edge.
    seconds = max(2.0 * sum(durs), np.pi * np.sqrt(length / (2.0 * PUSH_DECELERATION)))
    ctrl.track_smooth(qs, seconds)
    # Open before lifting: an object narrower than the pads' gap can wedge between them, and the hand carried
    # one home on its way up (a planning set-up; the object hung 43 cm up for the rest of the trial).
    ctrl.set_gripper(0.04, 0.15)
    ctrl.move(end + np.array([0, 0, max(0.12, box[1, 2] + 0.10 - z)]), rot, step=down)
    ctrl.go_home()
    moved = float(np.linalg.norm((w.object_position(i) - centre)[:2]))
    result.success = moved > 0.3 * length
    result.status = SkillStatus.OK if result.success else SkillStatus.MISSED
    if w.object_position(i)[2] > centre[2] + 0.05:
        result.success, result.status = False, SkillStatus.CARRIED  # still in the hand, at home
    return result


def tall_push_rotation(ctrl: Controller, yaw: float, direction: float, way: list[np.ndarray]) -> np.ndarray:
    """A top-down rotation leaning TALL_PUSH_TILT back from the stroke along ``direction`` (at ``yaw`` or the
    hand turned half round), where a local IK solve follows the ``way`` (above the start, the start, the end) on
    one branch, starting from the upright hand's angles above the start; else the upright rotation at ``yaw``.
    Close to the base, leaning back from a push away from it is past the wrist's range (joint 6): the IK's
    fallback seeds found a contorted branch there, and the arm swung through the box between it and the
    stroke's. (The moves themselves still run the IK with its fallback seeds.)"""
    upright = rotation_top_down(yaw)
    q_up = ctrl.ik.solve(way[0], upright, ctrl.q).q
    for y in (yaw, yaw + np.pi):
        # rotation_tilted leans the hand along the site's -x; the site's +x is +d or -d as the hand's yaw is turned.
        leaning = rotation_tilted(y, TALL_PUSH_TILT * np.sign(np.cos(y - direction)))
        if _follows(ctrl, leaning, [way[0], *way], q_up):  # the tilt in place, the way down, the stroke
            return leaning
    return upright


def _follows(ctrl: Controller, rot: np.ndarray, way: list[np.ndarray], q: np.ndarray) -> bool:
    """Whether the IK reaches every point 3 cm apart along ``way`` with ``rot`` on ``q``'s branch."""
    for a, b in itertools.pairwise(way):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / 0.03)))
        for k in range(1, n + 1):
            res = ctrl.ik.solve_near(a + (b - a) * k / n, rot, q)
            if not res.ok:
                return False
            q = res.q
    return True


def ends_under_shelf(world: World, point: np.ndarray) -> bool:
    shelf = world.scene.shelf
    if shelf is None:
        return False
    return shelf.covers(point[0], point[1], margin=0.08)


def push_out_of_reach(centre: np.ndarray, direction: np.ndarray, length: np.ndarray) -> np.ndarray:
    """How far (m) the hand would go past TOP_DOWN_REACH on the stroke of each push; 0 where it stays within.

    centre: (N, 2) the pushed objects' centres (x, y); direction, length: (N,) the push's parameters. The stroke
    is laid out as ``push`` lays it, for an object NOMINAL_HALF from its centre to its near side. A straight
    stroke is farthest from the base at one of its ends. This is the planner's push-reach check
    (``RelationalPlanner(push_reach=...)``): near the table's edge the start of a push further out, or its end,
    lies beyond the arm.
    """
    d = np.stack([np.cos(direction), np.sin(direction)], -1)  # (N, 2)
    start = centre - d * (NOMINAL_HALF + PUSH_GAP)
    end = start + d * length[:, None]
    farthest = np.maximum(np.linalg.norm(start, axis=-1), np.linalg.norm(end, axis=-1))
    return np.clip(farthest - TOP_DOWN_REACH, 0.0, None)
