import numpy as np
import pytest

from rdmemory.sim.relations import relations
from rdmemory.vocabulary import RELATIONS


def box(cx, cy, cz, hx=0.02, hy=0.02, hz=0.02):
    return [[cx - hx, cy - hy, cz - hz], [cx + hx, cy + hy, cz + hz]]


def rel(boxes, contact=None, is_env=None, is_container=None):
    boxes = np.asarray(boxes, float)
    n = len(boxes)
    contact = np.zeros((n, n), bool) if contact is None else contact
    is_env = np.zeros(n, bool) if is_env is None else np.asarray(is_env)
    is_container = ~is_env if is_container is None else np.asarray(is_container)
    r = relations(boxes, contact, is_env, is_container)
    return lambda name, i, j: bool(r[i, j, RELATIONS.index(name)])


def test_left_right_are_robot_y_axis():
    r = rel([box(0.5, 0.2, 0.02), box(0.5, 0.0, 0.02)])
    assert r("left", 0, 1) and r("right", 1, 0)
    assert not r("right", 0, 1) and not r("left", 1, 0)
    assert not r("front", 0, 1) and not r("behind", 0, 1)


def test_front_is_nearer_the_robot_and_behind_farther():
    r = rel([box(0.3, 0.0, 0.02), box(0.5, 0.0, 0.02)])
    assert r("front", 0, 1) and r("behind", 1, 0)
    assert not r("behind", 0, 1)


def test_above_below():
    r = rel([box(0.5, 0.0, 0.10), box(0.5, 0.0, 0.02)])
    assert r("above", 0, 1) and r("below", 1, 0) and not r("below", 0, 1)


def test_wedge_rejects_diagonal_placement():
    # 0.2 m along y but 0.4 m along x: outside the 45-degree wedge, so neither left nor behind
    # of the other by the y test.
    r = rel([box(0.9, 0.2, 0.02), box(0.5, 0.0, 0.02)])
    assert not r("left", 0, 1)
    assert r("behind", 0, 1)


def test_overlapping_boxes_have_no_direction():
    r = rel([box(0.5, 0.01, 0.02), box(0.5, 0.0, 0.02)])
    assert not any(r(k, 0, 1) for k in ("left", "right", "front", "behind", "above", "below"))


def test_contact_is_symmetric_and_from_contacts_only():
    c = np.array([[False, True], [False, False]])
    r = rel([box(0.5, 0.0, 0.02), box(0.9, 0.0, 0.02)], contact=c)
    assert r("contact", 0, 1) and r("contact", 1, 0)
    r2 = rel([box(0.5, 0.0, 0.02), box(0.5, 0.04, 0.02)])
    assert not r2("contact", 0, 1)


def test_boundary_near_edge_of_large_support_only():
    table = [[-0.15, -0.45, -0.04], [0.85, 0.45, 0.0]]
    near = box(0.5, 0.40, 0.02)
    middle = box(0.4, 0.0, 0.02)
    small_support = box(0.5, 0.40, -0.01, 0.05, 0.05, 0.01)
    r = rel([table, near, middle, small_support], is_env=[True, False, False, False])
    assert r("boundary", 1, 0)
    assert not r("boundary", 2, 0)
    assert not r("boundary", 1, 3)  # support smaller than 0.2 m
    assert not r("boundary", 0, 1)


def test_inside_with_three_centimetre_top_tolerance():
    bowl = [[0.4, -0.08, 0.0], [0.56, 0.08, 0.075]]
    inner = box(0.48, 0.0, 0.04, 0.02, 0.02, 0.03)  # top at 0.07
    sticking = box(0.48, 0.0, 0.07, 0.02, 0.02, 0.03)  # top at 0.10, within 0.075 + 0.03
    too_tall = box(0.48, 0.0, 0.09, 0.02, 0.02, 0.04)  # top at 0.13
    outside = box(0.7, 0.0, 0.03)
    r = rel([bowl, inner, sticking, too_tall, outside])
    assert r("inside", 1, 0) and r("inside", 2, 0)
    assert not r("inside", 3, 0) and not r("inside", 4, 0)
    assert not r("inside", 0, 1)


def test_nothing_is_inside_the_environment():
    table = [[-0.15, -0.45, -0.04], [0.85, 0.45, 0.0]]
    flat = [[0.4, 0.0, -0.002], [0.45, 0.05, 0.01]]
    r = rel([table, flat], is_env=[True, False])
    assert not r("inside", 1, 0)


def test_diagonal_is_false_and_bad_boxes_raise():
    r = relations(np.asarray([box(0, 0, 0)], float), np.ones((1, 1), bool), np.zeros(1, bool), np.zeros(1, bool))
    assert not r.any()
    with pytest.raises(ValueError, match="NaN"):
        relations(np.full((2, 2, 3), np.nan), np.zeros((2, 2), bool), np.zeros(2, bool), np.zeros(2, bool))
    with pytest.raises(ValueError, match="shape|must be"):
        relations(np.zeros((2, 3)), np.zeros((2, 2), bool), np.zeros(2, bool), np.zeros(2, bool))


def test_mesh_box_is_the_vertices_box_not_the_inertia_frame_box():
    """MuJoCo re-orients meshes to their principal axes; the segment box must still be tight."""
    import mujoco

    from rdmemory.sim import assets
    from rdmemory.sim.world import ObjectPose, SceneSpec, World

    rng = np.random.default_rng(0)
    obj = next(o for o in (assets.sample_object(rng, assets.TEST_SHAPES, "m") for _ in range(50)) if o.shape == "mesh")
    world = World(SceneSpec((obj,), (ObjectPose(0.45, 0.0),)))
    world.settle(0.3)
    box = world.segment_boxes()[world.scene.n_env]
    g = next(g for g in range(world.model.ngeom) if world.geom_segment[g] == world.scene.n_env
             and world.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH)
    m, d = world.model, world.data
    a, n = m.mesh_vertadr[m.geom_dataid[g]], m.mesh_vertnum[m.geom_dataid[g]]
    verts = m.mesh_vert[a:a + n] @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
    np.testing.assert_allclose(box[0], verts.min(0), atol=1e-6)
    np.testing.assert_allclose(box[1], verts.max(0), atol=1e-6)
    assert box[0, 2] > -0.005  # resting on the table, not sunk into it


def test_a_tumbled_ellipsoid_or_capsules_box_is_its_own_not_its_turned_boxs():
    """Until 2026-12-15 a turned primitive's box came from its local box's corners: the grasp aimed 1.8 cm under
    that too-high top, at the very top of a tumbled ellipsoid, and closed on nothing."""
    import mujoco

    from rdmemory.sim.assets import ObjectSpec
    from rdmemory.sim.world import ObjectPose, SceneSpec, World

    rgba = (0.9, 0.1, 0.1, 1.0)
    egg = ObjectSpec("egg", "ellipsoid", (0.035, 0.025, 0.02), rgba)
    pill = ObjectSpec("pill", "capsule", (0.02, 0.02, 0.04), rgba)
    world = World(SceneSpec((egg, pill), (ObjectPose(0.45, -0.1), ObjectPose(0.45, 0.1))))
    for i in (0, 1):  # turned 40 deg about x, 30 about z
        adr = world.object_qadr[i]
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, [np.cos(0.26), 0, 0, np.sin(0.26)], [np.cos(0.35), np.sin(0.35), 0, 0])
        world.data.qpos[adr + 3 : adr + 7] = q
    mujoco.mj_forward(world.model, world.data)
    boxes = world.segment_boxes()
    for i, seg in enumerate((world.scene.n_env, world.scene.n_env + 1)):
        g = next(g for g in range(world.model.ngeom) if world.geom_segment[g] == seg)
        r, c, size = world.data.geom_xmat[g].reshape(3, 3), world.data.geom_xpos[g], world.model.geom_size[g]
        if i == 0:  # ellipsoid: half extent along world axis k = |row k of R scaled by the semi-axes|
            half = np.linalg.norm(r * size[:3], axis=1)
        else:  # capsule: its axis' projection plus the radius
            half = np.abs(r[:, 2]) * size[1] + size[0]
        np.testing.assert_allclose(boxes[seg, 0], c - half, atol=1e-9)
        np.testing.assert_allclose(boxes[seg, 1], c + half, atol=1e-9)
        corners = np.abs(r) @ world.model.geom_aabb[g, 3:]  # the old rule
        assert np.all(half <= corners + 1e-12) and np.any(half < corners - 0.003)


def test_inside_needs_a_container():
    # A capsule lying beside a fallen tall box lies within the box's world-aligned box: not inside it.
    boxes = [box(0.5, 0.0, 0.02, 0.03, 0.02, 0.02), box(0.5, 0.0, 0.04, 0.12, 0.05, 0.04)]
    assert rel(boxes, is_container=[False, True])("inside", 0, 1)
    assert not rel(boxes, is_container=[False, False])("inside", 0, 1)


def test_footprint_face_is_the_crossing_at_the_lateral_position():
    from rdmemory.sim.relations import footprint_face

    diamond = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # |x| + |y| <= 1
    lateral = np.array([0.0, 0.5, -0.5, 3.0])  # y of each query; 3.0 lies past the footprint: clamped to its tip
    np.testing.assert_allclose(footprint_face(diamond, lateral, axis=0, sign=+1), [1.0, 0.5, 0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(footprint_face(diamond, lateral, axis=0, sign=-1), [-1.0, -0.5, -0.5, 0.0], atol=1e-6)
