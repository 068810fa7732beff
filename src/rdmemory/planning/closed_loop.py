"""Closed loop in the simulator (``rdmemory run``): observe, track, update memory, plan, execute, repeat.

A scene of the chosen scenario is built and its scripted set-up runs first (e.g. an object pushed under
the shelf, put in a container, hidden behind a box; then distractor actions; not the action that ends a
data episode by bringing the object back into view), every key frame going through the tracker and the
object memory exactly as later frames do. Then, until the goal holds by the simulator's true relations or
the step budget is spent: plan from the memory-augmented state, execute the plan's first step with the
arm, observe again, replan. Writes a GIF of the run and a PNG summary.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import ObjectMemory, update_memory
from rdmemory.perception.tracking import (
    FrameAction,
    GeometricTracker,
    OracleTracker,
    TrackedSegment,
    match_to_truth,
    merge_frame,
)
from rdmemory.planning.cem import CEMConfig
from rdmemory.planning.goals import Goal, parse_goal
from rdmemory.planning.planner import PARAM_HIGH, PARAM_LOW, PlannerConfig, RelationalPlanner
from rdmemory.sim import assets
from rdmemory.sim.camera import NOVEL_CAMERA, TRAIN_CAMERA, RGBDCamera, jittered
from rdmemory.sim.observation import KeyFrame, observe
from rdmemory.sim.relations import DIRECTIONAL_AXES, directional
from rdmemory.sim.scenarios import SCENARIOS, Action, EpisodeConfig, episode_actions, sample_scene
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import World
from rdmemory.vocabulary import RELATIONS, Skill

TRACKERS = ("geometric", "oracle")
CAMERAS = {"train": TRAIN_CAMERA, "novel": NOVEL_CAMERA}

# A scripted set-up (the actions before planning starts) and a goal chooser; ``run`` takes either.
SetupFn = Callable[[np.random.Generator, World], Iterator[Action]]
GoalFn = Callable[[World, KeyFrame, set[int]], str]


# Execution results after which the scene is as it was, with how many in a row on one (skill, object) pair
# exclude that pair from replanning. In the v2 planning runs the same pair was planned again after 23 such
# failures: unreachable / not graspable failed again 5 of 5 times, a missed grasp 11 of 18. "blocked" (the
# arm would run into the shelf or the table, found before it moves, or a push's hand stopped on something on
# its way down) is as certain to repeat.
# A push that "missed" (moved its object less than 30% of the stroke) leaves the scene nearly as it was; in the v8
# planning runs the same push missed 3 times in a row (DOOM, objects=4 seed 1018).
NO_EFFECT_LIMIT = {"unreachable": 1, "blocked": 1, "not_graspable": 1, "grasp_missed": 2, "missed": 2}


@dataclass
class FailedPairs:
    """(skill, tracker ID) pairs the arm failed to execute with no effect on the scene, and which of them
    the planner must leave out; forgotten as soon as a step changes the scene. A "blocked" pair (where the
    object lies, the arm would hit the shelf or the table) stays out until a step acts on that object: in the
    first planning runs with it, an object pushed under the shelf was planned to be picked again as soon as
    anything else moved.

    An "unfulfilled" pair did what was asked, in a plan of that one step predicted to reach the goal, and
    the goal does not hold: the model is wrong about that step here, and would plan it again from the state
    it leads to (in the v4 planning runs of the shipped models, 8 of 25 failed trials repeated such a step). It
    stays out until a step on another pair changes the scene."""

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


class SetupFailed(RuntimeError):
    """The scripted set-up did not produce the situation asked for (a missed grasp, nothing hidden)."""


@dataclass(frozen=True)
class RunConfig:
    """What ``rdmemory run`` does; the CLI flags are these fields. An empty goal picks one about the
    object hidden by the set-up (``default_goal``)."""

    scenario: str = "shelf"
    model: str = "runs/doom"
    goal: str = ""
    seed: int = 0
    objects: int = 5
    distractors: int = 1
    tracker: str = "geometric"
    max_steps: int = 3
    horizon: int = 2
    # The container of the ``container`` scenario: the pitcher hides what is put in it, the bowl does not
    # ("" draws either, as the datasets do).
    container: str = "pitcher"
    # The viewpoint: "novel" is the test splits' (from beyond the shelf, higher: the shelf board and the pitcher
    # hide from it what the set-ups put there in 13 of 14 planning set-ups each), "train" the training split's
    # (11 and 8 of 14: it sees in under the board's inner edge and over the pitcher's rim).
    camera: str = "novel"
    # DOOM and LOOM: a remembered object predicted inside the container an action moved moves with the container
    # as it was seen (not in the paper; models.memory.next_state). On by default in the closed loop: in the v8
    # planning runs it took DOOM from 19 to 22 of 24 container trials (54 -> 57 of 62 in all); LOOM follows since
    # 2026-12-15: 33 -> 39 of 41 container trials (BENCHMARKS, planning v14).
    follow_containers: bool = True
    # DOOM and LOOM: an object the arm put down out of view (behind the tall box, under the shelf) is remembered
    # where the arm let it go, not where D_p predicts it (not in the paper; models.memory.next_state). In a v16
    # planning failure D_p put an object placed behind the box 27 cm from where it was set down.
    follow_placements: bool = True
    # The paper's heuristic refuses to act on an object D_r predicts inside another. An object in view whose
    # observed centroid lies over no larger object's observed footprint is plainly outside: with this on, the
    # heuristic does not refuse it (not in the paper; ``seen_outside``). In the v8 planning runs D_r put an
    # object touching the pitcher or the tall box inside it (p 0.55-0.85), so the goal's own object could not be
    # moved: 3 of DOOM's 12 failures, 2 of them failures of every model.
    inside_from_view: bool = True
    out: str = "results/run"

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        if self.tracker not in TRACKERS:
            raise ValueError(f"tracker must be one of {TRACKERS}, got {self.tracker!r}")
        if self.camera not in CAMERAS:
            raise ValueError(f"camera must be one of {tuple(CAMERAS)}, got {self.camera!r}")
        if self.max_steps < 1 or self.horizon < 1:
            raise ValueError(f"max_steps and horizon must be >= 1, got {self.max_steps}, {self.horizon}")
        self.episode_config()  # the scene's fields (container, objects, distractors) are checked there

    def episode_config(self) -> EpisodeConfig:
        """The scene and scripted set-up this run asks for (test shapes, as the test splits)."""
        return EpisodeConfig(self.scenario, self.objects, self.distractors, assets.TEST_SHAPES,
                             container=self.container)


@dataclass
class LoopState:
    """Everything the loop carries between key frames."""

    world: World
    camera: RGBDCamera
    rng: np.random.Generator
    tracker: GeometricTracker | OracleTracker
    memory: ObjectMemory
    model: object
    seg_to_track: dict[int, int] = field(default_factory=dict)  # true segment -> track (last known)
    frames: list[tuple[np.ndarray, str]] = field(default_factory=list)  # (RGB, caption)
    last: KeyFrame | None = None
    in_view: set[int] = field(default_factory=set)  # tracks the tracker saw in the last frame
    outside: set[int] = field(default_factory=set)  # movable tracks in view seen outside every larger one

    def track_of(self, segment: int) -> int | None:
        return self.seg_to_track.get(segment)

    def segment_of(self, track_id: int) -> int | None:
        for s, t in self.seg_to_track.items():
            if t == track_id:
                return s
        return None


def _observe(st: LoopState, action: tuple[str, int, tuple] | None, caption: str) -> None:
    """Render a key frame, track it, feed the memory. ``action`` = (skill, true segment, params)."""
    kf = observe(st.world, st.camera, st.rng, keep_rgb=True)
    pts, cols, labels = merge_frame(kf.points, kf.colors, kf.robot_points)
    visible = [s for s in range(kf.n_segments) if not kf.occluded[s]]
    mem_action, frame_action = None, None
    if action is not None:
        skill, seg, params = action
        tid = st.track_of(seg)
        if tid is not None:
            frame_action, mem_action = executed_action(skill, tid, params)
    if isinstance(st.tracker, OracleTracker):
        out: list[TrackedSegment] = [ts for ts in st.tracker.update_labelled(pts, cols, labels)
                                     if ts.track_id in visible]
    else:
        out = st.tracker.update(pts, cols, kf.qpos[:9], frame_action)
    match = match_to_truth(out, labels, visible)
    # A track stands for one object: drop stale entries of tracks that moved to another segment.
    st.seg_to_track = {s: t for s, t in st.seg_to_track.items() if t not in match.values()} | match
    segments = {ts.track_id: ts.segment.points for ts in out}
    st.in_view = set(segments)
    movable = {t for s, t in match.items() if not st.world.is_env[s]}
    st.outside = seen_outside({t: p for t, p in segments.items() if t in movable})
    st.memory = memory_step(st.model, st.memory, segments, mem_action)
    st.frames.append((kf.rgb, caption))
    st.last = kf


def executed_action(skill: str, track_id: int, params) -> tuple[FrameAction, tuple[int, int, np.ndarray]]:
    """An executed skill as the tracker takes it and as the memory takes it (parameters padded to 3)."""
    k, theta = Skill.from_label(skill), np.asarray(params, float)
    return FrameAction(k, track_id, theta), (k, track_id, np.r_[theta, np.full(3 - len(theta), np.nan)])


def memory_step(model, memory: ObjectMemory, segments: dict[int, np.ndarray],
                action: tuple[int, int, np.ndarray] | None) -> ObjectMemory:
    """``update_memory`` for a live frame, whose action may be unknown (None after the first frame)."""
    if memory.carry is not None and action is None:
        # The memory steps on an action every frame; when the acted-on object never had a track, a push of
        # length 0 stands in for it.
        action = (0, next(iter(memory.slots)), np.array([0.0, 0.0, np.nan]))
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


def _pickable(obj: assets.ObjectSpec) -> bool:
    return obj.graspable and obj.shape not in assets.OCCLUDERS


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


def default_goal(world: World, kf: KeyFrame, tracked: set[int]) -> str:
    """A directional relation between a visible movable object X and a hidden one H (``rel(X, H)``),
    false right now and reachable: some spot inside pick-and-place's bounds, on the table clear of the shelf
    board and the other objects, makes it hold (``placement_spots``). ValueError when the set-up leaves no
    such pair (the trial is skipped, not failed).

    Only objects with a track (seen at least once) can be named; X is not a container or occluder (an
    object inside a pitcher cannot be placed beside it), nor under the shelf board (the arm cannot pick it
    there, and what is placed beside it lands on the board). A set-up that hid nothing poses no
    goal: a goal over objects in view does not test the memory (until 2026-12-14 such set-ups fell back to
    the last object, 21 of the 73 planning trials per model). Until 2026-12-14 (fourth session) "room" meant
    only 6 cm between H and the bounds on that side: for an object under the shelf board, ``left`` passed and
    could only hold for X on the board (3 of the 4 failed shelf trials of DOOM v5).
    """
    names = world.segment_names
    kinds = {o.name: o.shape for o in world.scene.objects}
    movable = known_movable(world, tracked)
    if len(movable) < 2:
        raise ValueError(f"the set-up left fewer than two known movable objects ({[names[s] for s in movable]})")
    hidden = [s for s in movable if kf.occluded[s]]
    if not hidden:
        raise ValueError(f"the set-up hid none of the known movable objects ({[names[s] for s in movable]})")
    h = hidden[0]
    shelf = world.scene.shelf
    for x in movable:
        if x == h or kf.occluded[x] or kinds[names[x]] in (*assets.CONTAINERS, *assets.OCCLUDERS):
            continue
        if shelf is not None and shelf.covers(*kf.boxes[x].mean(0)[:2]):
            continue
        for rel in ("left", "right", "front", "behind"):
            if not kf.relations[x, h, RELATIONS.index(rel)] and len(placement_spots(world, kf, x, h, rel)):
                return f"{rel}({names[x]}, {names[h]})"
    raise ValueError(f"no visible object can be placed beside {names[h]} where it is not already")


def goal_holds(goal: Goal, kf: KeyFrame, segment_of: dict[int, int]) -> bool:
    """The goal judged by the simulator's true relations (literals over track IDs -> true segments)."""
    for lit in goal.literals:
        a, b = segment_of.get(lit.a), segment_of.get(lit.b)
        if a is None or b is None:
            return False
        if bool(kf.relations[a, b, lit.relation_index]) != lit.value:
            return False
    return True


def run(cfg: RunConfig, progress: bool = True) -> dict:
    """Run one closed-loop episode; returns a summary (also written to ``OUT/run.json``, ``run.gif``,
    ``run.png``)."""
    summary, frames = run_episode(cfg)
    write_run(summary, frames, Path(cfg.out))
    if progress:
        print("\n".join(summary["log"] + [f"goal {'reached' if summary['reached'] else 'NOT reached'} after "
                                          f"{summary['steps']} step(s)"]))
    return summary


def run_episode(
    cfg: RunConfig, setup: SetupFn | None = None, choose_goal: GoalFn | None = None, strict_setup: bool = False
) -> tuple[dict, list[tuple[np.ndarray, str]]]:
    """One closed-loop episode; returns (summary, key frames as (RGB, caption)).

    ``setup`` replaces the scenario's scripted actions and ``choose_goal`` the default goal when
    ``cfg.goal`` is empty. With ``strict_setup`` a set-up skill that did not happen (missed grasp,
    unreachable, dropped; a placement off its target still counts) raises :class:`SetupFailed` before any
    planning; ``choose_goal`` may raise it too.
    """
    model, _ = load_checkpoint(resolve_checkpoint(cfg.model)[1])
    rng = np.random.default_rng(cfg.seed)
    ecfg = cfg.episode_config()
    camera_spec = jittered(CAMERAS[cfg.camera], rng)
    scene = sample_scene(rng, ecfg, camera_spec)
    world = World(scene)
    world.settle(0.3)
    cam = RGBDCamera(world.model, camera_spec)
    tracker = GeometricTracker() if cfg.tracker == "geometric" else OracleTracker(world.is_env)
    memory = ObjectMemory(model.cfg.n_ids, follow_containers=cfg.follow_containers,
                          follow_placements=cfg.follow_placements)
    st = LoopState(world, cam, rng, tracker, memory, model)
    ctrl = Controller(world)
    log: list[str] = []
    t_plan: list[float] = []
    try:
        _observe(st, None, "start")
        # The scenario's scripted actions up to the one that would bring the hidden object back into view.
        for skill, name, params in (setup or (lambda r, w: episode_actions(r, w, ecfg, reveal=False)))(rng, world):
            seg = scene.segment_names.index(name)
            res = execute(ctrl, skill, name, params)
            world.settle(0.2)
            log.append(f"set-up: {skill}({name}) -> {res.status}")
            if strict_setup and res.status not in ("ok", "misplaced"):
                raise SetupFailed(f"set-up {skill}({name}) -> {res.status}")
            _observe(st, (skill, seg, tuple(params)), f"set-up: {skill}({name})")
        goal_text = cfg.goal or (choose_goal or default_goal)(world, st.last, set(st.seg_to_track))
        names = {scene.segment_names[s]: t for s, t in st.seg_to_track.items()}
        movable = {t: scene.objects[s - scene.n_env] for s, t in st.seg_to_track.items() if not world.is_env[s]}
        movable_ids = set(movable)
        goal = parse_goal(goal_text, names, movable_ids)
        hidden = [scene.segment_names[s] for s in range(len(scene.segment_names)) if st.last.occluded[s]]
        ids = " & ".join(str(lit) for lit in goal.literals)  # the goal as the planner sees it, over track IDs
        log.append(f"goal: {goal_text} = {ids} (hidden now: {', '.join(hidden) or 'none'})")
        containers = {t for t, obj in movable.items() if obj.is_container}
        # Pick-and-place only what the training data picks: never the occluder or an object too wide to grasp
        # (the model has not seen their pick, and the arm misses it).
        never = {("pick_and_place", t) for t, obj in movable.items() if not _pickable(obj)}
        planner = RelationalPlanner(model, PlannerConfig(max_horizon=cfg.horizon, cem=CEMConfig(seed=cfg.seed)))
        reached = goal_holds(goal, st.last, {t: s for s, t in st.seg_to_track.items()})
        steps = 0
        failed = FailedPairs()
        while not reached and steps < cfg.max_steps:
            # The arm acts only on objects in view; hidden ones move only with their container.
            try:
                plan = planner.plan(st.memory, goal, sorted(movable_ids & st.in_view), containers,
                                    failed.excluded | never, st.outside if cfg.inside_from_view else set())
            except ValueError as exc:  # e.g. every object in view predicted inside another
                log.append(f"planner: {exc}: stop")
                break
            t_plan.append(plan.seconds)
            step = plan.steps[0]
            seg = st.segment_of(step.track_id)
            if seg is None:
                log.append(f"plan acts on track #{step.track_id}, which no longer maps to an object: stop")
                break
            name = scene.segment_names[seg]
            params = tuple(float(v) for v in step.params)
            res = execute(ctrl, step.skill, name, params)
            world.settle(0.2)
            steps += 1
            plan_text = " ; ".join(str(s) for s in plan.steps)
            log.append(f"step {steps}: plan [{plan_text}] (p={plan.goal_probability.min():.2f}, "
                       f"{plan.seconds:.2f} s) -> {step.skill}({name}) {res.status}")
            failed.record(step.skill, step.track_id, res.status)
            if (step.skill, step.track_id) in failed.excluded:
                log.append(f"  {step.skill}(#{step.track_id}) left out of the next plans until the scene changes")
            _observe(st, (step.skill, seg, params), f"step {steps}: {step.skill}({name})")
            reached = goal_holds(goal, st.last, {t: s for s, t in st.seg_to_track.items()})
            if not reached and res.status == "ok" and len(plan.steps) == 1 and plan.predicted_success:
                failed.record_unfulfilled(step.skill, step.track_id)
                log.append(f"  {step.skill}(#{step.track_id}) did not reach the goal as predicted: left out of the "
                           "next plans until another step changes the scene")
    finally:
        cam.close()
    summary = {"scenario": cfg.scenario, "seed": cfg.seed, "goal": goal_text, "reached": bool(reached),
               "steps": steps, "log": log, "planning_seconds": t_plan, "tracker": cfg.tracker,
               "model": cfg.model, "memory": model.cfg.memory}
    return summary, st.frames


def write_run(summary: dict, frames: list[tuple[np.ndarray, str]], out: Path) -> None:
    """``run.json``, ``run.gif`` (one frame per key frame) and ``run.png`` (all key frames) in ``out``."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    _write_pictures(frames, summary, out)
    (out / "run.json").write_text(json.dumps(summary, indent=2))


def _write_pictures(frames: list[tuple[np.ndarray, str]], summary: dict, out: Path) -> None:
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = []
    for rgb, caption in frames:
        fig = plt.figure(figsize=(rgb.shape[1] / 100, rgb.shape[0] / 100 + 0.5), dpi=100)
        ax = fig.add_axes((0, 0, 1, rgb.shape[0] / (rgb.shape[0] + 50)))
        ax.imshow(rgb)
        ax.axis("off")
        fig.text(0.01, 0.97, caption, fontsize=9, va="top")
        fig.text(0.01, 0.93, f"goal: {summary['goal']}", fontsize=8, va="top", color="0.3")
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    imageio.mimsave(out / "run.gif", images, duration=1.2, loop=0)
    n = len(images)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.9), squeeze=False)
    for ax, (rgb, caption) in zip(axes[0], frames, strict=True):
        ax.imshow(rgb)
        ax.set_title(caption, fontsize=8)
        ax.axis("off")
    verdict = "reached" if summary["reached"] else "not reached"
    fig.suptitle(f"{summary['scenario']} ({summary['memory']}, {summary['tracker']} tracker): "
                 f"{summary['goal']} - {verdict} in {summary['steps']} step(s)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "run.png", dpi=100)
    plt.close(fig)
