"""push(object, direction, length): the object pushed along heading ``direction`` (rad) by ``length`` (m).

Two finger pads 3 cm apart, across the stroke, push straight (closed fingers let objects slip off). Under the
shelf board a top-down hand cannot follow, so the finger tips push with the hand tipped down. The fingers open
before the hand lifts, so that nothing wedged between the pads rides home (``CARRIED`` if it still does).
"""

from __future__ import annotations

import numpy as np

from rdmemory.sim.robot import TOP_DOWN_REACH, rotation_side, rotation_top_down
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


def push(ctrl: Controller, name: str, direction: float, length: float) -> SkillResult:
    """Push ``name`` along heading ``direction`` (rad, world frame) by ``length`` metres."""
    w = ctrl.world
    i = w.object_index(name)
    result = SkillResult("push", name, (float(direction), float(length)), False, SkillStatus.UNREACHABLE)
    box = segment_box(w, i)
    centre = (box[0] + box[1]) / 2
    d = np.array([np.cos(direction), np.sin(direction), 0.0])
    # Distance from the centre to the box side facing the pusher, along d.
    half = np.abs(d[:2]) @ ((box[1] - box[0])[:2] / 2)
    z = float(np.clip(box[0, 2] + 0.02, 0.02, 0.05))
    start = centre - d * (half + PUSH_GAP)
    start[2] = z
    end = start + d * length
    # Two pads 3 cm apart across the stroke push straight; closed fingers let objects slip off.
    rot = rotation_top_down(wrap_yaw(direction))
    if ends_under_shelf(w, end):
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
    result.status = SkillStatus.OK if result.success else SkillStatus.MISSED
    if w.object_position(i)[2] > centre[2] + 0.05:
        result.success, result.status = False, SkillStatus.CARRIED  # still in the hand, at home
    return result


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
