"""What a skill reports: :class:`SkillStatus` and :class:`SkillResult`."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import StrEnum


class SkillStatus(StrEnum):
    """How a skill ended. A ``str`` subclass, so datasets and logs hold the plain word (``"grasp_missed"``)."""

    OK = "ok"  # did what was asked
    UNREACHABLE = "unreachable"  # the IK found no way there
    BLOCKED = "blocked"  # the arm would run into the shelf or the table, or stopped on something on its way
    NOT_GRASPABLE = "not_graspable"  # too wide for the fingers, or a container lying on its side
    GRASP_MISSED = "grasp_missed"  # the fingers closed on nothing, or the object stayed down when the hand rose
    DROPPED = "dropped"  # the object left the hand on the way
    MISPLACED = "misplaced"  # set down more than 5 cm from the target
    MISSED = "missed"  # a push moved its object less than 30% of the stroke
    CARRIED = "carried"  # a push left its object in the hand
    NOT_A_CONTAINER = "not_a_container"  # pick_and_dump of an object that is not a container
    PARTIAL_TURN = "partial_turn"  # the wrist could not turn far enough to dump
    NOT_EMPTIED = "not_emptied"  # a dump after which what was inside the container is inside it still


@dataclass
class SkillResult:
    skill: str
    object: str
    params: tuple[float, ...]
    success: bool
    status: SkillStatus

    def to_dict(self) -> dict:
        d = asdict(self)
        d["params"] = list(self.params)
        d["status"] = str(self.status)
        return d
