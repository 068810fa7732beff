"""Scene sampling and scripted episode generators.

An episode is a scene plus a sequence of skills chosen step by step by a scripted policy that
reads the simulator's state (only data generation may look at ground truth). Scenarios:

- ``random``: random skills with random parameters on random objects.
- ``shelf``: push an object under the shelf (it disappears), then distractors, then a follow-up.
- ``container``: put an object into the bowl or pitcher, distractors, carry the container (the
  object moves with it), dump it (the object reappears).
- ``behind``: place an object behind a tall box as seen from the camera, distractors, then push
  the box away (the object reappears). A second object may start hidden behind the box: when the
  box moves it appears for the first time (a novel object).
- ``carry``: put an object into the pitcher, carry the pitcher 1 to 3 times (the object moves while
  hidden, which only a memory that moves it gets right), dump it.
- ``near``: skills aimed at the targets the other scenarios aim at exactly (a container's cavity, the shelf
  board, the table's boundary band) plus an offset drawn across where the relation stops holding (near misses),
  and the moves of a container the others never make (pushed while it holds something, set down by an object).
- ``contained``: put an object into the pitcher, carry the pitcher 0 to 2 times, then set a second object down
  about the pitcher's cavity (on the hidden object, or off it by up to ``CONTAINED_OFFSET``), sometimes carry the
  pitcher once more, sometimes dump it: an object touching one hidden in a moved container, and where that stops.
- ``pushed``: put an object into the pitcher, carry it 0 or 1 times, push the pitcher 1 to 3 times (any direction,
  as long as the planner's pushes), sometimes dump it unless the pushes left it lying on its side: what a push does
  to what a container holds (it moves with the container, hidden; a push may topple the pitcher, and rarely spill
  it).

``distractors`` actions act only on objects that are neither hidden nor hiding something, and keep their
pushes and placements ``SPARE_DISTANCE`` from those.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from rdmemory.sim import assets
from rdmemory.sim.camera import CameraSpec
from rdmemory.sim.skills import PUSH_GAP, SHELF_PUSH_BACK
from rdmemory.sim.skills.grasping import lies_on_side
from rdmemory.sim.world import SHELF_BOARD_HALF, TABLE_CENTER, TABLE_HALF, ObjectPose, SceneSpec, ShelfSpec, World
from rdmemory.vocabulary import ASIDE_PUSH, EDGE_PUSH_MAX, RANDOM_PUSH, WORKSPACE

SCENARIOS = ("random", "shelf", "container", "behind", "carry", "near", "contained", "pushed", "edge")
# Gap between the tall box's back face and an object placed behind it. The hand is ~3 cm wide on either
# side of the fingers: at 2.5 cm it pressed on the box while releasing and toppled it in 5 of 12 test
# episodes (placed and hidden: 3 of 12); at 7 cm it toppled 1 of 12 (a missed grasp; placed and hidden: 7).
BEHIND_GAP = 0.07
# A novel object starts right behind the box (no hand goes there), so that an object placed behind it later
# mostly lands beside it rather than on it (at 3 cm, as before, the two spots nearly coincided).
NOVEL_GAP = 0.01
# The relations the paper's tasks ask for most rarely arise from uniform random actions: boundary(obj, table)
# needs an object within 10 cm of the table's edge, outside the placement bounds, and inside(obj, container) a
# placement onto a few square centimetres. Random actions therefore send this share of pushes towards the nearest
# table edge (the centre ending EDGE_BAND m from it) and of placements into a container (one that is not spared).
EDGE_PUSH_SHARE = 0.5
# This share of the objects of a ``random`` or ``near`` scene start in that band: pushes away from the edge.
EDGE_START_SHARE = 0.15
EDGE_BAND = (0.05, 0.09)
INTO_CONTAINER_SHARE = 0.3
# The other scenarios aim a placement into a container at its cavity centre and an edge push into the boundary
# band, so the data holds almost no near misses (of 541 placements in container scenes of 1500 training episodes,
# 390 aimed within 4 cm of a cavity and 21 at 4-12 cm). A model trained on them predicts inside(obj, container)
# for every placement near a container, and the planner's search finds exactly those. Nor do they move a
# container that holds something other than by carrying it, or set a container down beside an object; the
# planner, asked to take an object out of a container or to put one in, pushed the container away or set it down
# over the object, which the model never saw go wrong. ``near`` aims each skill at such a target plus an offset:
# placements NEAR_PLACE_OFFSET m from a cavity centre or the shelf board's centre (in a uniform direction), edge
# pushes lengthened or shortened by NEAR_PUSH_CHANGE m, pushes of a container (whatever it holds) in any direction,
# and a container set down NEAR_PLACE_OFFSET m from a small object.
NEAR_PLACE_OFFSET = (0.0, 0.14)
NEAR_BOARD_OFFSET = (0.0, 0.18)  # the board is 26 x 22 cm: from its middle to past its edges
NEAR_PUSH_CHANGE = (-0.12, 0.06)
# ``edge`` pushes an object on the table towards its nearest reachable edge at every step, the edge push lengthened
# or shortened by EDGE_PUSH_CHANGE m: short of the band, into it, and past the edge, where the object falls off.
# No other scenario pushes past the edge (an edge push ends about 4 cm short of its aim, 9-13 cm from the edge), so a
# model trained on them puts an object pushed past the edge at the edge, and D_r still reads boundary(o, table) at
# p 0.8-0.9 there; planning reveal-boundary, LOOM pushed 12 of its 27 failed literals off the table
# (BENCHMARKS.md, "reveal-boundary").
EDGE_PUSH_CHANGE = (-0.10, 0.16)
# What a ``near`` step aims at: placing into a container, onto the board (with a shelf), an edge push, pushing a
# container, setting a container down beside a small object.
NEAR_SHARES = {"container": 0.4, "board": 0.15, "edge": 0.2, "push_container": 0.15, "cover": 0.1}
# ``contact(X, H)`` with H inside a container - the Fig. 1 task of touching the object hidden in the moved pitcher -
# holds for 30 pairs in the 27,653 key frames of ``train`` and 267 in the 6000 of ``train-near``
# (``benchmarks/contained_contact.py``): no other scenario aims a second object at a container that holds one.
# ``contained`` does, aimed at the cavity centre plus an offset in a uniform direction: with probability
# CONTAINED_EXACT_SHARE within CONTAINED_EXACT m (onto the hidden object), otherwise up to CONTAINED_OFFSET m (on the
# rim, beside the pitcher: where the contact stops).
CONTAINED_EXACT_SHARE = 0.5
CONTAINED_EXACT = 0.02
CONTAINED_OFFSET = 0.12
# Over the first 600 episodes of each training split a container is pushed while it holds something 135 times (all
# but 3 in ``train-near``) against 2259 carries and 1244 dumps (``benchmarks/container_moves.py``). A model trained
# on them predicts that pushing the pitcher puts what it hides on the table (p 0.64-1.00), and CEM, asked to dump
# it, pushes: in 8 of DOOM's 12 lost dump trials of the task suite. ``pushed`` pushes a pitcher that holds an
# object PUSHED_PUSHES times, each RANDOM_PUSH[0] to ASIDE_PUSH[1] m long (the planner's push lengths). The same
# holds for where a container that holds something is carried or dumped: the scripted scenarios send it to
# x >= 0.5 (where the side grasp works), and of the 1244 contents dumped in those episodes 1 aimed nearer; a model
# refitted with pushes alone had the planner dump at x = 0.32, the bound, where the dump fails. ``pushed`` aims its
# carry and its dump anywhere in the bounds. In DOOM's second D_r refit this data did not raise the dump goals
# reached (BENCHMARKS.md, "Ablation: train-pushed in the D_r refit").
PUSHED_PUSHES = (1, 3)
Action = tuple[str, str, tuple[float, ...]]


@dataclass(frozen=True)
class EpisodeConfig:
    scenario: str
    n_segments: int  # including the environment segments (table, shelf)
    distractors: int = 0
    shapes: tuple[str, ...] = assets.TRAIN_SHAPES
    random_steps: int = 4
    # The container of a ``container`` scene: "" draws the bowl or the pitcher (as the datasets do); a planning
    # set-up names "pitcher", the one that hides what is put in it.
    container: str = ""

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; use one of {SCENARIOS}")
        if self.container not in ("", *assets.CONTAINERS):
            raise ValueError(f"container must be '' (either) or one of {assets.CONTAINERS}, got {self.container!r}")
        if not 3 <= self.n_segments <= 8:
            raise ValueError(f"n_segments must be in [3, 8], got {self.n_segments}")
        if not 0 <= self.distractors <= 5:
            raise ValueError(f"distractors must be in [0, 5], got {self.distractors}")


def _anywhere(rng: np.random.Generator) -> tuple[float, float]:
    """A uniform point of the planner's placement bounds (``WORKSPACE``)."""
    return float(rng.uniform(WORKSPACE[0], WORKSPACE[1])), float(rng.uniform(WORKSPACE[2], WORKSPACE[3]))


def _footprint(obj: assets.ObjectSpec) -> float:
    return float(np.hypot(obj.half_extents[0], obj.half_extents[1]))


def _place(
    rng: np.random.Generator,
    objs: list[assets.ObjectSpec],
    fixed: dict[int, ObjectPose],
    shelf: ShelfSpec | None,
    edge_share: float = 0.0,
) -> list[ObjectPose] | None:
    """Collision-free poses on the table for every object not already in ``fixed``; each with probability
    ``edge_share`` in the band along the table's left or right edge where ``boundary(obj, table)`` holds."""
    poses: dict[int, ObjectPose] = dict(fixed)
    for i, obj in enumerate(objs):
        if i in poses:
            continue
        at_edge = rng.random() < edge_share
        for _ in range(200):
            x, y = _anywhere(rng)
            if at_edge:
                y = (TABLE_HALF[1] - rng.uniform(*EDGE_BAND)) * (1 if rng.random() < 0.5 else -1) + TABLE_CENTER[1]
            r = _footprint(obj)
            if shelf is not None and shelf.covers(x, y, margin=r + 0.02):
                continue
            if all(
                np.hypot(x - p.x, y - p.y) > r + _footprint(objs[j]) + 0.025
                for j, p in poses.items()
            ):
                poses[i] = ObjectPose(x, y, float(rng.uniform(-np.pi, np.pi)))
                break
        else:
            return None
    return [poses[i] for i in range(len(objs))]


def _toward_camera(camera: CameraSpec, x: float, y: float) -> np.ndarray:
    d = np.array([camera.position[0] - x, camera.position[1] - y])
    return d / np.linalg.norm(d)


def sample_scene(rng: np.random.Generator, cfg: EpisodeConfig, camera: CameraSpec) -> SceneSpec:
    """A random scene with ``cfg.n_segments`` segments that suits ``cfg.scenario``."""
    for _ in range(50):
        want_shelf = cfg.scenario == "shelf" or (cfg.scenario in ("random", "near") and rng.random() < 0.5)
        shelf = ShelfSpec(x=float(rng.uniform(0.52, 0.58)), y=float(rng.uniform(0.25, 0.29)))
        shelf = shelf if want_shelf else None
        n_obj = cfg.n_segments - (2 if shelf else 1)
        objs: list[assets.ObjectSpec] = []
        fixed: dict[int, ObjectPose] = {}
        if (cfg.scenario in ("container", "carry", "near", "contained", "pushed")
                or (cfg.scenario == "random" and rng.random() < 0.4)):
            kind = "pitcher" if cfg.scenario in ("carry", "contained", "pushed") else assets.CONTAINERS[rng.integers(2)]
            kind = cfg.container if cfg.scenario == "container" and cfg.container else kind
            objs.append(assets.make_container(rng, kind, f"{kind}_0"))
            # Tab towards the robot so the side grasp can reach it.
            # The side grasp of the tab reaches from x = 0.5 on (the arm folds too much nearer).
            x, y = rng.uniform(0.5, 0.6), rng.uniform(-0.18, 0.12)
            fixed[0] = ObjectPose(float(x), float(y), float(np.arctan2(y, x)))
        if cfg.scenario == "behind":
            objs.append(assets.make_occluder(rng, "tall_box_0"))
            x, y = rng.uniform(0.52, 0.6), rng.uniform(-0.2, 0.05)
            u = _toward_camera(camera, x, y)
            fixed[0] = ObjectPose(float(x), float(y), float(np.arctan2(u[1], u[0])))
            if n_obj >= 3 and rng.random() < 0.5:
                # A novel object, hidden from the first frame on.
                novel = assets.sample_object(rng, cfg.shapes, "novel_0")
                back = np.array([x, y]) - u * (objs[0].half_extents[0] + NOVEL_GAP + _footprint(novel))
                objs.append(novel)
                fixed[1] = ObjectPose(float(back[0]), float(back[1]), float(np.arctan2(u[1], u[0])))
        while len(objs) < n_obj:
            objs.append(assets.sample_object(rng, cfg.shapes, f"obj_{len(objs)}"))
        if cfg.scenario == "shelf":
            # The object to hide starts beside the shelf's open inner side, in the camera's view
            # (the region between the shelf and the robot is in the shelf's shadow).
            i = len(fixed)
            y0 = shelf.y - SHELF_BOARD_HALF[1]
            fixed[i] = ObjectPose(
                float(shelf.x + rng.uniform(-0.05, 0.05)), float(y0 - rng.uniform(0.09, 0.13)),
                float(rng.uniform(-0.3, 0.3)),
            )
        if len(objs) > n_obj:
            continue
        poses = _place(rng, objs, fixed, shelf, EDGE_START_SHARE if cfg.scenario in ("random", "near", "edge") else 0.0)
        if poses is not None:
            return SceneSpec(tuple(objs), tuple(poses), shelf=shelf, camera=camera)
    raise RuntimeError(f"could not place a scene for {cfg}")


# A distractor keeps this far (m, centre to centre in xy) from what hides or is hidden: its push's stroke (from
# the hand's start behind the object to where the object is sent) and its placement. Without it a push of a
# neighbour knocked the hiding tall box over.
SPARE_DISTANCE = 0.14
SPARE_TRIES = 20


def random_action(
    rng: np.random.Generator, world: World, candidates: list[str] | None = None, spare: tuple[str, ...] = ()
) -> Action:
    """A random skill with random parameters on one of ``candidates`` (default: any object). The push or
    placement keeps ``SPARE_DISTANCE`` from the objects named in ``spare`` (hidden or hiding), where a draw of
    ``SPARE_TRIES`` allows."""
    action = _random_action(rng, world, candidates, spare)
    if not spare:
        return action
    keep = [world.object_position(world.object_index(n))[:2] for n in spare]
    for _ in range(SPARE_TRIES):
        if _clear_of(world, action, keep):
            return action
        action = _random_action(rng, world, candidates, spare)
    return action


def _clear_of(world: World, action: Action, keep: list[np.ndarray]) -> bool:
    """Whether a push's stroke or a placement's target stays ``SPARE_DISTANCE`` from every point of ``keep``."""
    skill, name, params = action
    if skill == "push":
        p = world.object_position(world.object_index(name))[:2]
        d = np.array([np.cos(params[0]), np.sin(params[0])])
        a, b = p - d * (PUSH_GAP + 0.05), p + d * params[1]  # the hand's start behind it, where it is sent
    else:
        a = b = np.asarray(params[:2], float)
    for k in keep:
        t = np.clip(np.dot(k - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
        if np.linalg.norm(a + t * (b - a) - k) < SPARE_DISTANCE:
            return False
    return True


def _random_action(rng: np.random.Generator, world: World, candidates: list[str] | None,
                   spare: tuple[str, ...] = ()) -> Action:
    names = candidates if candidates is not None else [o.name for o in world.scene.objects]
    name = names[rng.integers(len(names))]
    obj = world.scene.objects[world.object_index(name)]
    kinds = ["push", "pick_and_place"] + (["pick_and_dump"] if obj.is_container else [])
    if not obj.graspable:
        kinds = ["push"]
    skill = kinds[rng.integers(len(kinds))]
    if skill == "push":
        if rng.random() < EDGE_PUSH_SHARE:
            return _edge_push(rng, world, name)
        return skill, name, (float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(*RANDOM_PUSH)))
    containers = [o.name for o in world.scene.objects
                  if o.is_container and o.name != name and o.name not in spare]
    if skill == "pick_and_place" and not obj.is_container and containers and rng.random() < INTO_CONTAINER_SHARE:
        return _into_container(world, name, containers[rng.integers(len(containers))])
    x, y = _anywhere(rng)
    if world.scene.shelf is not None and skill == "pick_and_place" and rng.random() < 0.2:
        # Sometimes onto the shelf board: the "above" and "boundary" relations on the shelf.
        s = world.scene.shelf
        x, y = s.x + float(rng.uniform(-0.05, 0.05)), s.y + float(rng.uniform(-0.04, 0.04))
    return skill, name, (x, y)


def _edge_push(rng: np.random.Generator, world: World, name: str) -> Action:
    """A push of ``name`` towards the nearest of the table's reachable edges (left, right, far), sending its
    centre into the band where ``boundary(name, table)`` holds, as far as a push's length allows."""
    p = world.object_position(world.object_index(name))[:2]
    hi_x = TABLE_CENTER[0] + TABLE_HALF[0]
    lo_y, hi_y = TABLE_CENTER[1] - TABLE_HALF[1], TABLE_CENTER[1] + TABLE_HALF[1]
    # (distance to the edge, direction): left (+y), right (-y), far (+x); the near edge is the robot's.
    edges = [(hi_y - p[1], np.pi / 2), (p[1] - lo_y, -np.pi / 2), (hi_x - p[0], 0.0)]
    dist, direction = min(edges)
    into = float(rng.uniform(*EDGE_BAND))  # how far from the edge the centre is to end
    length = float(np.clip(dist - into, RANDOM_PUSH[0], EDGE_PUSH_MAX))
    return "push", name, (float(direction + rng.uniform(-0.15, 0.15)), length)


def edge_action(rng: np.random.Generator, world: World, names: list[str],
                change: tuple[float, float] = EDGE_PUSH_CHANGE) -> Action:
    """An edge push of one of ``names`` lengthened or shortened by a uniform ``change`` (m, within the pushes'
    bounds): with EDGE_PUSH_CHANGE, one step of the ``edge`` scenario, ending short of the band, in it or past the
    edge; with NEAR_PUSH_CHANGE, the ``near`` scenario's edge push."""
    skill, name, (direction, length) = _edge_push(rng, world, names[rng.integers(len(names))])
    return skill, name, (direction, float(np.clip(length + rng.uniform(*change), RANDOM_PUSH[0], EDGE_PUSH_MAX)))


def near_action(rng: np.random.Generator, world: World) -> Action:
    """One step of the ``near`` scenario (``NEAR_SHARES``): a placement of a graspable non-container object
    about a container's cavity or the shelf board, an edge push of any movable object, each off its exact target
    by a random offset (``NEAR_*``); a push of a container; a container set down near a small object."""
    objs = world.scene.objects
    small = [i for i, o in enumerate(objs) if o.graspable and not o.is_container]
    containers = [i for i, o in enumerate(objs) if o.is_container]
    aims = ["edge"] + (["container", "cover"] if small and containers else []) + (
        ["board"] if small and world.scene.shelf is not None else []) + (["push_container"] if containers else [])
    p = np.array([NEAR_SHARES[a] for a in aims])
    aim = aims[rng.choice(len(aims), p=p / p.sum())]
    if aim == "edge":
        return edge_action(rng, world, [o.name for o in objs], NEAR_PUSH_CHANGE)
    if aim == "push_container":
        k = containers[rng.integers(len(containers))]
        return "push", objs[k].name, (float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(RANDOM_PUSH[0],
                                                                                           ASIDE_PUSH[1])))
    k = containers[rng.integers(len(containers))] if containers else -1
    i = small[rng.integers(len(small))]
    name, offset = (objs[k] if aim == "cover" else objs[i]).name, NEAR_PLACE_OFFSET
    if aim == "container":
        centre = world.object_position(k)[:2] + _tab_free_offset(world, k)
    elif aim == "cover":
        centre = world.object_position(i)[:2]
    else:
        centre, offset = np.array([world.scene.shelf.x, world.scene.shelf.y]), NEAR_BOARD_OFFSET
    angle, r = rng.uniform(-np.pi, np.pi), rng.uniform(*offset)
    return "pick_and_place", name, _off_target(centre, r, angle)


def _off_target(centre: np.ndarray, r: float, angle: float) -> tuple[float, float]:
    """The point ``r`` m from ``centre`` (x, y) in direction ``angle``, kept within the workspace."""
    return (float(np.clip(centre[0] + r * np.cos(angle), WORKSPACE[0], WORKSPACE[1])),
            float(np.clip(centre[1] + r * np.sin(angle), WORKSPACE[2], WORKSPACE[3])))


def _free_spot(
    rng: np.random.Generator, world: World, radius: float, x_min: float = WORKSPACE[0]
) -> tuple[float, float]:
    pos = [world.object_position(i)[:2] for i in range(len(world.scene.objects))]
    for _ in range(100):
        x = float(rng.uniform(x_min, WORKSPACE[1] - 0.02))
        y = float(rng.uniform(WORKSPACE[2], 0.12))
        if all(np.hypot(x - p[0], y - p[1]) > radius + 0.08 for p in pos):
            return x, y
    return x, y


def episode_actions(rng: np.random.Generator, world: World, cfg: EpisodeConfig,
                    reveal: bool = True) -> Iterator[Action]:
    """The scripted policy: yields one action at a time, after the previous one was executed.

    ``reveal=False`` stops before the action that brings the hidden object back into view (the dump, the
    push of the box aside): the set-up of a planning trial, whose goal is about the object still hidden.
    """
    objs = world.scene.objects
    names = [o.name for o in objs]
    if cfg.scenario == "random":
        for _ in range(cfg.random_steps):
            yield random_action(rng, world)
        return
    if cfg.scenario == "near":
        for _ in range(cfg.random_steps):
            yield near_action(rng, world)
        return
    if cfg.scenario == "edge":
        for _ in range(cfg.random_steps):
            on_table = [o.name for i, o in enumerate(objs) if world.object_position(i)[2] > 0.0]
            if not on_table:
                return
            yield edge_action(rng, world, on_table)
        return
    if cfg.scenario == "shelf":
        target = _shelf_target(world)
        yield _under_shelf(rng, world, target)
        others = [n for n in names if n != target]
        if not others:
            return
        for _ in range(cfg.distractors):
            yield random_action(rng, world, others, spare=(target,))
        yield random_action(rng, world, others, spare=(target,))
        return
    if cfg.scenario == "carry":
        small = [n for n in names[1:] if objs[world.object_index(n)].graspable]
        yield _into_container(world, small[rng.integers(len(small))])
        for _ in range(1 + rng.integers(3)):
            yield "pick_and_place", names[0], _free_spot(rng, world, 0.1, x_min=0.5)
        if reveal:
            yield "pick_and_dump", names[0], _free_spot(rng, world, 0.1, x_min=0.5)
        return
    if cfg.scenario == "contained":
        yield from _contained_actions(rng, world, reveal)
        return
    if cfg.scenario == "pushed":
        yield from _pushed_actions(rng, world, reveal)
        return
    if cfg.scenario == "container":
        cont = names[0]
        small = [n for n in names[1:] if objs[world.object_index(n)].graspable]
        target = small[rng.integers(len(small))]
        yield _into_container(world, target)
        others = [n for n in names if n not in (cont, target)]
        for _ in range(cfg.distractors if others else 0):
            yield random_action(rng, world, others, spare=(cont, target))
        if rng.random() < 0.5:
            x, y = _free_spot(rng, world, 0.1, x_min=0.5)
            yield "pick_and_place", cont, (x, y)
        if reveal:
            x, y = _free_spot(rng, world, 0.1, x_min=0.5)
            yield "pick_and_dump", cont, (x, y)
        return
    if cfg.scenario == "behind":
        occ = names[0]
        hidden_from_start = [n for n in names if n.startswith("novel_")]
        small = [
            n for n in names[1:] if n not in hidden_from_start and objs[world.object_index(n)].graspable
        ]
        o = world.object_position(0)
        u = _toward_camera(world.scene.camera, o[0], o[1])
        if small:
            target = small[rng.integers(len(small))]
            yield "pick_and_place", target, behind_spot(world, target)
        else:
            target = None
        others = [n for n in names if n not in (occ, target, *hidden_from_start)]
        for _ in range(cfg.distractors):
            if others:
                yield random_action(rng, world, others, spare=(occ, *([target] if target else []),
                                                               *hidden_from_start))
        if reveal:
            yield _push_aside(rng, world, u)
        return


def _contained_actions(rng: np.random.Generator, world: World, reveal: bool) -> Iterator[Action]:
    """The ``contained`` scenario: H into the pitcher (object 0), 0-2 carries, a second object X set down about
    the cavity (``CONTAINED_*``), then a carry of the pitcher (if fewer than two came before) and a dump, each
    with probability 0.5; at most five skills."""
    objs = world.scene.objects
    names = [o.name for o in objs]
    small = [n for n in names[1:] if objs[world.object_index(n)].graspable]
    hidden = small[rng.integers(len(small))]
    yield _into_container(world, hidden)
    carries = int(rng.integers(3))
    for _ in range(carries):
        yield "pick_and_place", names[0], _free_spot(rng, world, 0.1, x_min=0.5)
    others = [n for n in small if n != hidden]
    if others:
        x = others[rng.integers(len(others))]
        centre = world.object_position(0)[:2] + _tab_free_offset(world, 0)
        r = rng.uniform(0.0, CONTAINED_EXACT if rng.random() < CONTAINED_EXACT_SHARE else CONTAINED_OFFSET)
        angle = rng.uniform(-np.pi, np.pi)
        yield "pick_and_place", x, _off_target(centre, r, angle)
    if carries < 2 and rng.random() < 0.5:
        yield "pick_and_place", names[0], _free_spot(rng, world, 0.1, x_min=0.5)
    if reveal and rng.random() < 0.5:
        yield "pick_and_dump", names[0], _free_spot(rng, world, 0.1, x_min=0.5)


def _pushed_actions(rng: np.random.Generator, world: World, reveal: bool) -> Iterator[Action]:
    """The ``pushed`` scenario: H into the pitcher (object 0), 0 or 1 carries, ``PUSHED_PUSHES`` pushes of the
    pitcher in uniform directions, then, unless the pushes left it lying on its side, a dump with probability 0.5;
    at most six skills. The carry and the dump aim
    anywhere in the planner's bounds (``_anywhere``), not only where they work."""
    objs = world.scene.objects
    names = [o.name for o in objs]
    small = [n for n in names[1:] if objs[world.object_index(n)].graspable]
    yield _into_container(world, small[rng.integers(len(small))])
    if rng.random() < 0.5:
        yield "pick_and_place", names[0], _anywhere(rng)
    for _ in range(int(rng.integers(PUSHED_PUSHES[0], PUSHED_PUSHES[1] + 1))):
        yield "push", names[0], (float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(RANDOM_PUSH[0], ASIDE_PUSH[1])))
    # A push that knocked the pitcher over leaves it lying where no grasp reaches its tab, and the dump would be a
    # no-op (not_graspable) that teaches the model that a dump leaves the contents inside (pushes topple it often:
    # BENCHMARKS.md, "Ablation: delta_l refitted with train-pushed"). The planner is never asked to dump such a
    # pitcher (goal_choice._dumpable).
    if reveal and rng.random() < 0.5 and not lies_on_side(world, 0):
        yield "pick_and_dump", names[0], _anywhere(rng)


# The set-ups of the paper's Fig. 1 situations, each on a scene of the scenario named beside it.
FIG1_SETUPS = {"shelf": "shelf", "container-contact": "container", "container-dump": "container",
               "behind": "behind"}


def fig1_setup(kind: str, rng: np.random.Generator, world: World) -> Iterator[Action]:
    """The scripted actions before planning in one of the Fig. 1 situations (``FIG1_SETUPS``).

    - ``shelf``: push the object in front of the shelf under it, then one distractor push of another.
    - ``container-contact`` / ``container-dump``: put a small object into the container, then move the
      container (the object rides along, unseen when the container is a pitcher).
    - ``behind``: push the tall box aside, so that what it hid appears (for the first time).
    """
    if kind not in FIG1_SETUPS:
        raise ValueError(f"unknown Fig. 1 set-up {kind!r}; use one of {tuple(FIG1_SETUPS)}")
    objs = world.scene.objects
    names = [o.name for o in objs]
    if kind == "shelf":
        target = _shelf_target(world)
        yield _under_shelf(rng, world, target)
        other = [n for n in names if n != target][rng.integers(len(names) - 1)]
        yield "push", other, (float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(0.05, 0.1)))
    elif kind in ("container-contact", "container-dump"):
        small = [n for n in names[1:] if objs[world.object_index(n)].graspable]
        yield _into_container(world, small[rng.integers(len(small))])
        x, y = _free_spot(rng, world, 0.1, x_min=0.5)
        yield "pick_and_place", names[0], (x, y)
    else:
        o = world.object_position(0)
        yield _push_aside(rng, world, _toward_camera(world.scene.camera, o[0], o[1]))


def _under_shelf(rng: np.random.Generator, world: World, target: str) -> Action:
    """A push of ``target`` (in front of the shelf's open side) in under the board."""
    box = world.segment_boxes()[world.scene.n_env + world.object_index(target)]
    inner = world.scene.shelf.y - SHELF_BOARD_HALF[1]
    # The object's near side is aimed this far under the board: the training camera sees the table up to ~4 cm
    # in under its inner edge. The arm gets the object about 4 cm in before its forearm meets the board. (Aiming the
    # far side 6-9 cm in instead leaves the near side 0-3 cm in, in view from the training camera.)
    depth = float(rng.uniform(0.08, 0.10))
    # The stroke starts PUSH_GAP + SHELF_PUSH_BACK before the near side (see skills.push).
    return "push", target, (np.pi / 2, float(inner + depth - box[0, 1] + PUSH_GAP + SHELF_PUSH_BACK))


def behind_spot(world: World, target: str, gap: float = BEHIND_GAP) -> tuple[float, float]:
    """Where to set ``target`` down, ``gap`` behind the tall box (object 0), so that the box hides it from the
    camera."""
    o = world.object_position(0)
    u = _toward_camera(world.scene.camera, o[0], o[1])
    r = _footprint(world.scene.objects[world.object_index(target)])
    spot = o[:2] - u * (world.scene.objects[0].half_extents[0] + gap + r)
    return float(spot[0]), float(spot[1])


def _into_container(world: World, target: str, container: str | None = None) -> Action:
    """Pick ``target`` and place it over the cavity of ``container`` (default: object 0)."""
    k = 0 if container is None else world.object_index(container)
    cx = world.object_position(k)[:2] + _tab_free_offset(world, k)
    return "pick_and_place", target, (float(cx[0]), float(cx[1]))


def _push_aside(rng: np.random.Generator, world: World, u: np.ndarray) -> Action:
    """Push the occluder (object 0) sideways to ``u`` (its direction to the camera), uncovering what is
    behind it."""
    side = np.array([-u[1], u[0]]) * (1 if rng.random() < 0.5 else -1)
    return "push", world.scene.objects[0].name, (float(np.arctan2(side[1], side[0])), float(rng.uniform(*ASIDE_PUSH)))


def _shelf_target(world: World) -> str:
    """The object placed in front of the shelf's open side by :func:`sample_scene`."""
    s = world.scene.shelf
    best, best_d = None, np.inf
    for i, o in enumerate(world.scene.objects):
        p = world.object_position(i)
        d = np.hypot(p[0] - s.x, p[1] - (s.y - SHELF_BOARD_HALF[1] - 0.11))
        if d < best_d:
            best, best_d = o.name, d
    return best


def _tab_free_offset(world: World, k: int = 0) -> np.ndarray:
    """Offset from container ``k``'s body origin to its cavity centre (the tab shifts it)."""
    cont = world.scene.objects[k]
    g = assets.CONTAINER_GEOMETRY[cont.shape]
    rmat = world.data.body(cont.name).xmat.reshape(3, 3)
    return (rmat @ g.cavity_centre())[:2]
