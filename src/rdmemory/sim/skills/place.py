"""pick_and_place(object, x, y[, z]): the object's centre set down at (x, y), its bottom at ``z``.

``z`` defaults to whatever surface lies under (x, y), found by a ray cast. Into a container the hand lets go
above the rim.
"""

from __future__ import annotations

import numpy as np

from rdmemory.sim.assets import CONTAINER_GEOMETRY
from rdmemory.sim.skills.control import Controller
from rdmemory.sim.skills.grasping import PLACE_LIFT, carry_height, carry_offset, grasp, release_and_home, segment_box
from rdmemory.sim.skills.status import SkillResult, SkillStatus
from rdmemory.sim.world import World

RIM_CLEARANCE = 0.015  # m between a container's rim and the bottom of an object let go into it




def container_rim(world: World, i: int, x: float, y: float) -> float | None:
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
            return float(segment_box(world, k)[1, 2])
    return None


def pick_and_place(
    ctrl: Controller, name: str, x: float, y: float, z: float | None = None
) -> SkillResult:
    """Grasp ``name``, carry it, and set its centre down at (x, y) with its bottom at ``z``."""
    w = ctrl.world
    i = w.object_index(name)
    params = (float(x), float(y)) if z is None else (float(x), float(y), float(z))
    body = w.data.body(name).id
    support = ctrl.support_height(x, y, body) if z is None else z
    rim = container_rim(w, i, x, y)
    # Into a container the hand stays above the rim, and touching the container there is not checked.
    held, status, rot = grasp(ctrl, i, np.array([x, y, support]) if rim is None else None)
    result = SkillResult("pick_and_place", name, params, False, status)
    if not held:
        ctrl.set_gripper(0.04, 0.1)
        ctrl.go_home()
        return result
    offset = carry_offset(ctrl, i)
    box = segment_box(w, i)
    bottom_below_centre = w.object_position(i)[2] - box[0, 2]
    site_target = np.array([x, y, support + bottom_below_centre + PLACE_LIFT]) - offset
    if rim is not None:
        # Let go above the rim: fingers lowered into a pitcher wedge against its walls, and the pitcher
        # rides up with the hand.
        site_target[2] = max(site_target[2], rim + bottom_below_centre + RIM_CLEARANCE - offset[2])
    carry = site_target.copy()
    carry[2] = max(carry_height(w.scene.objects[i]), site_target[2])
    if not ctrl.move(carry, rot) or not ctrl.move(site_target, rot, step=0.05):
        result.status = SkillStatus.UNREACHABLE
        release_and_home(ctrl, rot)
        return result
    if np.linalg.norm(carry_offset(ctrl, i) - offset) > 0.03:
        result.status = SkillStatus.DROPPED
    release_and_home(ctrl, rot)
    if result.status == SkillStatus.OK:
        err = float(np.linalg.norm(w.object_position(i)[:2] - [x, y]))
        result.success = err < 0.05
        result.status = SkillStatus.OK if result.success else SkillStatus.MISPLACED
    return result
