"""pick_and_dump(container, x, y): the container carried to (x, y), turned so its contents fall out, set down.

Joint 7 turns by 180 degrees and back; the container is set down a hand's length back along the approach, not
onto what just fell out of it.
"""

from __future__ import annotations

import numpy as np

from rdmemory.sim.skills.control import Controller
from rdmemory.sim.skills.grasping import (
    CARRY_HEIGHT,
    PLACE_LIFT,
    SIDE_CARRY_HEIGHT,
    carry_offset,
    grasp,
    release_and_home,
    segment_box,
)
from rdmemory.sim.skills.status import SkillResult, SkillStatus
from rdmemory.sim.world import World
from rdmemory.vocabulary import relation_index

DUMP_SETBACK = 0.10  # m between where contents are dumped and where the container is set down


def contents(world: World, i: int) -> list[int]:
    """The segments ``inside`` container object i right now, by the labels' own rule (``sim.relations``)."""
    rel = world.label_relations()
    return [int(s) for s in np.flatnonzero(rel[:, world.scene.n_env + i, relation_index("inside")])]


def pick_and_dump(ctrl: Controller, name: str, x: float, y: float) -> SkillResult:
    """Carry container ``name`` to (x, y), turn joint 7 by 180 deg, turn back, set it down.

    Judged by where the contents end up: it succeeds when what was inside the container before is inside it no
    longer, even where the container could not be set down afterwards (``OK``; it stays where physics left it).
    Contents still inside after the turn are ``NOT_EMPTIED`` (``PARTIAL_TURN`` where the wrist could not turn
    far enough). An empty container succeeds on a full turn."""
    w = ctrl.world
    i = w.object_index(name)
    result = SkillResult("pick_and_dump", name, (float(x), float(y)), False, SkillStatus.NOT_A_CONTAINER)
    if not w.scene.objects[i].is_container:
        ctrl.go_home()
        return result
    before = contents(w, i)
    held, status, rot = grasp(ctrl, i)
    result.status = status
    if not held:
        ctrl.set_gripper(0.04, 0.1)
        ctrl.go_home()
        return result
    offset = carry_offset(ctrl, i)
    # As high as the side grasp reaches there: the contents fall clear of the turned container.
    for height in (CARRY_HEIGHT, SIDE_CARRY_HEIGHT):
        if ctrl.move(np.array([x, y, height]) - [offset[0], offset[1], 0.0], rot):
            break
    else:
        result.status = SkillStatus.UNREACHABLE
        release_and_home(ctrl, rot)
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
    box = segment_box(w, i)
    bottom_below_centre = w.object_position(i)[2] - box[0, 2]
    offset = carry_offset(ctrl, i)
    # Set it down a hand's length back along the approach (towards the tab side), not onto what just fell
    # out of it.
    x, y = np.array([x, y]) - rot[:2, 2] * DUMP_SETBACK
    down = np.array([x, y, ctrl.support_height(x, y, w.data.body(name).id) + bottom_below_centre])
    down = down + [0, 0, PLACE_LIFT] - offset
    ctrl.move(down, rot, step=0.05)  # where it cannot be set down there, it stays where it is let go
    release_and_home(ctrl, rot)
    full_turn = abs(turn) > 0.8 * np.pi
    result.success = not set(before) & set(contents(w, i)) if before else full_turn
    result.status = (SkillStatus.OK if result.success else SkillStatus.NOT_EMPTIED if full_turn
                     else SkillStatus.PARTIAL_TURN)
    return result
