"""The words every package shares: the skills, the nine relations and the bounds of the skills' parameters.

Dependency-free on purpose: the simulator, the datasets, the tracker, the model and the planner all import it,
and importing it loads nothing else (no MuJoCo, no torch).
"""

from __future__ import annotations

from enum import IntEnum


class Skill(IntEnum):
    """The three skills, by the index the datasets store and the model's per-skill modules are ordered by."""

    PUSH = 0
    PICK_AND_PLACE = 1
    PICK_AND_DUMP = 2

    @property
    def label(self) -> str:
        """The name written in datasets, recordings and plans: ``push``, ``pick_and_place``, ``pick_and_dump``."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> Skill:
        try:
            return cls[label.upper()]
        except (KeyError, AttributeError):
            raise ValueError(f"unknown skill {label!r}; use one of {SKILLS}") from None


SKILLS = tuple(s.label for s in Skill)
# How many continuous parameters each skill takes: push (direction, length), pick_and_place (x, y[, z]),
# pick_and_dump (x, y).
SKILL_PARAMS = {Skill.PUSH: (2,), Skill.PICK_AND_PLACE: (2, 3), Skill.PICK_AND_DUMP: (2,)}

# Read "i is <relation> j", e.g. left(i, j): i is left of j. The rules are in sim/relations.py and
# docs/relations.md; the order is the model's relation-decoder output order.
RELATIONS = ("left", "right", "front", "behind", "above", "below", "contact", "boundary", "inside")


def relation_index(name: str) -> int:
    try:
        return RELATIONS.index(name)
    except ValueError:
        raise ValueError(f"unknown relation {name!r}; use one of {RELATIONS}") from None


# Where scenes place objects and the skills send them (world frame, m): x_min, x_max, y_min, y_max. The planner
# searches inside these bounds too: past what the training data holds the model extrapolates, and CEM exploits it.
WORKSPACE = (0.32, 0.64, -0.30, 0.30)
RANDOM_PUSH = (0.05, 0.15)  # m, length of a random push
ASIDE_PUSH = (0.15, 0.20)  # m, length of the push that moves an occluder aside
EDGE_PUSH_MAX = 0.30  # m; an edge push's longest: longer than a random push, so most objects reach the boundary band
