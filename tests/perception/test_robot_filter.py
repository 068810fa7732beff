import numpy as np

from rdmemory.perception.robot_filter import RobotSelfFilter
from rdmemory.sim.assets import ObjectSpec
from rdmemory.sim.camera import RGBDCamera
from rdmemory.sim.observation import observe
from rdmemory.sim.robot import READY_Q
from rdmemory.sim.world import ObjectPose, SceneSpec, World


def test_filter_removes_the_arm_anywhere_and_keeps_the_scene():
    scene = SceneSpec(objects=(ObjectSpec("cube", "box", (0.02, 0.02, 0.02), (0.9, 0.1, 0.1, 1.0)),),
                      poses=(ObjectPose(0.45, 0.1, 0.0),))
    world = World(scene)
    world.data.qpos[world.arm_qadr] = READY_Q  # arm reaching over the table, in view
    world.settle(0.05)
    cam = RGBDCamera(world.model, scene.camera)
    try:
        kf = observe(world, cam, np.random.default_rng(0))
    finally:
        cam.close()
    q = world.data.qpos[:9]
    f = RobotSelfFilter()
    assert len(kf.robot_points) > 50
    assert f.robot_mask(kf.robot_points, q).mean() > 0.98
    scene_pts = np.vstack(kf.points)
    assert f.robot_mask(scene_pts, q).mean() < 0.01
    # At home the same points are far from the arm: the filter follows the joints.
    assert f.robot_mask(kf.robot_points, np.zeros(9)).mean() < 0.5
