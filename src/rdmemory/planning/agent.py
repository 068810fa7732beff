"""The robot's side of the closed loop: remember what the tracker saw, plan from the memory, learn from failures.

:class:`Agent` works on tracker IDs and point clouds alone and never touches a simulator, so the same code runs
in ``rdmemory run`` (simulated key frames) and ``rdmemory replay`` (a recorded camera). Each key frame the
caller hands it the tracked segments and the skill that led to them (:meth:`Agent.perceive`); it asks for the
next plan (:meth:`Agent.plan`) and reports how the executed step ended (:meth:`Agent.record`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rdmemory.models.memory import ObjectMemory, update_memory
from rdmemory.models.relational import RelationalDynamics
from rdmemory.perception.tracking import FrameAction
from rdmemory.planning.goals import Goal
from rdmemory.planning.planner import PlannerConfig, PlanResult, PushReach, RelationalPlanner
from rdmemory.vocabulary import Skill

# Execution results after which the scene is as it was, and how many in a row on one (skill, object) pair
# exclude that pair from replanning: unreachable, not graspable and blocked (found before the arm moves, or the
# hand stopped on something on its way down) fail again almost surely; a missed grasp or a push that moved its
# object less than 30% of the stroke leave the scene nearly as it was and often work on the second try.
NO_EFFECT_LIMIT = {"unreachable": 1, "blocked": 1, "not_graspable": 1, "grasp_missed": 2, "missed": 2}


@dataclass
class FailedPairs:
    """(skill, tracker ID) pairs the arm failed to execute with no effect on the scene, and which of them
    the planner must leave out; forgotten as soon as a step changes the scene. A "blocked" pair (where the
    object lies, the arm would hit the shelf or the table) stays out until a step acts on that object: an object
    pushed under the shelf would otherwise be planned to be picked again as soon as anything else moved.

    An "unfulfilled" pair did what was asked, in a plan of that one step predicted to reach the goal, and
    the goal does not hold: the model is wrong about that step here, and would plan it again from the state
    it leads to. It stays out until a step on another pair changes the scene."""

    streak: dict[tuple[str, int], int] = field(default_factory=dict)
    excluded: set[tuple[str, int]] = field(default_factory=set)
    blocked: set[tuple[str, int]] = field(default_factory=set)
    unfulfilled: set[tuple[str, int]] = field(default_factory=set)

    def record(self, skill: str, track_id: int, status: str) -> None:
        pair = (skill, track_id)
        if status not in NO_EFFECT_LIMIT:
            self.streak.clear()
            self.blocked = {p for p in self.blocked if p[1] != track_id}
            self.unfulfilled &= {pair}
            self.excluded = self.blocked | self.unfulfilled
            return
        if status == "blocked":
            self.blocked.add(pair)
        self.streak[pair] = self.streak.get(pair, 0) + 1
        if self.streak[pair] >= NO_EFFECT_LIMIT[status]:
            self.excluded.add(pair)

    def record_unfulfilled(self, skill: str, track_id: int) -> None:
        """The pair just recorded as "ok" was a one-step plan predicted to reach the goal, which does not hold."""
        self.unfulfilled.add((skill, track_id))
        self.excluded.add((skill, track_id))


def executed_action(skill: str, track_id: int, params) -> tuple[FrameAction, tuple[int, int, np.ndarray]]:
    """An executed skill as the tracker takes it and as the memory takes it (parameters padded to 3)."""
    k, theta = Skill.from_label(skill), np.asarray(params, float)
    return FrameAction(k, track_id, theta), (k, track_id, np.r_[theta, np.full(3 - len(theta), np.nan)])


def memory_step(model: RelationalDynamics, memory: ObjectMemory, segments: dict[int, np.ndarray],
                action: tuple[int, int, np.ndarray] | None) -> ObjectMemory:
    """``update_memory`` for a live frame, whose action may be unknown (None after the first frame)."""
    if memory.carry is not None and action is None:
        # The memory steps on an action every frame; when the acted-on object never had a track, a push of
        # length 0 stands in for it.
        action = (Skill.PUSH, next(iter(memory.slots)), np.array([0.0, 0.0, np.nan]))
    return update_memory(model, memory, segments, action)


def seen_outside(segments: dict[int, np.ndarray]) -> set[int]:
    """The tracks whose observed centroid (x, y) lies over no larger track's observed footprint (its x, y
    bounds): plainly not inside any of them. ``segments``: track ID -> (N, 3) world points, movable objects
    in view only (an object inside the bowl lies within the bowl's footprint; one inside the pitcher is hidden).
    """
    boxes = {t: (p[:, :2].min(0), p[:, :2].max(0)) for t, p in segments.items() if len(p)}
    area = {t: float(np.prod(hi - lo)) for t, (lo, hi) in boxes.items()}
    out = set()
    for t in boxes:
        c = segments[t][:, :2].mean(0)
        if not any(u != t and area[u] > area[t] and np.all(c >= lo) and np.all(c <= hi)
                   for u, (lo, hi) in boxes.items()):
            out.add(t)
    return out


@dataclass(frozen=True)
class AgentConfig:
    """How the agent remembers and plans (DOOM and LOOM options are ignored by the other memories)."""

    # A remembered object predicted inside the container an action moved moves with the container as it was
    # seen (not in the paper; models.memory.next_state). Measured by ``rdmemory eval planning
    # --no-follow-containers`` against the default (BENCHMARKS.md, "Planning").
    follow_containers: bool = True
    # An object the arm put down out of view (behind the tall box, under the shelf) is remembered where the arm
    # let it go, not where D_p predicts it (not in the paper; models.memory.next_state). D_p can misplace such an
    # object by tens of centimetres.
    follow_placements: bool = True
    # The paper's heuristic refuses to act on an object D_r predicts inside another. An object in view whose
    # observed centroid lies over no larger object's observed footprint is plainly outside: with this on, the
    # heuristic does not refuse it (not in the paper; ``seen_outside``). D_r puts an object touching the pitcher
    # or the tall box inside it at p 0.55-0.85, and the goal's own object could not be moved.
    inside_from_view: bool = True


class Agent:
    """Object memory + planner over tracker IDs: perceive, plan, record; the caller executes the steps."""

    def __init__(self, model: RelationalDynamics, cfg: AgentConfig | None = None,
                 planner: PlannerConfig | None = None, push_reach: PushReach | None = None) -> None:
        cfg = cfg or AgentConfig()
        self.model, self.cfg = model, cfg
        self.memory = ObjectMemory(model.cfg.n_ids, follow_containers=cfg.follow_containers,
                                   follow_placements=cfg.follow_placements)
        self.planner = RelationalPlanner(model, planner or PlannerConfig(), push_reach)
        self.failed = FailedPairs()
        self.in_view: set[int] = set()  # tracks the tracker saw in the last frame
        self.outside: set[int] = set()  # movable tracks in view seen outside every larger one

    def perceive(self, segments: dict[int, np.ndarray], action: tuple[int, int, np.ndarray] | None,
                 movable: set[int] | None = None) -> None:
        """One key frame: tracker ID -> (m, 3) world points of the segments in view, the executed skill that led
        to it as the memory takes it (``executed_action``; None for the first frame or an unknown one) and which
        of those tracks are movable objects (None: all)."""
        self.in_view = set(segments)
        movable = self.in_view if movable is None else movable
        if action is not None and action[1] not in self.memory.slots:
            action = None  # it acted on an object never seen: the memory steps on a stand-in (``memory_step``)
        self.outside = seen_outside({t: p for t, p in segments.items() if t in movable})
        self.memory = memory_step(self.model, self.memory, segments, action)

    def plan(self, goal: Goal, movable: set[int], containers: set[int] = frozenset(),
             never: set[tuple[str, int]] = frozenset()) -> PlanResult:
        """A plan for ``goal`` acting on the ``movable`` tracks in view only (hidden objects move only with their
        container); ``never`` holds (skill, track) pairs never to plan, on top of the failed ones."""
        return self.planner.plan(self.memory, goal, sorted(movable & self.in_view), containers,
                                 self.failed.excluded | never, self.outside if self.cfg.inside_from_view else set())

    def record(self, plan: PlanResult, status: str, goal_holds: bool) -> list[str]:
        """How the plan's first step ended and whether the goal holds now; returns what was learnt, as log lines."""
        step = plan.steps[0]
        self.failed.record(step.skill, step.track_id, status)
        notes = []
        if (step.skill, step.track_id) in self.failed.excluded:
            notes.append(f"  {step.skill}(#{step.track_id}) left out of the next plans until the scene changes")
        if not goal_holds and status == "ok" and len(plan.steps) == 1 and plan.predicted_success:
            self.failed.record_unfulfilled(step.skill, step.track_id)
            notes.append(f"  {step.skill}(#{step.track_id}) did not reach the goal as predicted: left out of the "
                         "next plans until another step changes the scene")
        return notes
