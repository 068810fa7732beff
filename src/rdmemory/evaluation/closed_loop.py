"""Closed loop in the simulator (``rdmemory run``): observe, track, remember, plan, execute, repeat.

A scene of the chosen scenario is built and its scripted set-up runs first (e.g. an object pushed under
the shelf, put in a container, hidden behind a box; then distractor actions; not the action that ends a
data episode by bringing the object back into view), every key frame going through the tracker and the
agent's object memory exactly as later frames do. Then, until the goal holds by the simulator's true relations
or the step budget is spent: the agent (``planning.agent``, which never sees the simulator) plans from the
memory-augmented state, the arm executes the plan's first step, the camera observes again, the agent replans.
The simulator's truth serves only to pose the goal and to judge it (``goal_choice``). Writes a GIF of the run
and a PNG summary (``render``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rdmemory.evaluation.goal_choice import SetupFailed, default_goal, literals_held
from rdmemory.evaluation.render import Frames, write_run
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.perception.tracking import GeometricTracker, OracleTracker, TrackedSegment, match_to_truth, merge_frame
from rdmemory.planning.agent import Agent, AgentConfig, executed_action
from rdmemory.planning.cem import CEMConfig
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.planner import GoalObjectLost, NothingToActOn, PlannerConfig
from rdmemory.planning.rerun_view import MemoryView, opencv_pose, require_rerun
from rdmemory.sim import assets
from rdmemory.sim.camera import NOVEL_CAMERA, TRAIN_CAMERA, RGBDCamera, jittered
from rdmemory.sim.observation import KeyFrame, observe
from rdmemory.sim.scenarios import SCENARIOS, Action, EpisodeConfig, episode_actions, sample_scene
from rdmemory.sim.skills import Controller, SkillStatus, execute, push_out_of_reach
from rdmemory.sim.world import TABLE_XY, World

TRACKERS = ("geometric", "oracle")
CAMERAS = {"train": TRAIN_CAMERA, "novel": NOVEL_CAMERA}
DEFAULT_MODEL = "checkpoints/doom"  # the shipped DOOM (docs/models.md)

# A scripted set-up (the actions before planning starts) and a goal chooser; ``run`` takes either.
SetupFn = Callable[[np.random.Generator, World], Iterator[Action]]
GoalFn = Callable[[World, KeyFrame, set[int]], str]


@dataclass(frozen=True)
class RunConfig:
    """What ``rdmemory run`` does; the CLI flags are these fields. An empty goal picks one about the
    object hidden by the set-up (``goal_choice.default_goal``)."""

    # the scripted set-up: one of sim.scenarios.SCENARIOS (shelf, container, behind, random, and the training splits'
    # carry, near, contained, pushed, edge); the demo's "behind" is another set-up (docs/planner.md)
    scenario: str = "shelf"
    model: str = DEFAULT_MODEL  # checkpoint directory (or NAME=DIR)
    goal: str = ""  # e.g. "left(obj_1, obj_0) & !contact(obj_2, table)"; empty: one about the hidden object
    seed: int = 0  # the scene, the camera jitter, the set-up and the planner's samples
    objects: int = 5  # movable objects in the scene
    distractors: int = 1  # distractor actions after the object is hidden
    tracker: str = "geometric"  # geometric (weights-free, from the point cloud) or oracle (true segment labels)
    max_steps: int = 3  # executed planning steps before giving up
    horizon: int = 2  # longest plan the planner searches (PlannerConfig.max_horizon)
    # longest plan where the goal has more unmet literals than ``horizon`` (PlannerConfig.horizon_limit)
    horizon_limit: int = PlannerConfig.horizon_limit
    # steps past the unmet literals' count tried where shorter plans fail (PlannerConfig.horizon_slack)
    horizon_slack: int = PlannerConfig.horizon_slack
    # plans this many steps shorter than one per object the goal must move, tried first (PlannerConfig.shorter_horizons)
    shorter_horizons: int = PlannerConfig.shorter_horizons
    goal_confidence: float = PlannerConfig.goal_confidence  # a literal predicted this sure costs the planner no more
    max_push: float = PlannerConfig.max_push  # the longest push (m) plans may use
    dump_x_min: float = PlannerConfig.dump_x_min  # the nearest x (m) a dump may aim at, in [0.32, 0.64)
    # The planner penalises pushes whose stroke the arm cannot follow (``skills.push_out_of_reach``; not in the
    # paper, docs/planner.md). Off: ``--no-push-reach``, the ablation.
    push_reach: bool = True
    # The planner penalises steps that D_p predicts bring their object nearer the table top's edge, to within 4 cm
    # of it or past it (``PlannerConfig.table_xy``; not in the paper, docs/planner.md). Off: ``--no-table-edge``,
    # the ablation.
    table_edge: bool = True
    # The container of the ``container`` scenario: the pitcher hides what is put in it, the bowl does not
    # ("" draws either, as the datasets do).
    container: str = "pitcher"
    # The viewpoint: "novel" is the test splits' (from beyond the shelf, higher: the shelf board and the pitcher
    # hide from it what the set-ups put there), "train" the training split's (it sees in under the board's inner
    # edge and over the pitcher's rim).
    camera: str = "novel"
    agent: AgentConfig = field(default_factory=AgentConfig)  # how the agent remembers and plans
    out: str = "out/run"  # where run.gif, run.png and run.json go
    # Also write a Rerun recording (.rrd) of the key frames, the memory and the plans here (rdmemory[rerun])
    rerun: str = ""

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        if self.tracker not in TRACKERS:
            raise ValueError(f"tracker must be one of {TRACKERS}, got {self.tracker!r}")
        if self.camera not in CAMERAS:
            raise ValueError(f"camera must be one of {tuple(CAMERAS)}, got {self.camera!r}")
        if self.max_steps < 1 or self.horizon < 1:
            raise ValueError(f"max_steps and horizon must be >= 1, got {self.max_steps}, {self.horizon}")
        self.planner_config()  # checked where it is defined
        self.episode_config()  # the scene's fields (container, objects, distractors) are checked there
        if self.rerun:
            require_rerun()

    def planner_config(self) -> PlannerConfig:
        """The planner's settings this run asks for; the CEM's samples are seeded by the run's seed."""
        return PlannerConfig(max_horizon=self.horizon, horizon_limit=self.horizon_limit,
                             horizon_slack=self.horizon_slack, shorter_horizons=self.shorter_horizons,
                             goal_confidence=self.goal_confidence,
                             max_push=self.max_push, dump_x_min=self.dump_x_min,
                             table_xy=TABLE_XY if self.table_edge else None, cem=CEMConfig(seed=self.seed))

    def episode_config(self) -> EpisodeConfig:
        """The scene and scripted set-up this run asks for (test shapes, as the test splits)."""
        return EpisodeConfig(self.scenario, self.objects, self.distractors, assets.TEST_SHAPES,
                             container=self.container)


@dataclass
class SimObserver:
    """The simulated camera and tracker in front of the agent, and the map from tracks to the simulator's
    segments that only the evaluation may use (to pose and judge goals)."""

    world: World
    camera: RGBDCamera
    rng: np.random.Generator
    tracker: GeometricTracker | OracleTracker
    agent: Agent
    view: MemoryView | None = None  # the Rerun recording, when asked for
    seg_to_track: dict[int, int] = field(default_factory=dict)  # true segment -> track (last known)
    frames: Frames = field(default_factory=list)
    last: KeyFrame | None = None
    segments: dict[int, np.ndarray] = field(default_factory=dict)  # the last key frame's, by track

    def track_of(self, segment: int) -> int | None:
        return self.seg_to_track.get(segment)

    def segment_of(self, track_id: int) -> int | None:
        for s, t in self.seg_to_track.items():
            if t == track_id:
                return s
        return None

    def observe(self, action: tuple[str, int, tuple] | None, caption: str) -> None:
        """Render a key frame, track it, hand it to the agent. ``action`` = (skill, true segment, params)."""
        kf = observe(self.world, self.camera, self.rng, keep_rgb=True)
        pts, cols, labels = merge_frame(kf.points, kf.colors, kf.robot_points)
        visible = [s for s in range(kf.n_segments) if not kf.occluded[s]]
        mem_action, frame_action = None, None
        if action is not None:
            skill, seg, params = action
            tid = self.track_of(seg)
            if tid is not None:
                frame_action, mem_action = executed_action(skill, tid, params)
        if isinstance(self.tracker, OracleTracker):
            out: list[TrackedSegment] = [ts for ts in self.tracker.update_labelled(pts, cols, labels)
                                         if ts.track_id in visible]
        else:
            out = self.tracker.update(pts, cols, kf.qpos[:9], frame_action)
        match = match_to_truth(out, labels, visible)
        # A track stands for one object: drop stale entries of tracks that moved to another segment.
        self.seg_to_track = {s: t for s, t in self.seg_to_track.items() if t not in match.values()} | match
        movable = {t for s, t in match.items() if not self.world.is_env[s]}
        self.segments = {ts.track_id: ts.segment.points for ts in out}
        self.agent.perceive(self.segments, mem_action, movable)
        self.frames.append((kf.rgb, caption))
        self.last = kf
        if self.view is not None:
            self.view.names.update({t: self.world.scene.segment_names[s] for s, t in self.seg_to_track.items()})
            self.view.key_frame(caption, self.segments, self.agent)


def pickable(obj: assets.ObjectSpec) -> bool:
    """Whether pick-and-place may act on the object: the training data never picks the occluder or an object too
    wide to grasp (the model has not seen such a pick, and the arm misses it)."""
    return obj.graspable and obj.shape not in assets.OCCLUDERS


def run(cfg: RunConfig, progress: bool = True) -> dict:
    """Run one closed-loop episode; returns a summary (also written to ``OUT/run.json``, ``run.gif``,
    ``run.png``)."""
    summary, frames = run_episode(cfg)
    write_run(summary, frames, Path(cfg.out))
    if progress:
        print("\n".join(summary["log"] + [f"goal {'reached' if summary['reached'] else 'NOT reached'} after "
                                          f"{summary['steps']} step(s)"]))
    return summary


def run_episode(cfg: RunConfig, setup: SetupFn | None = None, choose_goal: GoalFn | None = None,
                strict_setup: bool = False) -> tuple[dict, Frames]:
    """One closed-loop episode; returns (summary, key frames as (RGB, caption)).

    ``setup`` replaces the scenario's scripted actions and ``choose_goal`` the default goal when
    ``cfg.goal`` is empty. With ``strict_setup`` a set-up skill that did not happen (missed grasp,
    unreachable, dropped; a placement off its target still counts) raises :class:`SetupFailed` before any
    planning; ``choose_goal`` may raise it too, and :class:`goal_choice.NoGoal` where it finds nothing to ask.
    """
    model, _ = load_checkpoint(resolve_checkpoint(cfg.model)[1])
    rng = np.random.default_rng(cfg.seed)
    ecfg = cfg.episode_config()
    camera_spec = jittered(CAMERAS[cfg.camera], rng)
    scene = sample_scene(rng, ecfg, camera_spec)
    if cfg.goal:  # a typo in the goal fails now, not after the set-up has been simulated
        parse_goal(cfg.goal, {n: s for s, n in enumerate(scene.segment_names)}, set(range(scene.n_env,
                                                                                         len(scene.segment_names))))
    world = World(scene)
    world.settle(0.3)
    world.settle_still()  # the first key frame sees the scene at rest
    cam = RGBDCamera(world.model, camera_spec)
    tracker = GeometricTracker() if cfg.tracker == "geometric" else OracleTracker(world.is_env)
    agent = Agent(model, cfg.agent, cfg.planner_config(), push_out_of_reach if cfg.push_reach else None)
    view = None
    if cfg.rerun:
        view = MemoryView(cfg.rerun)
        view.camera(camera_spec.intrinsics(), camera_spec.width, camera_spec.height,
                    opencv_pose(np.asarray(camera_spec.position), camera_spec.xyaxes()[:3], camera_spec.xyaxes()[3:]))
    sim = SimObserver(world, cam, rng, tracker, agent, view)
    ctrl = Controller(world)
    log: list[str] = []
    t_plan: list[float] = []
    try:
        sim.observe(None, "start")
        # The scenario's scripted actions up to the one that would bring the hidden object back into view.
        for skill, name, params in (setup or (lambda r, w: episode_actions(r, w, ecfg, reveal=False)))(rng, world):
            seg = scene.segment_names.index(name)
            res = execute(ctrl, skill, name, params)
            world.settle(0.2)
            log.append(f"set-up: {skill}({name}) -> {res.status}")
            if strict_setup and res.status not in (SkillStatus.OK, SkillStatus.MISPLACED):
                raise SetupFailed(f"set-up {skill}({name}) -> {res.status}")
            sim.observe((skill, seg, tuple(params)), f"set-up: {skill}({name})")
        goal_text = cfg.goal or (choose_goal or default_goal)(world, sim.last, set(sim.seg_to_track))
        names = {scene.segment_names[s]: t for s, t in sim.seg_to_track.items()}
        movable = {t: scene.objects[s - scene.n_env] for s, t in sim.seg_to_track.items() if not world.is_env[s]}
        goal = parse_goal(goal_text, names, set(movable))
        # The goal is judged on the segments it named when posed: the tracker may later hand a track to another
        # segment (a box pushed off the table took the table's track), which must not change what was asked.
        posed = {t: s for s, t in sim.seg_to_track.items()}
        hidden = [scene.segment_names[s] for s in range(len(scene.segment_names)) if sim.last.occluded[s]]
        ids = " & ".join(str(lit) for lit in goal.literals)  # the goal as the planner sees it, over track IDs
        log.append(f"goal: {goal_text} = {ids} (hidden now: {', '.join(hidden) or 'none'})")
        containers = {t for t, obj in movable.items() if obj.is_container}
        never = {("pick_and_place", t) for t, obj in movable.items() if not pickable(obj)}
        reached = all(literals_held(goal, sim.last, posed))
        steps, failure = 0, ""
        while not reached and steps < cfg.max_steps:
            try:
                plan = agent.plan(goal, set(movable), containers, never)
            except NothingToActOn as exc:  # e.g. every object in view predicted inside another
                log.append(f"planner: {exc}: stop")
                break
            except GoalObjectLost as exc:  # a model without memory cannot plan about what it no longer sees
                failure = str(exc)
                log.append(f"planner: {exc}: not reached")
                break
            t_plan.append(plan.seconds)
            if view is not None:
                view.plan(plan, goal, sim.segments, agent)
            step = plan.steps[0]
            seg = sim.segment_of(step.track_id)
            # The tracker may hand a movable object's track to the table or shelf later (a pushed object's points
            # merged into the table's): there is nothing the arm can act on then.
            if seg is None or world.is_env[seg]:
                log.append(f"plan acts on track #{step.track_id}, which no longer maps to a movable object: stop")
                break
            name = scene.segment_names[seg]
            params = tuple(float(v) for v in step.params)
            res = execute(ctrl, step.skill, name, params)
            world.settle(0.2)
            steps += 1
            plan_text = " ; ".join(str(s) for s in plan.steps)
            log.append(f"step {steps}: plan [{plan_text}] (p={plan.goal_probability.min():.2f}, "
                       f"{plan.seconds:.2f} s) -> {step.skill}({name}) {res.status}")
            if view is not None:
                view.skill(f"executed {step.skill}({name}): {res.status}")
            sim.observe((step.skill, seg, params), f"step {steps}: {step.skill}({name})")
            reached = all(literals_held(goal, sim.last, posed))
            log.extend(agent.record(plan, res.status, reached))
        held = literals_held(goal, sim.last, posed)
        # Where each segment's box centre ended (m, world frame): how far a failed literal was from holding.
        final = {name: np.round(sim.last.boxes[s].mean(0), 4).tolist() for s, name in enumerate(scene.segment_names)}
    finally:
        cam.close()
        if view is not None:
            view.close()
    summary = {"scenario": cfg.scenario, "seed": cfg.seed, "goal": goal_text, "reached": bool(reached),
               "steps": steps, "literals_held": held, "log": log, "planning_seconds": t_plan, "tracker": cfg.tracker,
               "model": cfg.model, "memory": model.cfg.memory, "final_centres": final}
    if failure:
        summary["failure"] = failure
    return summary, sim.frames
