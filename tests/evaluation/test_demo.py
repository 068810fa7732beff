import json

import numpy as np
import pytest
import torch

from rdmemory.evaluation.closed_loop import RunConfig
from rdmemory.evaluation.demo import DemoConfig, run_demo
from rdmemory.evaluation.goal_choice import SetupFailed, fig1_goal
from rdmemory.models.checkpoint import save_checkpoint
from rdmemory.models.relational import RelationalDynamics
from rdmemory.sim import assets
from rdmemory.sim.assets import ObjectSpec
from rdmemory.sim.camera import RGBDCamera
from rdmemory.sim.observation import observe
from rdmemory.sim.world import ObjectPose, SceneSpec, World


def _frame(scene: SceneSpec):
    world = World(scene)
    world.settle(0.3)
    cam = RGBDCamera(world.model, scene.camera)
    try:
        return world, observe(world, cam, np.random.default_rng(0))
    finally:
        cam.close()


def _pitcher_scene(cube_inside: bool) -> SceneSpec:
    pitcher = assets.make_container(np.random.default_rng(0), "pitcher", "pitcher_0")
    cube = ObjectSpec("obj_1", "box", (0.018, 0.018, 0.018), (0.9, 0.1, 0.1, 1.0))
    other = ObjectSpec("obj_2", "box", (0.02, 0.02, 0.02), (0.1, 0.2, 0.9, 1.0))
    at = np.array([0.55, 0.0]) + assets.CONTAINER_GEOMETRY["pitcher"].cavity_centre()[:2]
    cube_pose = ObjectPose(float(at[0]), float(at[1]), 0.0, 0.03) if cube_inside else ObjectPose(0.42, 0.2)
    return SceneSpec((pitcher, cube, other), (ObjectPose(0.55, 0.0), cube_pose, ObjectPose(0.4, -0.2)))


def test_container_goals_name_the_hidden_contents():
    world, kf = _frame(_pitcher_scene(cube_inside=True))
    tracked = set(range(world.n_segments))
    assert fig1_goal("container-dump", world, kf, tracked) == "contact(obj_1, table)"
    assert fig1_goal("container-contact", world, kf, tracked) == "contact(obj_2, obj_1)"


def test_a_pitcher_left_lying_on_its_side_poses_no_dump_goal():
    import mujoco

    from rdmemory.evaluation.goal_choice import _dumpable
    from rdmemory.sim.skills import Controller, SkillStatus, pick_and_dump
    from rdmemory.sim.skills.grasping import lies_on_side

    world, _ = _frame(_pitcher_scene(cube_inside=True))
    assert not lies_on_side(world, 0)
    _dumpable(world)  # upright: a dump goal can be posed
    adr = world.object_qadr[0]
    world.data.qpos[adr + 2] = 0.06
    world.data.qpos[adr + 3 : adr + 7] = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # 90 deg about y: tab up
    mujoco.mj_forward(world.model, world.data)
    assert lies_on_side(world, 0)
    with pytest.raises(SetupFailed, match="pitcher_0 lying on its side"):
        _dumpable(world)
    assert pick_and_dump(Controller(world), "pitcher_0", 0.5, 0.1).status == SkillStatus.NOT_GRASPABLE


def test_a_set_up_that_hid_nothing_is_redrawn():
    world, kf = _frame(_pitcher_scene(cube_inside=False))
    tracked = set(range(world.n_segments))
    with pytest.raises(SetupFailed, match="nothing ended up inside"):
        fig1_goal("container-dump", world, kf, tracked)
    with pytest.raises(SetupFailed, match="revealed no new object"):
        fig1_goal("behind", world, kf, tracked)


def test_demo_config_names_a_missing_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="nope"):
        DemoConfig(checkpoints=(f"doom={tmp_path / 'nope'}",))
    with pytest.raises(ValueError, match="scenarios"):
        DemoConfig(checkpoints=(f"doom={tmp_path}",), scenarios=("kitchen",))


def test_shelf_demo_runs_every_checkpoint_on_the_same_scene(tmp_path, tiny_config):
    torch.manual_seed(0)
    specs = []
    for name in ("doom", "loom", "nomemory"):
        save_checkpoint(tmp_path / name, RelationalDynamics(tiny_config(name)).eval())
        specs.append(f"{name}={tmp_path / name}")
    cfg = DemoConfig(checkpoints=tuple(specs), scenarios=("shelf",), tries=4, run=RunConfig(max_steps=1, horizon=1),
                     out=str(tmp_path / "demo"))
    demo = run_demo(cfg, progress=False)
    shelf = demo["scenarios"]["shelf"]
    assert set(shelf["runs"]) == {"doom", "loom", "nomemory"}
    logs = [r["log"] for r in shelf["runs"].values()]
    setup = [[line for line in log if line.startswith(("set-up", "goal"))] for log in logs]
    assert setup[0] == setup[1] == setup[2]  # same seed, same set-up, same goal for every memory
    # Without memory the hidden goal object is lost: a run not reached, with the reason, not a stopped demo.
    lost = shelf["runs"]["nomemory"]
    assert not lost["reached"] and any("not in the model's state" in line for line in lost["log"])
    assert all(r["steps"] <= 1 for r in shelf["runs"].values())
    goal_size = len(shelf["goal"].split("&"))
    assert all(len(r["literals_held"]) == goal_size and r["reached"] == all(r["literals_held"])
               for r in shelf["runs"].values())
    out = tmp_path / "demo"
    assert json.loads((out / "demo.json").read_text())["scenarios"]["shelf"]["seed"] == shelf["seed"]
    assert (out / "summary.png").exists() and (out / "shelf" / "doom" / "run.gif").exists()


def test_default_goal_relates_a_visible_object_to_the_hidden_one():
    from rdmemory.evaluation.goal_choice import default_goal
    from rdmemory.vocabulary import RELATIONS

    world, kf = _frame(_pitcher_scene(cube_inside=True))
    goal = default_goal(world, kf, set(range(world.n_segments)))
    rel, args = goal.split("(")
    assert args == "obj_2, obj_1)" and rel in ("left", "right", "front", "behind")
    names = world.segment_names
    assert not kf.relations[names.index("obj_2"), names.index("obj_1"), RELATIONS.index(rel)]  # false now
    with pytest.raises(ValueError, match="no visible object can be placed beside obj_1"):
        default_goal(world, kf, set(range(world.n_segments)) - {names.index("obj_2")})


def test_default_goal_needs_a_hidden_object_and_moves_none_from_under_the_shelf():
    from rdmemory.evaluation.goal_choice import default_goal
    from rdmemory.sim.world import SHELF_BOARD_HALF, ShelfSpec

    world, kf = _frame(_pitcher_scene(cube_inside=False))
    with pytest.raises(ValueError, match="hid none of the known movable objects"):
        default_goal(world, kf, set(range(world.n_segments)))
    # obj_a lies under the shelf board, in view; obj_1 is hidden in the pitcher; obj_2 stands free.
    shelf = ShelfSpec(0.45, 0.27)
    base = _pitcher_scene(cube_inside=True)
    under = ObjectSpec("obj_a", "box", (0.02, 0.02, 0.02), (0.1, 0.8, 0.2, 1.0))
    y = shelf.y - SHELF_BOARD_HALF[1] + 0.03
    scene = SceneSpec((base.objects[0], under, *base.objects[1:]),
                      (base.poses[0], ObjectPose(0.45, y), *base.poses[1:]), shelf=shelf)
    world, kf = _frame(scene)
    names = world.segment_names
    a = names.index("obj_a")
    assert not kf.occluded[a]
    goal = default_goal(world, kf, set(range(world.n_segments)))
    assert goal.split("(")[1] == "obj_2, obj_1)"  # not obj_a, the first in order


def test_a_goal_needs_a_spot_in_reach_that_makes_it_hold():
    from rdmemory.evaluation.goal_choice import default_goal, placement_spots
    from rdmemory.sim.camera import NOVEL_CAMERA
    from rdmemory.sim.relations import relations
    from rdmemory.sim.world import SHELF_BOARD_HALF, ShelfSpec
    from rdmemory.vocabulary import RELATIONS

    # obj_h deep under the shelf board (hidden from the novel camera), obj_x free on the table.
    shelf = ShelfSpec(0.55, 0.27)
    h = ObjectSpec("obj_h", "box", (0.02, 0.02, 0.02), (0.9, 0.1, 0.1, 1.0))
    x = ObjectSpec("obj_x", "box", (0.02, 0.02, 0.02), (0.1, 0.2, 0.9, 1.0))
    y_h = shelf.y - SHELF_BOARD_HALF[1] + 0.05  # 6 cm short of the bounds: "room" for left by the old rule
    world, kf = _frame(SceneSpec((h, x), (ObjectPose(0.55, y_h), ObjectPose(0.45, -0.15)), shelf=shelf,
                                 camera=NOVEL_CAMERA))
    names = world.segment_names
    ih, ix = names.index("obj_h"), names.index("obj_x")
    assert kf.occluded[ih] and not kf.occluded[ix]
    # left(x, h) would need x at y > h's side within h's wedge: under or on the board, or past the bounds.
    assert len(placement_spots(world, kf, ix, ih, "left")) == 0
    front = placement_spots(world, kf, ix, ih, "front")
    assert len(front) > 0
    # Every spot makes the relation true for x's box set down there.
    half = (kf.boxes[ix, 1] - kf.boxes[ix, 0]) / 2
    for px, py in front[:: max(1, len(front) // 10)]:
        boxes = kf.boxes.copy()
        c = np.array([px, py, half[2]])
        boxes[ix] = [c - half, c + half]
        rel = relations(boxes, np.zeros((len(boxes),) * 2, bool), world.is_env, world.is_container)
        assert rel[ix, ih, RELATIONS.index("front")]
    assert default_goal(world, kf, set(range(world.n_segments))) == "front(obj_x, obj_h)"


def test_each_demo_run_writes_its_own_rerun_recording(tmp_path, monkeypatch, tiny_checkpoint):
    pytest.importorskip("rerun")
    from rdmemory.evaluation import demo

    ck = tiny_checkpoint
    asked = []
    # The runs themselves are tested elsewhere; here only which recording each run is asked to write.
    monkeypatch.setattr(demo, "run_episode", lambda rc, **kwargs: asked.append(rc.rerun))
    cfg = DemoConfig(checkpoints=(f"a={ck}", f"b={ck}"), scenarios=("shelf",), rerun=str(tmp_path / "v" / "demo.rrd"),
                     out=str(tmp_path / "out"))
    for spec in cfg.checkpoints:
        demo._play("shelf", cfg, spec, 0, strict=True)
    assert asked == [str(tmp_path / "v" / "demo-shelf-a.rrd"), str(tmp_path / "v" / "demo-shelf-b.rrd")]
