"""Goals chosen from the simulator's truth, and judged by it: what the closed-loop evaluations ask of the robot.

A goal is posed after the scripted set-up, over objects the tracker has seen at least once, false at that moment
and reachable. :class:`NoGoal` says a set-up left nothing to ask (the trial is skipped, not failed);
:class:`SetupFailed` says a scripted set-up did not produce the situation asked for.
"""

from __future__ import annotations

import numpy as np

from rdmemory.planning.goals import Goal
from rdmemory.planning.planner import PARAM_HIGH, PARAM_LOW
from rdmemory.sim import assets
from rdmemory.sim.observation import KeyFrame
from rdmemory.sim.relations import DIRECTIONAL_AXES, directional
from rdmemory.sim.skills.grasping import lies_on_side
from rdmemory.sim.world import World
from rdmemory.vocabulary import RELATIONS


class NoGoal(ValueError):
    """The set-up left no goal of the asked kind to pose (e.g. it hid nothing): the trial is skipped."""


class SetupFailed(RuntimeError):
    """The scripted set-up did not produce the situation asked for (a missed grasp, nothing hidden)."""


def known_movable(world: World, tracked: set[int]) -> list[int]:
    """The movable segments among ``tracked`` (seen at least once), in segment order."""
    return [s for s in range(world.n_segments) if not world.is_env[s] and s in tracked]


# Where default_goal looks for a spot that would make its relation hold (m): a grid over the planner's placement
# bounds, a spot counting only if the relation also holds 2 cm off it in x and y (the arm places to about that).
GOAL_GRID_STEP = 0.02
GOAL_SPOT_TOLERANCE = 0.02


def placement_spots(world: World, kf: KeyFrame, x: int, h: int, rel: str) -> np.ndarray:
    """(K, 2) table spots inside pick-and-place's bounds where object ``x`` set down (its box as now, on the
    table) makes ``rel(x, h)`` hold robustly: also at ``GOAL_SPOT_TOLERANCE`` off in x and y, clear of the
    shelf board and of the other objects' boxes."""
    (x_lo, y_lo), (x_hi, y_hi) = PARAM_LOW[1], PARAM_HIGH[1]
    gx, gy = np.meshgrid(np.arange(x_lo, x_hi + 1e-9, GOAL_GRID_STEP), np.arange(y_lo, y_hi + 1e-9, GOAL_GRID_STEP))
    spots = np.stack([gx.ravel(), gy.ravel()], axis=1)  # (K, 2)
    half = (kf.boxes[x, 1] - kf.boxes[x, 0]) / 2  # (3,)
    axis, sign = DIRECTIONAL_AXES[rel]
    ok = np.ones(len(spots), bool)
    t = GOAL_SPOT_TOLERANCE
    for dx, dy in ((0, 0), (t, 0), (-t, 0), (0, t), (0, -t)):
        c = np.c_[spots + (dx, dy), np.full(len(spots), half[2])]  # (K, 3) centres, standing on the table
        boxes = np.concatenate([np.stack([c - half, c + half], axis=1), kf.boxes[h][None]])  # (K + 1, 2, 3)
        ok &= directional(boxes, axis, sign)[:-1, -1]
    shelf = world.scene.shelf
    r = float(np.hypot(half[0], half[1]))
    if shelf is not None:
        ok &= ~np.array([shelf.covers(px, py, margin=r) for px, py in spots])
    for o in range(world.n_segments):
        if o == x or world.is_env[o]:
            continue
        lo, hi = kf.boxes[o, 0, :2] - half[:2] - 0.01, kf.boxes[o, 1, :2] + half[:2] + 0.01
        ok &= ~np.all((spots > lo) & (spots < hi), axis=1)
    return spots[ok]


def default_goal(world: World, kf: KeyFrame, tracked: set[int], require_hidden: bool = True) -> str:
    """A directional relation between a visible movable object X and a hidden one H (``rel(X, H)``),
    false right now and reachable: some spot inside pick-and-place's bounds, on the table clear of the shelf
    board and the other objects, makes it hold (``placement_spots``, so that for an object under the shelf
    board a relation that could only hold for X on the board is not asked). :class:`NoGoal` when the set-up
    leaves no such pair.

    Only objects with a track (seen at least once) can be named; X is not a container or occluder (an
    object inside a pitcher cannot be placed beside it), nor under the shelf board (the arm cannot pick it
    there, and what is placed beside it lands on the board). A set-up that hid nothing poses no goal: a goal
    over objects in view does not test the memory. With ``require_hidden`` off, H may be any known movable
    object, hidden ones first.
    """
    names = world.segment_names
    kinds = {o.name: o.shape for o in world.scene.objects}
    movable = known_movable(world, tracked)
    if len(movable) < 2:
        raise NoGoal(f"the set-up left fewer than two known movable objects ({[names[s] for s in movable]})")
    hidden = [s for s in movable if kf.occluded[s]]
    if not hidden and require_hidden:
        raise NoGoal(f"the set-up hid none of the known movable objects ({[names[s] for s in movable]})")
    shelf = world.scene.shelf
    for h in hidden[:1] if require_hidden else hidden + [s for s in movable if not kf.occluded[s]]:
        for x in movable:
            if x == h or kf.occluded[x] or kinds[names[x]] in (*assets.CONTAINERS, *assets.OCCLUDERS):
                continue
            if shelf is not None and shelf.covers(*kf.boxes[x].mean(0)[:2]):
                continue
            for rel in ("left", "right", "front", "behind"):
                if not kf.relations[x, h, RELATIONS.index(rel)] and len(placement_spots(world, kf, x, h, rel)):
                    return f"{rel}({names[x]}, {names[h]})"
    raise NoGoal(f"no visible object can be placed beside {names[hidden[0]] if hidden else 'another'} where it "
                 "is not already")


def _contents(world: World, kf: KeyFrame, tracked: set[int]) -> int:
    """The known object inside the container (object 0) and out of sight; else :class:`SetupFailed`."""
    c = world.scene.n_env
    inside = [s for s in known_movable(world, tracked)
              if s != c and kf.relations[s, c, RELATIONS.index("inside")]]
    if not inside:
        raise SetupFailed("nothing ended up inside the container")
    if not kf.occluded[inside[0]]:
        raise SetupFailed(f"{world.segment_names[inside[0]]} is inside the container but still visible")
    return inside[0]


def _dumpable(world: World) -> None:
    """:class:`SetupFailed` where the set-up left the container (object 0) lying on its side: no skill can pick it
    up to dump it (``sim.skills.grasping.lies_on_side``), so a goal that its contents be back on the table is not
    reachable, as after a missed grasp in the set-up."""
    if lies_on_side(world, 0):
        raise SetupFailed(f"the set-up left {world.scene.objects[0].name} lying on its side: no skill can dump it")


def fig1_goal(kind: str, world: World, kf: KeyFrame, tracked: set[int]) -> str:
    """The goal of a Fig. 1 situation after its set-up, false at that moment; or :class:`SetupFailed`."""
    names = world.segment_names
    kinds = {o.name: o.shape for o in world.scene.objects}
    if kind == "shelf":
        if not any(kf.occluded[s] for s in known_movable(world, tracked)):
            raise SetupFailed("no known object is hidden under the shelf")
        return default_goal(world, kf, tracked)
    if kind in ("container-contact", "container-dump"):
        h = _contents(world, kf, tracked)
        if kind == "container-dump":
            _dumpable(world)
            return f"contact({names[h]}, table)"
        graspable = {o.name for o in world.scene.objects if o.graspable and not o.is_container}
        for x in known_movable(world, tracked):
            if x != h and not kf.occluded[x] and names[x] in graspable:
                return f"contact({names[x]}, {names[h]})"
        raise SetupFailed("no visible graspable object to bring into contact")
    appeared = [s for s in known_movable(world, tracked) if names[s].startswith("novel_") and not kf.occluded[s]
                and kinds[names[s]] not in assets.OCCLUDERS]
    if not appeared:
        raise SetupFailed("pushing the box aside revealed no new object")
    table = names.index("table")
    missing = [s for s in appeared if not kf.relations[s, table, RELATIONS.index("boundary")]]
    if not missing:
        raise SetupFailed("the new object is already at the boundary")
    return " & ".join(f"boundary({names[s]}, table)" for s in missing)


def literals_held(goal: Goal, kf: KeyFrame, segment_of: dict[int, int]) -> list[bool]:
    """Whether each literal of the goal holds by the simulator's true relations (literals over track IDs -> true
    segments); a literal over a track that maps to no segment does not."""
    held = []
    for lit in goal.literals:
        a, b = segment_of.get(lit.a), segment_of.get(lit.b)
        held.append(a is not None and b is not None and bool(kf.relations[a, b, lit.relation_index]) == lit.value)
    return held


def goal_holds(goal: Goal, kf: KeyFrame, segment_of: dict[int, int]) -> bool:
    """The goal judged by the simulator's true relations: every literal holds (``literals_held``)."""
    return all(literals_held(goal, kf, segment_of))


# The planning suite's goal classes (``rdmemory eval planning --classes``): which scenario's scenes each uses,
# which Fig. 1 set-up precedes its goal (None: the scenario's own scripted set-up, stopped before the reveal),
# and what it asks.
GOAL_CLASSES = {
    "beside-hidden": (None, None),  # rel(X, H) beside an object still hidden (default_goal); scenarios cycle
    "contact-contained": ("container", "container-contact"),  # contact(X, H), H inside the moved pitcher
    "dump": ("container", "container-dump"),  # contact(H, table) & !inside(H, C): H back on the table
    "inside": ("container", None),  # inside(X, C): a visible object into the container
    "shelf-board": ("shelf", "shelf"),  # above(X, H) & above(X, shelf): on the board, over the hidden object
    "reveal-boundary": ("behind", "behind"),  # boundary(o, table) for every o but the box, once pushed aside
    "conjunction": (None, None),  # rel(X, H) & !rel(Y, H): a second, negated literal that holds now
}


def _visible_graspable(world: World, kf: KeyFrame, tracked: set[int], skip: tuple[int, ...]) -> list[int]:
    objects = world.scene.objects
    return [s for s in known_movable(world, tracked) if s not in skip and not kf.occluded[s]
            and objects[s - world.scene.n_env].graspable and objects[s - world.scene.n_env].shape
            not in (*assets.CONTAINERS, *assets.OCCLUDERS)]


def class_goal(kind: str, world: World, kf: KeyFrame, tracked: set[int]) -> str:
    """The goal of one of ``GOAL_CLASSES`` after its set-up, false now; :class:`NoGoal` or :class:`SetupFailed`
    where the set-up leaves none."""
    names = world.segment_names
    rel = RELATIONS.index
    if kind == "beside-hidden":
        return default_goal(world, kf, tracked)
    if kind == "contact-contained":
        return fig1_goal("container-contact", world, kf, tracked)
    if kind == "reveal-boundary":
        movable = [s for s in known_movable(world, tracked)
                   if world.scene.objects[s - world.scene.n_env].shape not in assets.OCCLUDERS]
        table = names.index("table")
        if all(kf.relations[s, table, rel("boundary")] for s in movable):
            raise NoGoal("every movable object is at the table's boundary already")
        # The objects the tall box hid and the others, not the tall box itself: in the paper's task the occluder is
        # gone from the table once pushed, and here it stays, tall and thin, and a push to the edge topples it.
        return " & ".join(f"boundary({names[s]}, table)" for s in movable)
    if kind == "dump":
        h, c = _contents(world, kf, tracked), world.scene.n_env
        _dumpable(world)
        return f"contact({names[h]}, table) & !inside({names[h]}, {names[c]})"
    if kind == "inside":
        c = world.scene.n_env
        xs = [s for s in _visible_graspable(world, kf, tracked, (c,)) if not kf.relations[s, c, rel("inside")]]
        if not xs:
            raise NoGoal("no visible object to put into the container")
        return f"inside({names[xs[0]]}, {names[c]})"
    if kind == "shelf-board":
        shelf = names.index("shelf")
        hidden = [s for s in known_movable(world, tracked) if kf.occluded[s] and kf.relations[s, shelf, rel("below")]]
        if not hidden:
            raise SetupFailed("no known object is hidden under the shelf board")
        xs = _visible_graspable(world, kf, tracked, (hidden[0],))
        if not xs:
            raise NoGoal("no visible object to set on the shelf board")
        return f"above({names[xs[0]]}, {names[hidden[0]]}) & above({names[xs[0]]}, shelf)"
    if kind == "conjunction":
        first = default_goal(world, kf, tracked)
        r, args = first.split("(")
        x, h = (a.strip() for a in args.rstrip(")").split(","))
        ix, ih = names.index(x), names.index(h)
        for y in known_movable(world, tracked):
            if y not in (ix, ih) and not kf.occluded[y] and not kf.relations[y, ih, rel(r)]:
                return f"{first} & !{r}({names[y]}, {h})"
        raise NoGoal(f"no second object for a negated {r}(., {h})")
    raise ValueError(f"unknown goal class {kind!r}; use one of {tuple(GOAL_CLASSES)}")
