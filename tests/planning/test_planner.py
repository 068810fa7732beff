"""The planner on a scripted dynamics stand-in.

TEST DOUBLE: ``ScriptedDynamics`` is not a learned model. Its latent is (x, y, z) of each object, its
dynamics move the acted-on object where the skill says, and its relation decoder is the geometric rule for
left / inside. It has exactly the interface the planner uses (``step``, ``relation_decoder.pairs``), so these
tests check the planner and its cost closure, not learning.
"""

from dataclasses import replace

import numpy as np
import pytest
import torch

from rdmemory.models.memory import Carry, ObjectMemory
from rdmemory.planning.cem import CEMConfig, Plans
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.planner import (
    PlannerConfig,
    RelationalPlanner,
    fewest_steps,
    inside_edge,
    move_cost,
    outside_reach,
    theta_batch,
)
from rdmemory.sim.relations import relations
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import ObjectPose, SceneSpec, World
from rdmemory.vocabulary import Skill, relation_index

LEFT, INSIDE, BOUNDARY = relation_index("left"), relation_index("inside"), relation_index("boundary")


class ScriptedDynamics(torch.nn.Module):
    """TEST DOUBLE (see the module docstring)."""

    def __init__(self, inside_pairs=()):
        super().__init__()
        self.relation_decoder = ScriptedRelations(inside_pairs)

    def pose_decoder(self, x):
        return x[..., :3]

    def step(self, x, present, ids, skill, actor, theta):
        x = x.clone()
        rows = torch.arange(len(x))
        pos = x[rows, actor, :2]
        push = pos + theta[:, :2]
        x[rows, actor, :2] = torch.where((skill == Skill.PUSH).unsqueeze(1), push, theta[:, :2])
        return x



class ScriptedRelations:
    """TEST DOUBLE of D_r: the geometric left rule on the double's (x, y, z) latents, and fixed inside pairs."""

    def __init__(self, inside_pairs):
        self.inside_pairs = inside_pairs

    def pairs(self, x, a, b):
        full = self(x)
        if a.dim() == 1:
            return full[:, a, b]
        return full[torch.arange(len(x)).unsqueeze(1), a, b]

    def __call__(self, x):
        dx = x[..., 0].unsqueeze(2) - x[..., 0].unsqueeze(1)
        dy = x[..., 1].unsqueeze(2) - x[..., 1].unsqueeze(1)
        out = torch.full((*x.shape[:2], x.shape[1], 9), -10.0)
        # left(a, b): a at least 5 cm further along +y (the robot's left) than b, inside the 45 degree wedge.
        out[..., LEFT] = 100 * torch.minimum(dy - 0.05, dy - dx.abs())
        for a, b in self.inside_pairs:
            out[..., a, b, INSIDE] = 10.0
        # boundary(a, table): a at least 40 cm from the table's middle line (y = 0), table = slot 0.
        out[..., :, 0, BOUNDARY] = 100 * (x[..., 1].abs() - 0.40)
        return out


def memory_from_positions(positions: dict[int, np.ndarray], width: int = 8) -> ObjectMemory:
    s = max(positions) + 1
    state = torch.zeros(1, s, width)
    present = torch.zeros(1, s, dtype=torch.bool)
    for tid, p in positions.items():
        state[0, tid, :3] = torch.as_tensor(p, dtype=torch.float32)
        present[0, tid] = True
    carry = Carry(state, present, torch.zeros(1, s, 128, 3), torch.zeros_like(state))
    return ObjectMemory(capacity=s, slots={t: t for t in positions}, carry=carry)


NAMES = {"table": 0, "a": 1, "b": 2, "c": 3}


def test_theta_batch_matches_the_dataset_encoding():
    from rdmemory.models.relational import encode_action_params

    params = np.array([[0.7, 0.12], [0.5, -0.2], [0.6, 0.1]])
    theta = theta_batch(torch.tensor([0, 1, 2]), torch.tensor(params, dtype=torch.float32)).numpy()
    for k in range(3):
        np.testing.assert_allclose(theta[k], encode_action_params(k, np.r_[params[k], np.nan]), atol=1e-6)


def test_one_step_goal_is_planned():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, -0.1, 0.02], 2: [0.45, 0.05, 0.02]})
    planner = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=1))
    res = planner.plan(mem, parse_goal("left(a, b)", NAMES), movable=[1, 2])
    assert res.predicted_success and len(res.steps) == 1 and res.evaluated == 4 * 256
    # Replaying the plan through the double puts a to the left of b.
    assert left_gap(mem, res.steps[0]) > 0.05


def replay(mem: ObjectMemory, step) -> torch.Tensor:
    """The double's latents (1, S, W) after ``step``."""
    k = ["push", "pick_and_place", "pick_and_dump"].index(step.skill)
    theta = theta_batch(torch.tensor([k]), torch.tensor(step.params[None], dtype=torch.float32))
    return ScriptedDynamics().step(mem.carry.state, mem.carry.present, None, torch.tensor([k]),
                                   torch.tensor([step.track_id]), theta)


def left_gap(mem: ObjectMemory, step) -> float:
    """How far a (1) lies left of b (2) after replaying ``step`` through the double."""
    x = replay(mem, step)
    return float(x[0, 1, 1] - x[0, 2, 1])


def test_a_sure_enough_goal_stops_paying_so_plans_stay_off_the_bounds():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, -0.1, 0.02], 2: [0.45, 0.05, 0.02]})
    goal = parse_goal("left(a, b)", NAMES)

    def gap(cfg: PlannerConfig) -> float:
        return left_gap(mem, RelationalPlanner(ScriptedDynamics(), cfg).plan(mem, goal, movable=[1, 2]).steps[0])

    # Plain cross entropy keeps paying for confidence: a goes to the edge of the bounds (y = 0.30, b at 0.05).
    assert gap(PlannerConfig(max_horizon=1, goal_confidence=1.0, move_cost=0.0)) > 0.245
    # Held at 0.9 (logit 2.2: 7.2 cm in the double), the cheapest move is a placement just past that; held at the
    # default 0.99 (logit 4.6: 9.6 cm), one past that: deeper where the double is sure, still off the bound.
    at_090, at_099 = gap(PlannerConfig(max_horizon=1, goal_confidence=0.9)), gap(PlannerConfig(max_horizon=1))
    assert 0.07 < at_090 < 0.15 and 0.094 < at_099 < 0.15 and at_099 > at_090


def test_pushes_stay_within_max_push_which_decides_whether_one_push_reaches_the_band():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.15, 0.02], 2: [0.45, -0.1, 0.02]})
    goal = parse_goal("boundary(a, table)", NAMES)  # the double's band: |y| past 0.40; placements end at 0.30
    short = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=1)).plan(mem, goal, movable=[1, 2])
    long = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=1, max_push=0.3)).plan(mem, goal, [1, 2])
    assert not short.predicted_success  # 0.15 + 0.20 falls short of 0.40
    assert long.predicted_success and long.steps[0].skill == "push" and long.steps[0].params[1] <= 0.3 + 1e-9
    assert replay(mem, long.steps[0])[0, 1, 1] > 0.40
    with pytest.raises(ValueError, match="max_push must be in .*got 0.5"):
        PlannerConfig(max_push=0.5)


def test_dumps_aim_no_nearer_than_dump_x_min_even_where_the_model_would_reach_the_goal_only_nearer():
    # left(b, a) with b at y = -0.24: a must land at y <= -0.29 and within |dx| <= dy of b (x 0.33), so only a
    # dump of a at x < 0.39 reaches it in the double.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.5, 0.1, 0.02], 2: [0.33, -0.24, 0.02]})
    goal = parse_goal("left(b, a)", NAMES)
    only_dump = {("push", 1), ("pick_and_place", 1)}

    def plan(cfg: PlannerConfig):
        return RelationalPlanner(ScriptedDynamics(), cfg).plan(mem, goal, movable=[1], containers={1},
                                                                exclude=only_dump)

    near = plan(PlannerConfig(max_horizon=1))
    assert near.predicted_success and near.steps[0].skill == "pick_and_dump" and near.steps[0].params[0] < 0.39
    far = plan(PlannerConfig(max_horizon=1, dump_x_min=0.45))
    assert not far.predicted_success and far.steps[0].params[0] >= 0.45
    with pytest.raises(ValueError, match="dump_x_min must be in .*got 0.2"):
        PlannerConfig(dump_x_min=0.2)


def test_move_cost_is_zero_in_the_middle_of_the_bounds_one_at_a_corner_and_zero_for_pushes():
    skill = np.array([[1], [2], [1], [0], [0]])
    params = np.array([[[0.48, 0.0]], [[0.64, 0.30]], [[0.32, 0.0]], [[1.0, 0.05]], [[1.0, 0.20]]])
    np.testing.assert_allclose(move_cost(Plans(skill, np.zeros_like(skill), params)), [0, 1, 0.5, 0, 0],
                               atol=1e-9)


def test_outside_reach_is_the_distance_past_the_grown_workspace():
    xy = torch.tensor([[0.48, 0.0], [0.48, 0.40], [0.20, -0.40], [0.70, 0.0]])
    np.testing.assert_allclose(outside_reach(xy, 0.08).numpy(), [0.0, 0.02, np.hypot(0.04, 0.02), 0.0],
                               atol=1e-6)


def test_plans_do_not_take_objects_out_of_reach():
    # b sits at the workspace's left edge: a push can put a left of it only by taking a out of reach (the
    # double's left rule needs 5 cm and more), so the planner must move b instead.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.25, 0.02], 2: [0.45, 0.34, 0.02]})
    for seed in range(3):
        cfg = PlannerConfig(max_horizon=1, cem=CEMConfig(seed=seed))
        res = RelationalPlanner(ScriptedDynamics(), cfg).plan(mem, parse_goal("left(a, b)", NAMES), movable=[1, 2])
        x = replay(mem, res.steps[0])
        assert res.predicted_success and outside_reach(x[0, 1:3, :2], cfg.reach_margin).max() < 0.01, res.steps


def test_an_object_the_goal_puts_on_the_boundary_may_leave_the_reach_box():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.25, 0.02], 2: [0.45, -0.1, 0.02]})
    res = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=1)).plan(
        mem, parse_goal("boundary(a, table)", NAMES), movable=[1, 2])
    step = res.steps[0]
    assert res.predicted_success and step.skill == "push" and step.track_id == 1, step
    assert 0.25 + step.params[1] * np.sin(step.params[0]) > 0.40  # past the reach box's 0.38


def test_plans_keep_objects_on_the_table_given_its_edge():
    # boundary(a, table) in the double: |y| past 0.40. Plain cross entropy pays for confidence to the push bound
    # (0.25 + 0.30 = 0.55); given a table top ending at y = 0.55, the plan stops 4 cm inside its edge.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.25, 0.02], 2: [0.45, -0.1, 0.02]})
    goal = parse_goal("boundary(a, table)", NAMES)
    table = (-0.2, 0.9, -0.55, 0.55)
    for seed in range(3):
        base = PlannerConfig(max_horizon=1, goal_confidence=1.0, max_push=0.3, cem=CEMConfig(seed=seed))
        free = RelationalPlanner(ScriptedDynamics(), base).plan(mem, goal, movable=[1, 2])
        kept = RelationalPlanner(ScriptedDynamics(), replace(base, table_xy=table)).plan(mem, goal, movable=[1, 2])
        assert float(replay(mem, free.steps[0])[0, 1, 1]) > 0.52, free.steps
        y = float(replay(mem, kept.steps[0])[0, 1, 1])
        assert kept.predicted_success and 0.40 < y < 0.55 - 0.04 + 1e-3, kept.steps
    np.testing.assert_allclose(inside_edge(torch.tensor([[0.3, 0.5], [1.0, 0.0]]), table).numpy(), [0.05, -0.1],
                               atol=1e-6)
    with pytest.raises(ValueError, match="table_xy must be .*got \\(0.5, 0.2"):
        PlannerConfig(table_xy=(0.5, 0.2, -0.4, 0.4))


def test_pushes_the_callers_push_reach_refuses_are_not_planned():
    # left(a, b) by a push of a to y >= 0.10, or of b away, or a placement: with a push_reach that says no stroke
    # may end past y = 0.06, only b's push or a placement is left.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.0, 0.02], 2: [0.45, 0.05, 0.02]})
    seen = []

    def end_y(centre, direction, length):
        return centre[:, 1] + length * np.sin(direction)

    def push_reach(centre, direction, length):
        seen.append(centre)
        return np.clip(end_y(centre, direction, length) - 0.06, 0.0, None)

    for seed in range(3):
        cfg = PlannerConfig(max_horizon=1, cem=CEMConfig(seed=seed))
        res = RelationalPlanner(ScriptedDynamics(), cfg, push_reach).plan(mem, parse_goal("left(a, b)", NAMES),
                                                                          movable=[1, 2])
        step = res.steps[0]
        assert res.predicted_success, res.steps
        if step.skill == "push":
            start = mem.carry.state[0, [step.track_id], :2].numpy()
            assert end_y(start, step.params[:1], step.params[1:])[0] <= 0.06 + 1e-6, step
    # The closure sees each candidate's actor where D_p puts it: (N, 2), a's or b's centre.
    assert all(c.shape[1] == 2 for c in seen)
    assert {tuple(np.round(row, 3)) for c in seen for row in c} == {(0.45, 0.0), (0.45, 0.05)}


def test_the_horizon_grows_with_the_unmet_literals():
    # Three objects, each one push from the table's boundary: a plan of three steps, though max_horizon is 1.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.28, 0.02], 2: [0.5, -0.28, 0.02],
                                 3: [0.55, 0.3, 0.02]})
    cfg = PlannerConfig(max_horizon=1, cem=CEMConfig(seed=0))
    res = RelationalPlanner(ScriptedDynamics(), cfg).plan(mem, parse_goal("boundary(*, table)", NAMES, {1, 2, 3}),
                                                           movable=[1, 2, 3])
    assert len(res.steps) == 3 and {s.track_id for s in res.steps} == {1, 2, 3}, res.steps
    assert res.predicted_success
    # Three objects must each move: the plan starts at three steps, one CEM run, not three.
    assert res.evaluated == cfg.cem.population * cfg.cem.iterations
    with pytest.raises(ValueError, match="horizon_limit"):
        PlannerConfig(max_horizon=3, horizon_limit=2)


def test_horizon_slack_tries_longer_plans_where_one_step_per_literal_cannot_hold_the_goal():
    # a lies 0.35 m inside the double's band: no single step reaches it (pushes <= 0.20 m, placements end at
    # |y| = 0.30), two do.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.05, 0.02], 2: [0.45, -0.1, 0.02]})
    goal = parse_goal("boundary(a, table)", NAMES)
    plain = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=1)).plan(mem, goal, movable=[1, 2])
    cfg = PlannerConfig(max_horizon=1, horizon_slack=1)
    slack = RelationalPlanner(ScriptedDynamics(), cfg).plan(mem, goal, movable=[1, 2])
    assert len(plain.steps) == 1 and not plain.predicted_success
    assert len(slack.steps) == 2 and slack.predicted_success and {s.track_id for s in slack.steps} == {1}
    # The longer horizon is tried only after the shorter failed: two CEM runs.
    assert slack.evaluated == 2 * cfg.cem.population * cfg.cem.iterations
    with pytest.raises(ValueError, match="horizon_slack must be >= 0, got -1"):
        PlannerConfig(horizon_slack=-1)


class CarryingDynamics(ScriptedDynamics):
    """TEST DOUBLE: as ScriptedDynamics, and a push of slot 1 carries slot 2 along by the same offset."""

    def step(self, x, present, ids, skill, actor, theta):
        out = super().step(x, present, ids, skill, actor, theta)
        carried = ((skill == Skill.PUSH) & (actor == 1)).unsqueeze(1)
        out[:, 2, :2] = torch.where(carried, x[:, 2, :2] + theta[:, :2], out[:, 2, :2])
        return out


def test_shorter_horizons_find_the_plan_that_needs_no_filler_step():
    # a and b each must reach the band (two movables: fewest_steps says two steps), but the double's push of a
    # carries b along, so one push holds the goal, and a two-step plan has a step to spare.
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, 0.28, 0.02], 2: [0.5, 0.29, 0.02]})
    goal = parse_goal("boundary(a, table) & boundary(b, table)", NAMES)
    plain = RelationalPlanner(CarryingDynamics(), PlannerConfig(max_horizon=1)).plan(mem, goal, movable=[1, 2])
    cfg = PlannerConfig(max_horizon=1, shorter_horizons=1)
    short = RelationalPlanner(CarryingDynamics(), cfg).plan(mem, goal, movable=[1, 2])
    assert len(plain.steps) == 2 and plain.predicted_success
    assert len(short.steps) == 1 and short.predicted_success and short.steps[0].track_id == 1, short.steps
    assert short.steps[0].skill == "push"
    # One CEM run: the shorter horizon already holds the goal, the bound's is not tried.
    assert short.evaluated == cfg.cem.population * cfg.cem.iterations
    # Never below one step.
    one = RelationalPlanner(CarryingDynamics(), replace(cfg, shorter_horizons=3)).plan(
        mem, parse_goal("boundary(a, table)", NAMES), movable=[1, 2])
    assert len(one.steps) == 1
    with pytest.raises(ValueError, match="shorter_horizons must be >= 0, got -1"):
        PlannerConfig(shorter_horizons=-1)


def test_fewest_steps_counts_the_objects_that_must_move():
    goal = parse_goal("boundary(*, table) & left(a, b) & !contact(a, table)", NAMES, {1, 2, 3})
    assert fewest_steps(goal.literals, {1, 2, 3}) == 3  # a, b, c each to the boundary; a counted once
    assert fewest_steps([lit for lit in goal.literals if lit.relation == "left"], {1, 2, 3}) == 1  # two movables
    assert fewest_steps([], {1, 2, 3}) == 1


def test_inside_heuristic_never_acts_on_a_contained_object():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, -0.1, 0.02], 2: [0.45, 0.05, 0.02],
                                 3: [0.45, 0.05, 0.02]})
    # c (3) is predicted inside b (2): to get c left of a, the planner must not grasp or push c.
    planner = RelationalPlanner(ScriptedDynamics(inside_pairs=[(3, 2)]), PlannerConfig(max_horizon=1))
    res = planner.plan(mem, parse_goal("left(c, a)", NAMES), movable=[1, 2, 3])
    assert all(s.track_id != 3 for s in res.steps)
    with pytest.raises(ValueError, match="inside another"):
        planner.plan(mem, parse_goal("left(c, a)", NAMES), movable=[3])
    # Seen outside every other object (the caller's observation), c may be acted on again.
    res = planner.plan(mem, parse_goal("left(c, a)", NAMES), movable=[3], outside={3})
    assert res.steps[0].track_id == 3 and res.predicted_success


def test_excluded_pairs_are_never_planned():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, -0.1, 0.02], 2: [0.45, 0.05, 0.02]})
    planner = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=2))
    exclude = {("pick_and_place", 1), ("push", 1)}
    res = planner.plan(mem, parse_goal("left(a, b)", NAMES), movable=[1, 2], exclude=exclude)
    # Only b may be moved now: the plan moves b to the right of a instead.
    assert res.predicted_success and all(s.track_id == 2 for s in res.steps)
    with pytest.raises(ValueError, match="excluded"):
        planner.plan(mem, parse_goal("left(a, b)", NAMES), movable=[1], exclude=exclude)


def test_goal_on_an_object_outside_the_state_is_refused():
    mem = memory_from_positions({0: [0.4, 0, -0.02], 1: [0.45, -0.1, 0.02]})
    with pytest.raises(KeyError, match=r"\[2\]"):
        RelationalPlanner(ScriptedDynamics()).plan(mem, parse_goal("left(a, b)", NAMES), movable=[1])


def test_planned_step_reaches_the_goal_in_the_simulator():
    """Closed loop on a fixed scene: observe positions, plan with the double, execute with the arm."""
    from rdmemory.sim.assets import ObjectSpec

    red, blue = (0.9, 0.1, 0.1, 1.0), (0.1, 0.2, 0.9, 1.0)
    cubes = (ObjectSpec("a", "box", (0.02, 0.02, 0.02), red), ObjectSpec("b", "box", (0.02, 0.02, 0.02), blue))
    scene = SceneSpec(cubes, (ObjectPose(0.45, -0.12), ObjectPose(0.45, 0.08)))
    world = World(scene)
    world.settle(0.3)
    boxes = world.segment_boxes()
    mem = memory_from_positions({k: boxes[k].mean(0) for k in range(3)})
    planner = RelationalPlanner(ScriptedDynamics(), PlannerConfig(max_horizon=1, cem=CEMConfig(seed=1)))
    res = planner.plan(mem, parse_goal("left(a, b)", NAMES), movable=[1, 2])
    step = res.steps[0]
    name = scene.segment_names[step.track_id]
    result = execute(Controller(world), step.skill, name, tuple(float(v) for v in step.params))
    world.settle(0.3)
    rel = relations(world.label_boxes(), world.contact_matrix(), world.is_env, world.is_container)
    assert result.status in ("ok", "missed") and rel[1, 2, LEFT], (step, result)
