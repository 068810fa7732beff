"""The goal-conditioned environment by Gymnasium's own checker, and a goal reached through it."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rdmemory.evaluation.gym_env import ENV_ID, GoalTabletopEnv


def test_registered_environment_passes_gymnasiums_checker():
    env = gym.make(f"rdmemory.evaluation.gym_env:{ENV_ID}", scenario="random", objects=3, max_steps=2)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs["goal"] and obs["n_points"] > 100
    assert (obs["segment"][: obs["n_points"]] >= 0).all() and (obs["segment"][obs["n_points"]:] == -1).all()
    assert env.render().shape == (360, 480, 3)
    env.close()


def test_a_given_goal_rewards_and_terminates_when_it_holds():
    env = GoalTabletopEnv(scenario="random", objects=3, max_steps=3)
    obs, info = env.reset(seed=1)
    names = info["segment_names"]
    a, b = names[info["n_env"]], names[info["n_env"] + 1]
    # A goal that holds already (by the simulator's truth), and its negation, which does not.
    for rel in ("left", "right", "front", "behind"):
        obs, info = env.reset(seed=1, options={"goal": f"{rel}({a}, {b})"})
        if env.goal_holds(env.frame):
            break
    else:
        pytest.skip("no directional relation holds between the first two objects of this scene")
    obs, reward, terminated, truncated, info = env.step({"skill": 0, "object": 0, "params": np.array([0.0, 0.0])})
    assert info["status"] == "params_out_of_bounds" and reward == 1.0 and terminated and not truncated
    obs, info = env.reset(seed=1, options={"goal": f"!{rel}({a}, {b})"})
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step({"skill": 0, "object": 5, "params": np.zeros(2)})
        assert info["status"] == "no_such_object" and reward == 0.0 and not terminated
    assert truncated  # the step budget is spent
    env.close()



def test_the_example_reaches_a_goal_about_a_hidden_object():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "gym_planner.py"
    spec = importlib.util.spec_from_file_location("gym_planner", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    assert example.solve("shelf", seed=1, model_dir=str(path.parents[1] / "checkpoints" / "doom"))
