"""What the skills check before they move: collisions of the planned arm, a grasp yaw clear of the shelf, a
push under the shelf that gets down to the object, containers whose tab the arm cannot reach."""

import mujoco
import numpy as np
import pytest

from rdmemory.sim import assets, skills
from rdmemory.sim.assets import ObjectSpec
from rdmemory.sim.robot import HOME_Q, TOP_DOWN_REACH, rotation_side, rotation_top_down
from rdmemory.sim.scenarios import _under_shelf
from rdmemory.sim.skills import grasping, place
from rdmemory.sim.skills.push import PUSH_GAP, TALL_PUSH_BACK
from rdmemory.sim.world import SHELF_BOARD_HALF, ObjectPose, SceneSpec, ShelfSpec, World

RED = (0.9, 0.1, 0.1, 1.0)
SHELF = ShelfSpec(0.55, 0.27)


def _world(scene: SceneSpec) -> tuple[World, skills.Controller]:
    world = World(scene)
    world.settle(0.3)
    return world, skills.Controller(world)


def _cube(h: float = 0.025) -> ObjectSpec:
    return ObjectSpec("cube", "box", (h, h, h), RED)


def _tall_box() -> ObjectSpec:
    return ObjectSpec("box", "tall_box", (0.022, 0.07, 0.08), (0.2, 0.2, 0.8, 1.0), mass=0.3)


def test_contacts_at_sees_the_table_and_leaves_the_scene_alone():
    world, ctrl = _world(SceneSpec((_cube(),), (ObjectPose(0.45, -0.2),)))
    assert ctrl.contacts_at(HOME_Q) == set()
    below = ctrl.ik.solve(np.array([0.5, 0.1, -0.03]), rotation_top_down(0.0), HOME_Q)
    before = world.data.qpos.copy()
    assert 0 in ctrl.contacts_at(below.q)  # segment 0: the table
    np.testing.assert_array_equal(world.data.qpos, before)


def test_grasp_beside_the_shelf_board_turns_the_hand_clear_of_it():
    world, ctrl = _world(SceneSpec((_cube(),), (ObjectPose(0.37, 0.25, 0.6),), shelf=SHELF))
    box = grasping.segment_box(world, 0)
    target = np.array([*(box[0, :2] + box[1, :2]) / 2, box[1, 2] - grasping.GRASP_DEPTH])
    rule = rotation_top_down(grasping.wrap_yaw(grasping.grasp_yaw(world, 0)))
    # The narrow-side rule's hand would sit on the board (segment 1) on its way down: it used to close there,
    # 15 cm above the cube.
    assert 1 in ctrl.path_contacts([(target + [0, 0, 0.15], 1.0), (target, 0.05)], rule)
    result = skills.pick_and_place(ctrl, "cube", 0.45, -0.1)
    assert result.success, result
    assert np.linalg.norm(world.object_position(0)[:2] - [0.45, -0.1]) < 0.05


def test_a_cube_against_the_tall_box_is_picked_with_the_hand_leaning_away_and_the_box_stays_up():
    box = _tall_box()
    beside = ObjectPose(0.5 - 0.022 - 0.025 - 0.005, 0.0)  # the cube 5 mm from the box's face, on the robot's side
    world, ctrl = _world(SceneSpec((box, _cube()), (ObjectPose(0.5, 0.0), beside)))
    b = grasping.segment_box(world, 1)
    target = np.array([*(b[0, :2] + b[1, :2]) / 2, b[1, 2] - grasping.GRASP_DEPTH])
    for yaw in (0.0, np.pi / 2, np.pi / 4):  # every upright hand lands on the box (segment 1) on its way down
        assert 1 in ctrl.path_contacts([(target + [0, 0, 0.15], 1.0), (target, 0.05)], rotation_top_down(yaw))
    assert grasping.tilted(grasping.top_grasp_rotation(ctrl, 1, target))
    box_before = world.object_position(0).copy()
    result = skills.pick_and_place(ctrl, "cube", 0.45, -0.25)
    world.settle(0.3)
    assert result.success, result
    # Lifted straight up, or sent home from the tilted posture, the arm toppled the box.
    np.testing.assert_allclose(world.object_position(0), box_before, atol=0.01)


def test_a_bar_set_down_beside_the_tall_box_is_held_so_that_the_hand_clears_the_box():
    box = _tall_box()
    bar = ObjectSpec("bar", "box", (0.035, 0.02, 0.025), RED)
    world, ctrl = _world(SceneSpec((box, bar), (ObjectPose(0.5, 0.0), ObjectPose(0.40, -0.22))))
    # 3 cm beyond the box's end: the narrow-side rule's hand, long across the bar, would come down on the box
    # and topple it; held across its long side, the hand clears it.
    spot = (0.5, -0.07 - 0.03 - 0.02)
    result = skills.pick_and_place(ctrl, "bar", *spot)
    world.settle(0.3)
    assert result.success, result
    np.testing.assert_allclose(world.object_position(0), [0.5, 0.0, 0.08], atol=0.01)


def test_the_width_across_the_fingers_is_the_tilted_meshs_own_not_its_turned_boxs():
    spec = assets.sample_object(np.random.default_rng(0), ("mesh:duck.obj",), "duck")
    world = World(SceneSpec((spec,), (ObjectPose(0.5, 0.0),)))
    adr = world.object_qadr[0]
    world.data.qpos[adr + 3 : adr + 7] = [np.cos(0.3), np.sin(0.3), 0.0, 0.0]  # rolled 34 deg about x
    mujoco.mj_forward(world.model, world.data)
    box = world.segment_boxes()[1]  # the vertices' world box: exact
    assert grasping.width_across(world, 0, np.pi / 2) == pytest.approx(box[1, 0] - box[0, 0])  # across x
    assert grasping.width_across(world, 0, 0.0) == pytest.approx(box[1, 1] - box[0, 1])  # across y
    # The object's box turned with it (the rule until 2026-12-15) is wider across y than the duck is.
    turned = np.abs(world.data.body("duck").xmat.reshape(3, 3)[1]) @ np.array(spec.half_extents) * 2
    assert grasping.width_across(world, 0, 0.0) < turned - 0.003


def test_push_under_the_shelf_gets_the_object_under_the_board():
    inner = SHELF.y - SHELF_BOARD_HALF[1]
    world, ctrl = _world(SceneSpec((_cube(0.02),), (ObjectPose(0.55, inner - 0.11),), shelf=SHELF))
    skill, name, params = _under_shelf(np.random.default_rng(0), world, "cube")
    result = skills.execute(ctrl, skill, name, params)
    world.settle(0.3)
    assert result.success, result
    # Its near side well in under the board (the training camera sees ~4 cm in; aiming the push at the far side
    # left this cube's near side 4-6 cm in).
    assert grasping.segment_box(world, 0)[0, 1] > inner + 0.07


def test_a_push_whose_hand_lands_on_the_shelf_is_blocked_and_strokes_nothing():
    # As in a planning run: a cube near the robot, in front of the shelf's near corner, pushed away from it.
    world, ctrl = _world(SceneSpec((_cube(0.03),), (ObjectPose(0.375, 0.10),), shelf=ShelfSpec(0.537, 0.274)))
    p0 = world.object_position(0).copy()
    result = skills.push(ctrl, "cube", -0.89, 0.2)
    assert result.status == "blocked", result
    np.testing.assert_allclose(world.object_position(0), p0, atol=0.005)
    # Away from the shelf the same push goes ahead.
    world, ctrl = _world(SceneSpec((_cube(0.03),), (ObjectPose(0.375, 0.10),)))
    result = skills.push(ctrl, "cube", -0.89, 0.2)
    assert result.success, result
    assert np.linalg.norm(world.object_position(0)[:2] - p0[:2]) > 0.1


def test_a_stroke_is_one_smooth_profile_over_its_waypoints():
    # ``track`` slows to rest at every waypoint; a pushed object slid on alone at each stop.
    world, ctrl = _world(SceneSpec((_cube(),), (ObjectPose(0.45, -0.2),)))
    rot = rotation_top_down(0.0)
    assert ctrl.move(np.array([0.45, 0.1, 0.1]), rot)
    qs, _ = ctrl.plan_line(np.array([0.45, 0.1, 0.1]), np.array([0.6, 0.1, 0.1]), rot, ctrl.q, step=0.03)
    commands = []
    ctrl.on_tick = lambda: commands.append(world.data.ctrl[:world.n_arm_act].copy())
    ctrl.track_smooth(qs, 1.0)
    speed = np.linalg.norm(np.diff(np.stack(commands), axis=0), axis=1)  # (ticks - 1,)
    np.testing.assert_allclose(commands[-1], qs[-1])
    middle = speed[len(speed) // 4: 3 * len(speed) // 4]
    assert speed[0] < 0.2 * middle.max() and speed[-1] < 0.2 * middle.max()  # slow only at the two ends
    assert middle.min() > 0.5 * middle.max(), middle  # no stop at the waypoints between


@pytest.mark.parametrize("turn", [0.0, np.pi / 2], ids=["across its thin side", "along its wide side"])
def test_a_pushed_tall_box_slides_upright_by_the_stroke(turn: float):
    # A box as the scenarios' occluder, turned 0.5 rad. An upright hand's wrist met it 13-24 cm up and knocked it
    # over (12 of 12 pushes across its thin side); the start, set from its world box, left the pads up to 5 cm
    # short of it.
    box = ObjectSpec("box", "tall_box", (0.022, 0.07, 0.10), (0.2, 0.2, 0.8, 1.0), mass=0.3)
    world, ctrl = _world(SceneSpec((box,), (ObjectPose(0.48, 0.05, 0.5),)))
    p0 = world.object_position(0).copy()
    result = skills.push(ctrl, "box", 0.5 + turn, 0.12)
    world.settle(0.5)
    assert result.success, result
    up = world.data.body("box").xmat.reshape(3, 3)[2, 2]
    assert up > np.cos(np.radians(5)), np.degrees(np.arccos(up))
    # The pads start PUSH_GAP + TALL_PUSH_BACK behind its near side and lead the site by 1.4 cm.
    moved = np.linalg.norm(world.object_position(0)[:2] - p0[:2])
    assert moved == pytest.approx(0.12 - PUSH_GAP - TALL_PUSH_BACK + 0.014, abs=0.01)


def test_push_out_of_reach_says_which_strokes_the_arm_cannot_follow():
    # A cube of NOMINAL_HALF pushed straight away from the base: a 0.12 m stroke ends 0.73 m out, a 0.25 m one
    # 0.86 m out, past TOP_DOWN_REACH; the skill agrees.
    bearing = float(np.arctan2(0.30, 0.60))
    centre = np.array([[0.60, 0.30], [0.60, 0.30]])
    beyond = skills.push_out_of_reach(centre, np.array([bearing, bearing]), np.array([0.12, 0.25]))
    assert beyond[0] == 0.0 and beyond[1] == pytest.approx(np.hypot(0.6, 0.3) + 0.19 - TOP_DOWN_REACH, abs=1e-9)
    for length, status in ((0.12, "ok"), (0.25, "unreachable")):
        world, ctrl = _world(SceneSpec((_cube(0.03),), (ObjectPose(0.60, 0.30),)))
        result = skills.push(ctrl, "cube", bearing, length)
        assert result.status == status, (length, result)


def test_a_pushed_ellipsoid_comes_to_rest():
    obj = assets.sample_object(np.random.default_rng(3), ("ellipsoid",), "egg")
    assert obj.half_extents[2] == min(obj.half_extents)  # it lies on its shortest axis
    world, ctrl = _world(SceneSpec((obj,), (ObjectPose(0.45, -0.1, 0.3),)))
    skills.push(ctrl, "egg", 0.0, 0.12)
    world.settle(1.0)
    speed = np.linalg.norm(world.data.qvel[world.object_dadr[0]:world.object_dadr[0] + 3])
    assert speed < 0.01, speed


def _bowl(x: float, y: float, yaw: float) -> tuple[World, skills.Controller, np.ndarray, np.ndarray]:
    """A bowl with its tab towards the robot; also the side-grasp approach (above, in front, at the tab)."""
    bowl = assets.make_container(np.random.default_rng(0), "bowl", "bowl")
    world, ctrl = _world(SceneSpec((bowl,), (ObjectPose(x, y, yaw),)))
    body = world.data.body("bowl")
    rmat = body.xmat.reshape(3, 3)
    tab = body.xpos + rmat @ assets.CONTAINER_GEOMETRY["bowl"].tab_centre()
    out = rmat @ np.array([-1.0, 0.0, 0.0])
    out = np.array([out[0], out[1], 0.0]) / np.linalg.norm(out[:2])
    rot = rotation_side(float(np.arctan2(-out[1], -out[0])))
    pre = tab + out * 0.12
    return world, ctrl, rot, np.array([pre + [0, 0, 0.1], pre, tab + out * 0.002])


def test_a_tab_near_the_robot_is_grasped_with_the_elbow_out_of_the_table():
    world, ctrl, rot, (above, pre, tab) = _bowl(0.51, 0.05, 0.09)
    # The IK's first posture drives the forearm into the table on the way in (it used to stall there, the
    # hand 3.5 cm low, and close on nothing).
    assert 0 in ctrl.path_contacts([(above, 1.0), (pre, 1.0), (tab, 0.03)], rot, depth=grasping.TAB_CONTACT_DEPTH)
    result = skills.pick_and_dump(ctrl, "bowl", 0.5, -0.1)
    assert result.success, result


def test_a_tab_no_posture_reaches_is_not_tried():
    world, ctrl, _, _ = _bowl(0.45, 0.1, 0.2)
    before = world.object_position(0)
    result = skills.pick_and_dump(ctrl, "bowl", 0.5, -0.1)
    assert result.status == "blocked", result
    assert np.linalg.norm(world.object_position(0) - before) < 0.005


def test_an_object_is_let_go_above_a_pitcher_and_the_pitcher_stays_down():
    # A duck set down inside the pitcher: the fingers, lowered with it, wedged against the walls and the
    # pitcher rode up with the hand (1 placement into a pitcher in 8 in the v3 test-carry episodes).
    pitcher = assets.make_container(np.random.default_rng(0), "pitcher", "pitcher")
    duck = ObjectSpec("duck", "mesh", (0.028, 0.026, 0.0195), RED, mesh="duck.obj", mesh_scale=0.03384)
    world, ctrl = _world(SceneSpec((pitcher, duck), (ObjectPose(0.51, -0.17, -0.32), ObjectPose(0.5, 0.19, 1.0))))
    body = world.data.body("pitcher")
    cavity = body.xpos + body.xmat.reshape(3, 3) @ assets.CONTAINER_GEOMETRY["pitcher"].cavity_centre()
    rim = place.container_rim(world, 1, *cavity[:2])
    assert rim is not None and abs(rim - grasping.segment_box(world, 0)[1, 2]) < 1e-9
    assert place.container_rim(world, 1, 0.3, 0.2) is None  # over the bare table
    result = skills.pick_and_place(ctrl, "duck", *cavity[:2])
    world.settle(0.3)
    assert result.success, result
    assert world.object_position(0)[2] < 0.1  # the pitcher stands on the table
    assert world.object_position(1)[2] < rim  # the duck is in it


def test_a_pushed_capsule_stays_on_the_table():
    # An upright capsule wedged between the pads, and until 2026-12-15 the hand carried it home ("ok").
    capsule = ObjectSpec("capsule", "capsule", (0.025, 0.025, 0.0315), RED)
    world, ctrl = _world(SceneSpec((capsule,), (ObjectPose(0.396, 0.0886),)))
    result = skills.push(ctrl, "capsule", 1.169, 0.1415)
    assert result.status == "ok", result
    assert world.object_position(0)[2] < 0.04 and np.linalg.norm(world.object_position(0)[:2] - [0.427, 0.169]) < 0.03
