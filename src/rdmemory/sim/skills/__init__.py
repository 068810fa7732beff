"""The three skills (push, pick-and-place, pick-and-dump), executed by the arm with physics on.

- ``control``: :class:`Controller`, the arm through Cartesian waypoints (IK, joint-space tracking, collision
  checks on a scratch copy of the state);
- ``grasping``: top-down and tab grasps, lifting and letting go;
- ``push``, ``place``, ``dump``: the skills;
- ``status``: :class:`SkillStatus` and :class:`SkillResult`;
- :func:`execute`: a skill by name, as datasets and plans write it.

Nothing is teleported: a missed grasp or a dropped object is reported in :class:`SkillResult` and the world stays
as physics left it. Grasps check the planned arm for collisions first and pick a grasp yaw, a tilt of the hand or
an arm posture that keeps off the shelf, the table and (where it can) other objects; where none does, or a move
ends short of its target, the skill stops ``BLOCKED`` before closing the hand. A top-down pick whose fingers slip
off closes once more at another yaw before it reports ``GRASP_MISSED``. Every skill ends with the arm back at its
home pose, where the key frame is taken.

Skill parameters (``theta`` in the paper), all in the world frame, metres / radians:
- push(object, direction, length): push the object along heading ``direction`` by ``length``.
- pick_and_place(object, x, y[, z]): put the object's centre at (x, y); ``z`` is the height of its
  bottom (default: on whatever surface is under (x, y), found by a ray cast).
- pick_and_dump(container, x, y): carry the container to (x, y), turn joint 7 by 180 degrees so its
  contents fall out, turn back, set it down there.
"""

from __future__ import annotations

from rdmemory.sim.skills.control import Controller
from rdmemory.sim.skills.dump import pick_and_dump
from rdmemory.sim.skills.place import pick_and_place
from rdmemory.sim.skills.push import PUSH_GAP, SHELF_PUSH_BACK, push, push_out_of_reach
from rdmemory.sim.skills.status import SkillResult, SkillStatus
from rdmemory.vocabulary import SKILL_PARAMS, SKILLS, Skill

__all__ = ["PUSH_GAP", "SHELF_PUSH_BACK", "Controller", "SkillResult", "SkillStatus", "execute", "pick_and_dump",
           "pick_and_place", "push", "push_out_of_reach"]

_SIGNATURE = {Skill.PUSH: "(direction, length)", Skill.PICK_AND_PLACE: "(x, y[, z])", Skill.PICK_AND_DUMP: "(x, y)"}


def execute(ctrl: Controller, skill: str, name: str, params: tuple[float, ...]) -> SkillResult:
    """Run ``skill`` (a name of ``vocabulary.SKILLS``) on object ``name`` with its continuous parameters."""
    if skill not in SKILLS:
        raise ValueError(f"unknown skill {skill!r}; use one of {SKILLS}")
    k = Skill.from_label(skill)
    if len(params) not in SKILL_PARAMS[k]:
        raise ValueError(f"{skill} takes {_SIGNATURE[k]}, got {params!r}")
    run = {Skill.PUSH: push, Skill.PICK_AND_PLACE: pick_and_place, Skill.PICK_AND_DUMP: pick_and_dump}[k]
    return run(ctrl, name, *params)
