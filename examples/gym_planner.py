"""Drive the goal-conditioned Gymnasium environment with the shipped DOOM and the planner: observe, plan, step.

    .venv/bin/python examples/gym_planner.py [--scenario shelf --seed 0]

The environment's per-point segment IDs stand in for the tracker (an oracle); the agent remembers what goes out
of view, so the goal may name a hidden object.
"""

import argparse

import gymnasium as gym
import numpy as np

from rdmemory.models.checkpoint import load_checkpoint
from rdmemory.planning.agent import Agent, executed_action
from rdmemory.planning.goals import parse_goal
from rdmemory.vocabulary import Skill


def solve(scenario: str = "shelf", seed: int = 0, model_dir: str = "checkpoints/doom") -> bool:
    env = gym.make("rdmemory.evaluation.gym_env:rdmemory/TabletopGoal-v0", scenario=scenario)
    obs, info = env.reset(seed=seed)
    agent, names = Agent(load_checkpoint(model_dir)[0]), {n: s for s, n in enumerate(info["segment_names"])}
    movable = set(range(info["n_env"], len(names)))
    goal, reward = parse_goal(obs["goal"], names, movable), 0.0
    print(f"goal: {obs['goal']}")

    def observe(obs, action):  # the segments in view, and the skill before them as the memory takes it
        pts, seg = obs["points"][: obs["n_points"]], obs["segment"][: obs["n_points"]]
        agent.perceive({int(s): pts[seg == s] for s in np.unique(seg)},
                       None if action is None else executed_action(*action)[1], movable)

    for action, seen in [*info["setup"], (info["action"], obs)]:  # the set-up, as the camera saw it
        observe(seen, action)
    for _ in range(env.unwrapped.max_steps):
        step = agent.plan(goal, movable).steps[0]  # plan
        obs, reward, terminated, truncated, info = env.step(  # act
            {"skill": Skill.from_label(step.skill), "object": step.track_id - info["n_env"], "params": step.params})
        print(f"{step} -> {info['status']}, reward {reward}")
        if terminated or truncated:
            break
        observe(obs, (step.skill, step.track_id, step.params))  # observe
    env.close()
    return reward == 1.0


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenario", default="shelf")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("goal reached" if solve(args.scenario, args.seed) else "goal not reached")
