"""Occlusion, containers and skills on small fixed scenes (physics and rendering on the CPU)."""

import numpy as np
import pytest

from rdmemory.sim import assets, scenarios
from rdmemory.sim.assets import ObjectSpec
from rdmemory.sim.camera import RGBDCamera
from rdmemory.sim.observation import observe
from rdmemory.sim.relations import relations
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import ObjectPose, SceneSpec, ShelfSpec, World
from rdmemory.vocabulary import RELATIONS

RED = (0.9, 0.1, 0.1, 1.0)


def cube(name="cube", h=0.02):
    return ObjectSpec(name, "box", (h, h, h), RED)


def visible(scene: SceneSpec, name: str) -> int:
    world = World(scene)
    world.settle(0.3)
    cam = RGBDCamera(world.model, scene.camera)
    try:
        kf = observe(world, cam, np.random.default_rng(0))
    finally:
        cam.close()
    s = scene.segment_names.index(name)
    pts = kf.points[s]
    if kf.visible_pixels[s] > 0:  # every stored point lies on the object's box
        box = kf.boxes[s]
        assert np.all(pts >= box[0] - 0.01) and np.all(pts <= box[1] + 0.01)
    return int(kf.visible_pixels[s])


def test_open_table_object_is_visible():
    assert visible(SceneSpec((cube(),), (ObjectPose(0.45, 0.0),)), "cube") > 100


def test_a_mesh_of_several_objects_is_drawn_whole():
    # random_urdfs/049 holds 7 convex pieces; MuJoCo's OBJ loader drew the first alone (5 pixels on this view).
    spec = assets.sample_object(np.random.default_rng(0), ("mesh:random_urdfs/049/049.obj",), "blob")
    world = World(SceneSpec((spec,), (ObjectPose(0.5, 0.0),)))
    mesh = world.model.mesh("blob/mesh")
    assert int(mesh.facenum[0]) == len(assets.load_obj(spec.mesh)[1]) == 312
    assert visible(SceneSpec((spec,), (ObjectPose(0.5, 0.0),)), "blob") > 150


def test_obj_polygons_are_fanned_and_negative_indices_resolved(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1 2/2 3/3 4/4\no b\nv 0 0 1\nf -1 -2 -3\n")
    verts, faces = assets.parse_obj(str(path))
    with pytest.raises(ValueError, match="not a file inside pybullet_data"):
        assets.load_obj(str(path))  # a mesh of a scene must be one of pybullet_data's
    assert verts.shape == (5, 3)
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3], [4, 3, 2]])
    (tmp_path / "nofaces.obj").write_text("v 0 0 0\n")
    with pytest.raises(ValueError, match="nofaces.obj has no faces"):
        assets.parse_obj(str(tmp_path / "nofaces.obj"))
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    with pytest.raises(ValueError, match="bad.obj: a face refers to a vertex outside 1..2"):
        assets.parse_obj(str(tmp_path / "bad.obj"))


def test_object_behind_tall_box_has_no_points():
    occ = ObjectSpec("wall", "tall_box", (0.022, 0.07, 0.08), (0.5, 0.5, 0.5, 1))
    cam = SceneSpec((), ()).camera
    u = np.array([cam.position[0] - 0.55, cam.position[1]])
    u /= np.linalg.norm(u)
    back = np.array([0.55, 0.0]) - u * 0.08
    yaw = float(np.arctan2(u[1], u[0]))
    scene = SceneSpec(
        (occ, cube()), (ObjectPose(0.55, 0.0, yaw), ObjectPose(float(back[0]), float(back[1]))),
    )
    assert visible(scene, "cube") == 0


def test_placing_behind_the_tall_box_hides_the_object_and_leaves_the_box_standing():
    # At the old 2.5 cm gap the opening fingers pushed the box over (it fell ~0.12 m) on this scene.
    occ = ObjectSpec("wall", "tall_box", (0.022, 0.07, 0.08), (0.5, 0.5, 0.5, 1))
    cam = SceneSpec((), ()).camera
    yaw = float(np.arctan2(cam.position[1], cam.position[0] - 0.55))
    scene = SceneSpec((occ, cube(h=0.015)), (ObjectPose(0.55, 0.0, yaw), ObjectPose(0.42, -0.2, 0.7)))
    world = World(scene)
    world.settle(0.3)
    box_before = world.object_position(0).copy()
    result = execute(Controller(world), "pick_and_place", "cube", scenarios.behind_spot(world, "cube"))
    world.settle(0.3)
    assert result.status == "ok", result.status
    assert np.linalg.norm(world.object_position(0) - box_before) < 0.02
    cam = RGBDCamera(world.model, scene.camera)
    try:
        kf = observe(world, cam, np.random.default_rng(0))
    finally:
        cam.close()
    assert kf.occluded[scene.segment_names.index("cube")]


def test_object_in_pitcher_has_no_points():
    scene, _ = _cube_in_container("pitcher", 0.45)
    assert visible(scene, "cube") == 0


def test_object_under_shelf_has_no_points_but_beside_it_does():
    shelf = ShelfSpec(0.55, 0.27)
    hidden = SceneSpec((cube(),), (ObjectPose(0.58, 0.30),), shelf=shelf)
    beside = SceneSpec((cube(),), (ObjectPose(0.55, 0.05),), shelf=shelf)
    assert visible(hidden, "cube") == 0
    assert visible(beside, "cube") > 100


def test_under_and_on_the_shelf_board_are_relations_to_the_shelf():
    shelf = ShelfSpec(0.55, 0.27)
    scene = SceneSpec((cube("under"), cube("on"), cube("away")),
                      (ObjectPose(0.58, 0.30), ObjectPose(0.55, 0.27, z=0.24), ObjectPose(0.45, -0.2)), shelf=shelf)
    world = World(scene)
    world.settle(0.3)
    boxes = world.label_boxes()
    s, under, on, away = (scene.segment_names.index(n) for n in ("shelf", "under", "on", "away"))
    assert boxes[s, 0, 2] > 0.18 and world.segment_boxes()[s, 0, 2] < 0.01  # the board, not the legs
    r = relations(boxes, world.contact_matrix(), world.is_env, world.is_container)
    below, above = RELATIONS.index("below"), RELATIONS.index("above")
    assert r[under, s, below] and r[s, under, above]
    assert r[on, s, above] and not r[on, s, below]
    assert not r[away, s, below] and not r[away, s, above]


def _run(scene: SceneSpec, skill: str, name: str, params: tuple) -> tuple[World, object]:
    world = World(scene)
    world.settle(0.3)
    result = execute(Controller(world), skill, name, params)
    world.settle(0.3)
    return world, result


def test_push_moves_the_object_along_the_direction():
    world, result = _run(
        SceneSpec((cube(),), (ObjectPose(0.45, -0.1),)), "push", "cube", (np.pi / 2, 0.12)
    )
    p = world.object_position(0)
    assert result.status in ("ok", "missed")
    assert p[1] - (-0.1) > 0.05
    assert abs(p[0] - 0.45) < 0.03


def test_pick_and_place_puts_the_object_at_the_target():
    world, result = _run(
        SceneSpec((cube(),), (ObjectPose(0.42, -0.12),)), "pick_and_place", "cube", (0.55, 0.12)
    )
    assert result.success, result
    assert np.linalg.norm(world.object_position(0)[:2] - [0.55, 0.12]) < 0.05


def _cube_in_container(kind: str, x: float) -> tuple[SceneSpec, np.ndarray]:
    """A container at (x, 0) with a small cube in its cavity; also the cube's start (x, y)."""
    container = assets.make_container(np.random.default_rng(0), kind, kind)
    inside = np.array([x, 0.0]) + assets.CONTAINER_GEOMETRY[kind].cavity_centre()[:2]
    scene = SceneSpec(
        (container, cube(h=0.018)),
        (ObjectPose(x, 0.0), ObjectPose(float(inside[0]), float(inside[1]), 0.0, 0.03)),
    )
    return scene, inside


def test_container_carries_its_contents():
    scene, inside = _cube_in_container("bowl", 0.52)
    world, result = _run(scene, "pick_and_place", "bowl", (0.55, -0.15))
    assert result.success, result
    moved_bowl = world.object_position(0)[:2] - [0.52, 0.0]
    moved_cube = world.object_position(1)[:2] - inside
    assert np.linalg.norm(moved_bowl) > 0.1
    assert np.linalg.norm(moved_cube) > 0.08  # it may slide inside, but it travelled along
    r = relations(world.label_boxes(), world.contact_matrix(), world.is_env, world.is_container)
    assert r[2, 1, RELATIONS.index("inside")]


def test_placing_into_a_pitcher_leaves_the_pitcher_on_the_table():
    # Fully opened fingers used to wedge inside the pitcher, which then rode up with the hand.
    pitcher = assets.make_container(np.random.default_rng(0), "pitcher", "pitcher")
    inside = np.array([0.55, 0.0]) + assets.CONTAINER_GEOMETRY["pitcher"].cavity_centre()[:2]
    scene = SceneSpec((pitcher, cube(h=0.018)), (ObjectPose(0.55, 0.0), ObjectPose(0.42, -0.15)))
    world, result = _run(scene, "pick_and_place", "cube", tuple(float(v) for v in inside))
    assert result.status in ("ok", "misplaced"), result  # the hand may nudge the pitcher on its way in
    assert np.linalg.norm(world.object_position(0)[:2] - [0.55, 0.0]) < 0.05
    assert world.object_position(0)[2] < 0.1  # standing on the table, not in the hand
    r = relations(world.label_boxes(), world.contact_matrix(), world.is_env, world.is_container)
    assert r[2, 1, RELATIONS.index("inside")]


def test_pitcher_with_contents_is_carried():
    scene, inside = _cube_in_container("pitcher", 0.55)
    world, result = _run(scene, "pick_and_place", "pitcher", (0.6, -0.2))
    assert result.success, result  # the side grasp reaches its (lower) carry height
    assert np.linalg.norm(world.object_position(1)[:2] - inside) > 0.1


def test_dump_empties_the_container():
    from rdmemory.sim.skills.dump import contents

    scene, _ = _cube_in_container("bowl", 0.52)
    world = World(scene)
    world.settle(0.3)
    assert contents(world, 0) == [2]  # the cube (segment 2) is what the dump is judged by
    world, result = _run(scene, "pick_and_dump", "bowl", (0.55, -0.18))
    assert result.success and result.status == "ok", result
    r = relations(world.label_boxes(), world.contact_matrix(), world.is_env, world.is_container)
    assert not r[2, 1, RELATIONS.index("inside")]


def test_unknown_skill_and_object_raise():
    world = World(SceneSpec((cube(),), (ObjectPose(0.45, 0.0),)))
    ctrl = Controller(world)
    with pytest.raises(ValueError, match="unknown skill"):
        execute(ctrl, "throw", "cube", (0.0,))
    with pytest.raises(KeyError, match="no object named 'mug'"):
        execute(ctrl, "push", "mug", (0.0, 0.1))
    with pytest.raises(ValueError, match="push takes"):
        execute(ctrl, "push", "cube", (0.0,))




def test_a_scene_settles_still_before_its_first_key_frame():
    # Mesh objects dropped onto the table rock on after a fixed short settle; the first key frame waits for rest.
    from rdmemory.sim.camera import NOVEL_CAMERA

    cfg = scenarios.EpisodeConfig("random", 5, 0, assets.TEST_SHAPES)
    drift = []
    for still in (False, True):
        world = World(scenarios.sample_scene(np.random.default_rng(9), cfg, NOVEL_CAMERA))  # a mesh that rocks
        world.settle(0.3)
        if still:
            assert world.settle_still() < 1.0
        before = np.array([world.object_position(i) for i in range(len(world.scene.objects))])
        world.settle(0.5)
        drift.append(np.abs(np.array([world.object_position(i) for i in range(len(world.scene.objects))])
                            - before).max())
    assert drift[0] > 0.005 and drift[1] < 0.001, drift


def test_an_object_behind_a_turned_tall_box_is_related_to_it():
    # Turned towards a camera off to the side, the thin box's world-aligned box reaches past the object set down
    # behind it; its oriented footprint does not.
    from rdmemory.sim.camera import CameraSpec

    occ = ObjectSpec("wall", "tall_box", (0.022, 0.07, 0.1), (0.5, 0.5, 0.5, 1))
    cam = CameraSpec((1.1, 0.6, 0.95), (0.45, 0.0, 0.0))
    u = np.array([cam.position[0] - 0.55, cam.position[1]])
    u /= np.linalg.norm(u)
    back = np.array([0.55, 0.0]) - u * (0.022 + 0.02 + 0.01)  # 1 cm behind its face
    scene = SceneSpec((occ, cube()), (ObjectPose(0.55, 0.0, float(np.arctan2(u[1], u[0]))),
                                      ObjectPose(float(back[0]), float(back[1]))), camera=cam)
    world = World(scene)
    world.settle(0.3)
    args = (world.label_boxes(), world.contact_matrix(), world.is_env, world.is_container)
    directional = [RELATIONS.index(r) for r in ("left", "right", "front", "behind")]
    plain, oriented = relations(*args), relations(*args, world.label_footprints())
    box, obj = 1, 2
    assert not plain[obj, box, directional].any()  # the world-aligned box relates them by nothing
    assert oriented[obj, box, RELATIONS.index("front")] and not oriented[obj, box, RELATIONS.index("behind")]
    np.testing.assert_array_equal(np.delete(plain, directional, axis=2), np.delete(oriented, directional, axis=2))
