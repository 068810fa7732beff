"""The world as a Gymnasium environment: ``reset(seed)`` samples a scene, ``step`` runs one skill.

Observations are labelled key frames (:class:`KeyFrame`); an action is a dict
``{"skill": int, "object": int, "params": float[3]}`` where ``object`` indexes the scene's movable
objects and unused parameters are ignored (push uses 2, pick-and-place 2 or 3, pick-and-dump 2).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rdmemory.sim import assets
from rdmemory.sim.camera import TRAIN_CAMERA, CameraSpec, RGBDCamera
from rdmemory.sim.observation import KeyFrame, observe
from rdmemory.sim.scenarios import EpisodeConfig, sample_scene
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import SceneSpec, World
from rdmemory.vocabulary import SKILLS

MAX_OBJECTS = 7
_N_PARAMS = {"push": 2, "pick_and_dump": 2}


class TabletopEnv(gym.Env):
    """Tabletop manipulation with key-frame observations; reward is always 0 (goals come later)."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self, scenario: str = "random", n_segments: int = 4, camera: CameraSpec = TRAIN_CAMERA,
        shapes: tuple[str, ...] = assets.TRAIN_SHAPES,
    ) -> None:
        self.config = EpisodeConfig(scenario, n_segments, 0, shapes)
        self.camera_spec = camera
        self.action_space = gym.spaces.Dict(
            {
                "skill": gym.spaces.Discrete(len(SKILLS)),
                "object": gym.spaces.Discrete(MAX_OBJECTS),
                "params": gym.spaces.Box(-np.pi, np.pi, (3,), np.float32),
            }
        )
        self.world: World | None = None
        self._cam: RGBDCamera | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[KeyFrame, dict]:
        super().reset(seed=seed)
        self.close()
        scene = (options or {}).get("scene")
        if scene is None:
            scene = sample_scene(self.np_random, self.config, self.camera_spec)
        elif not isinstance(scene, SceneSpec):
            raise TypeError(f"options['scene'] must be a SceneSpec, got {type(scene).__name__}")
        self.world = World(scene)
        self.world.settle(0.3)
        self._cam = RGBDCamera(self.world.model, scene.camera)
        self._ctrl = Controller(self.world)
        return observe(self.world, self._cam, self.np_random), {"scene": scene}

    def step(self, action: dict) -> tuple[KeyFrame, float, bool, bool, dict]:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        skill = SKILLS[int(action["skill"])]
        objects = self.world.scene.objects
        k = int(action["object"])
        if not 0 <= k < len(objects):
            raise ValueError(f"action object {k} out of range: the scene has {len(objects)} objects")
        params = np.asarray(action["params"], dtype=float)
        n = _N_PARAMS.get(skill, 3 if params.size == 3 and np.isfinite(params[2]) else 2)
        result = execute(self._ctrl, skill, objects[k].name, tuple(float(p) for p in params[:n]))
        self.world.settle(0.2)
        obs = observe(self.world, self._cam, self.np_random)
        return obs, 0.0, False, False, {"result": result}

    def render(self) -> np.ndarray | None:
        if self.world is None:
            return None
        return self._cam.render(self.world.data, self.world.geom_segment).rgb

    def close(self) -> None:
        if self._cam is not None:
            self._cam.close()
            self._cam = None
