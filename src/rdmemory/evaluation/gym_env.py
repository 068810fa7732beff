"""A goal-conditioned Gymnasium environment: a tabletop scene, a goal in the planner's language, one skill a step.

    import gymnasium as gym
    env = gym.make("rdmemory.evaluation.gym_env:rdmemory/TabletopGoal-v0", scenario="shelf")
    obs, info = env.reset(seed=0)          # obs["goal"]: e.g. "left(obj_2, obj_0)"

``reset`` samples a scene of ``scenario`` (test shapes, the chosen camera), runs its scripted set-up (an object
pushed under the shelf, put in the pitcher or behind the box; ``random``: none) and poses a goal from the
simulator's truth that is false and reachable (``goal_choice.default_goal``), or the one given as
``options={"goal": ...}``. ``step`` executes one skill; the reward is 1 and the episode ``terminated`` once
the simulator's true relations satisfy the goal, ``truncated`` after ``max_steps`` skills.

Observation (a dict; points are padded to ``max_points``, the first ``n_points`` are real):
``points`` (max_points, 3) float32 world frame, ``colors`` (max_points, 3) uint8, ``segment`` (max_points,)
int16 (the segment each point belongs to, -1 for padding: what the oracle tracker sees; names in
``info["segment_names"]``), ``n_points`` (), ``goal`` text, and with ``rgbd=True`` also ``rgb`` (H, W, 3) uint8
and ``depth`` (H, W) float32 in metres.
Action: ``skill`` (0 push, 1 pick_and_place, 2 pick_and_dump), ``object`` (index into the scene's movable
objects; segment ``object + n_env``) and ``params`` (2,): push (direction rad, length m), place and dump
(x, y) m. An action on an object the scene does not have, or with parameters outside the skill's bounds,
moves nothing and reports ``info["status"]``. ``reset``'s ``info["setup"]`` holds the set-up's earlier frames as
(action before it, observation) pairs and ``info["action"]`` the set-up skill before the returned observation,
each ``(skill name, segment, params)`` or ``None``: an object memory must see an object before it is hidden.
"""

from __future__ import annotations

import string
from typing import Any

import gymnasium as gym
import numpy as np

from rdmemory.evaluation.closed_loop import CAMERAS
from rdmemory.evaluation.goal_choice import NoGoal, default_goal, goal_holds
from rdmemory.planning.goals import MAX_GOAL_LENGTH, Goal, parse_goal
from rdmemory.planning.planner import PARAM_HIGH, PARAM_LOW
from rdmemory.sim import assets
from rdmemory.sim.camera import RGBDCamera, jittered
from rdmemory.sim.env import TabletopEnv
from rdmemory.sim.observation import KeyFrame, observe
from rdmemory.sim.scenarios import SCENARIOS, EpisodeConfig, episode_actions, sample_scene
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import World
from rdmemory.vocabulary import SKILLS

ENV_ID = "rdmemory/TabletopGoal-v0"
MAX_OBJECTS = 7
GOAL_CHARSET = string.ascii_letters + string.digits + "_(),&!*# "
SCENE_TRIES = 20  # scenes drawn per reset until one poses a goal


class GoalTabletopEnv(TabletopEnv):
    """The tabletop world with a goal over its relations; see the module docstring. Rendering and closing are
    :class:`sim.env.TabletopEnv`'s."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, scenario: str = "shelf", objects: int = 5, distractors: int = 0, camera: str = "novel",
                 max_steps: int = 5, max_points: int = 4096, rgbd: bool = False,
                 render_mode: str | None = "rgb_array") -> None:
        if scenario not in SCENARIOS or camera not in CAMERAS:
            raise ValueError(f"scenario must be one of {SCENARIOS} and camera one of {tuple(CAMERAS)}, got "
                             f"{scenario!r}, {camera!r}")
        if max_steps < 1 or max_points < 256:
            raise ValueError(f"max_steps must be >= 1 and max_points >= 256, got {max_steps}, {max_points}")
        self.config = EpisodeConfig(scenario, objects, distractors, assets.TEST_SHAPES, container="pitcher"
                                    if scenario == "container" else "")
        self.camera, self.max_steps, self.max_points, self.rgbd = camera, max_steps, max_points, rgbd
        self.render_mode = render_mode
        spaces = {
            "points": gym.spaces.Box(-10.0, 10.0, (max_points, 3), np.float32),
            "colors": gym.spaces.Box(0, 255, (max_points, 3), np.uint8),
            "segment": gym.spaces.Box(-1, MAX_OBJECTS + 1, (max_points,), np.int16),
            "n_points": gym.spaces.Box(0, max_points, (), np.int64),
            "goal": gym.spaces.Text(MAX_GOAL_LENGTH, charset=GOAL_CHARSET),
        }
        if rgbd:
            w, h = CAMERAS[camera].width, CAMERAS[camera].height
            spaces["rgb"] = gym.spaces.Box(0, 255, (h, w, 3), np.uint8)
            spaces["depth"] = gym.spaces.Box(0.0, np.inf, (h, w), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Dict({
            "skill": gym.spaces.Discrete(len(SKILLS)),
            "object": gym.spaces.Discrete(MAX_OBJECTS),
            "params": gym.spaces.Box(-np.pi, np.pi, (2,), np.float32),
        })
        self.world: World | None = None
        self._cam: RGBDCamera | None = None
        self.goal: Goal | None = None
        self.goal_text = ""
        self.steps = 0
        self._last_action: tuple | None = None
        self.frame: KeyFrame | None = None  # the last key frame, with the simulator's truth

    # -- gymnasium ---------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        gym.Env.reset(self, seed=seed)  # the seeding only: the scene is this class's (not TabletopEnv's)
        goal = (options or {}).get("goal")
        for _ in range(SCENE_TRIES):
            kf, history = self._new_scene()
            try:
                self.goal_text = goal or default_goal(self.world, kf, set(range(self.world.n_segments)),
                                                      require_hidden=self.config.scenario != "random")
                break
            except NoGoal:
                continue
        else:
            raise RuntimeError(f"no goal in {SCENE_TRIES} scenes of {self.config.scenario!r}")
        names = {n: s for s, n in enumerate(self.world.segment_names)}
        self.goal = parse_goal(self.goal_text, names, set(range(self.world.scene.n_env, self.world.n_segments)))
        self.steps = 0
        self.frame = kf
        info = self._info(kf, "reset")
        # What the camera saw during the set-up, and the skill before each frame: a memory must see an object
        # before it is hidden to keep it.
        info["setup"] = [(a, self._obs(f)) for a, f in history]
        info["action"] = self._last_action  # the skill that led to the returned observation
        return self._obs(kf), info

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        skill, k = int(action["skill"]), int(action["object"])
        params = np.asarray(action["params"], dtype=float).reshape(-1)[:2]
        objects = self.world.scene.objects
        lo, hi = PARAM_LOW[skill], PARAM_HIGH[skill]
        if not 0 <= k < len(objects):
            status = "no_such_object"
        elif not (np.isfinite(params).all() and np.all(params >= lo - 1e-6) and np.all(params <= hi + 1e-6)):
            status = "params_out_of_bounds"
        else:
            status = str(execute(self._ctrl, SKILLS[skill], objects[k].name, tuple(params)).status)
            self.world.settle(0.2)
        self.steps += 1
        kf = self.frame = observe(self.world, self._cam, self.np_random, keep_rgb=self.rgbd)
        reached = self.goal_holds(kf)
        return (self._obs(kf), float(reached), reached, not reached and self.steps >= self.max_steps,
                self._info(kf, status))

    # -- the goal ----------------------------------------------------------------------------------------------
    def goal_holds(self, kf: KeyFrame) -> bool:
        """The goal judged by the simulator's true relations."""
        return goal_holds(self.goal, kf, {s: s for s in range(kf.n_segments)})  # segments are the goal's IDs

    # -- helpers -----------------------------------------------------------------------------------------------
    def _new_scene(self) -> tuple[KeyFrame, list]:
        """A scene after its set-up: its key frame, and the earlier ones with the action before each
        (``None``, then ``(skill, segment, params)``); the action before the last frame in ``_last_action``."""
        self.close()
        rng = self.np_random
        spec = jittered(CAMERAS[self.camera], rng)
        self.world = World(sample_scene(rng, self.config, spec))
        self.world.settle(0.3)
        self.world.settle_still()
        self._cam = RGBDCamera(self.world.model, spec)
        self._ctrl = Controller(self.world)
        history, action = [], None
        if self.config.scenario != "random":  # the scripted set-up, stopped before the reveal
            for skill, name, params in episode_actions(rng, self.world, self.config, reveal=False):
                history.append((action, observe(self.world, self._cam, rng, keep_rgb=self.rgbd)))
                execute(self._ctrl, skill, name, params)
                self.world.settle(0.2)
                action = (skill, self.world.segment_names.index(name), tuple(float(p) for p in params))
        self._last_action = action
        return observe(self.world, self._cam, rng, keep_rgb=self.rgbd), history

    def _obs(self, kf: KeyFrame) -> dict:
        seg = np.concatenate([np.full(len(p), s, np.int16) for s, p in enumerate(kf.points)])
        pts, cols = np.concatenate(kf.points), np.concatenate(kf.colors)
        if len(pts) > self.max_points:  # thinned alike over the frame, seeded
            keep = np.sort(self.np_random.choice(len(pts), self.max_points, replace=False))
            pts, cols, seg = pts[keep], cols[keep], seg[keep]
        n = len(pts)
        obs = {"points": np.zeros((self.max_points, 3), np.float32),
               "colors": np.zeros((self.max_points, 3), np.uint8),
               "segment": np.full(self.max_points, -1, np.int16), "n_points": np.array(n, np.int64),
               "goal": self.goal_text}
        obs["points"][:n], obs["colors"][:n], obs["segment"][:n] = np.clip(pts, -10, 10), cols, seg
        if self.rgbd:
            frame = self._cam.render(self.world.data, self.world.geom_segment)
            obs["rgb"], obs["depth"] = frame.rgb, frame.depth.astype(np.float32)
        return obs

    def _info(self, kf: KeyFrame, status: str) -> dict:
        return {"status": status, "segment_names": list(self.world.segment_names), "n_env": self.world.scene.n_env,
                "occluded": kf.occluded.copy(), "steps": self.steps}


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="rdmemory.evaluation.gym_env:GoalTabletopEnv")
