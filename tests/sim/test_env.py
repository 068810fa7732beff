import numpy as np
import pytest

from rdmemory.sim.assets import ObjectSpec
from rdmemory.sim.env import TabletopEnv
from rdmemory.sim.world import ObjectPose, SceneSpec


def test_reset_and_step_return_labelled_key_frames():
    env = TabletopEnv()
    scene = SceneSpec((ObjectSpec("cube", "box", (0.02,) * 3, (1, 0, 0, 1)),), (ObjectPose(0.45, -0.1),))
    obs, info = env.reset(seed=0, options={"scene": scene})
    assert obs.n_segments == 2 and obs.relations.shape == (2, 2, 9)
    before = obs.poses[1, :3].copy()
    obs, reward, terminated, truncated, info = env.step(
        {"skill": 0, "object": 0, "params": np.array([np.pi / 2, 0.12, 0.0])}
    )
    assert info["result"].skill == "push"
    assert obs.poses[1, 1] - before[1] > 0.05
    with pytest.raises(ValueError, match="out of range"):
        env.step({"skill": 0, "object": 3, "params": np.zeros(3)})
    env.close()


def test_same_seed_same_scene():
    a, b = TabletopEnv(), TabletopEnv()
    _, ia = a.reset(seed=4)
    _, ib = b.reset(seed=4)
    assert ia["scene"] == ib["scene"]
    a.close()
    b.close()
