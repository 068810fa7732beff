"""The scripted policies: a planning set-up is the data episode without its revealing last action."""

import numpy as np
import pytest

from rdmemory.sim import assets
from rdmemory.sim.camera import TRAIN_CAMERA
from rdmemory.sim.scenarios import EpisodeConfig, episode_actions, sample_scene
from rdmemory.sim.world import World


@pytest.mark.parametrize("scenario", ["container", "behind", "carry", "contained", "pushed"])
def test_a_set_up_without_reveal_stops_before_the_object_comes_back(scenario):
    cfg = EpisodeConfig(scenario, 4, 1, assets.TRAIN_SHAPES)
    scene = sample_scene(np.random.default_rng(3), cfg, TRAIN_CAMERA)
    world = World(scene)
    world.settle(0.3)
    # Not executed: the scripted policy reads the (unchanged) state, so both runs see the same world.
    full = list(episode_actions(np.random.default_rng(5), world, cfg))
    setup = list(episode_actions(np.random.default_rng(5), world, cfg, reveal=False))
    assert [a[:2] for a in setup] == [a[:2] for a in full[:-1]]
    skill, name, _ = full[-1]
    container_or_box = scene.objects[0].name
    assert name == container_or_box and skill == ("push" if scenario == "behind" else "pick_and_dump")


def test_pushed_never_dumps_a_pitcher_that_lies_on_its_side():
    import mujoco

    from rdmemory.sim.skills.grasping import lies_on_side

    cfg = EpisodeConfig("pushed", 4, 0, assets.TRAIN_SHAPES)
    world = World(sample_scene(np.random.default_rng(3), cfg, TRAIN_CAMERA))
    world.settle(0.3)

    def last_skills():  # not executed: every draw sees the pitcher as it lies now
        return {list(episode_actions(np.random.default_rng(s), world, cfg))[-1][0] for s in range(16)}

    assert "pick_and_dump" in last_skills()
    adr = world.object_qadr[0]
    world.data.qpos[adr + 2] = 0.06
    world.data.qpos[adr + 3 : adr + 7] = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # 90 deg about y: tab up
    mujoco.mj_forward(world.model, world.data)
    assert lies_on_side(world, 0)
    assert last_skills() == {"push"}


def test_a_container_scene_can_ask_for_the_pitcher():
    kinds = {sample_scene(np.random.default_rng(s), EpisodeConfig("container", 4, 0, assets.TEST_SHAPES),
                          TRAIN_CAMERA).objects[0].shape for s in range(8)}
    assert kinds == {"bowl", "pitcher"}  # as the datasets draw them
    for s in range(8):
        cfg = EpisodeConfig("container", 4, 0, assets.TEST_SHAPES, container="pitcher")
        assert sample_scene(np.random.default_rng(s), cfg, TRAIN_CAMERA).objects[0].shape == "pitcher"
    with pytest.raises(ValueError, match="container must be .* got 'mug'"):
        EpisodeConfig("container", 4, 0, container="mug")


def test_distractors_keep_clear_of_what_hides_and_is_hidden():
    import numpy as np

    from rdmemory.sim import assets, scenarios
    from rdmemory.sim.camera import NOVEL_CAMERA
    from rdmemory.sim.world import World

    cfg = scenarios.EpisodeConfig("behind", 5, 3, assets.TEST_SHAPES)
    world = World(scenarios.sample_scene(np.random.default_rng(3), cfg, NOVEL_CAMERA))
    names = [o.name for o in world.scene.objects]
    keep = [world.object_position(0)[:2]]
    rng = np.random.default_rng(0)
    drawn = [scenarios.random_action(rng, world, names[1:], spare=(names[0],)) for _ in range(30)]
    clear = [scenarios._clear_of(world, a, keep) for a in drawn]
    unspared = [scenarios._clear_of(world, scenarios.random_action(rng, world, names[1:]), keep) for _ in range(30)]
    assert sum(clear) > sum(unspared) and sum(clear) >= 27  # almost always a clear draw exists


def test_an_edge_push_sends_the_object_to_the_table_boundary():
    from rdmemory.sim import scenarios, skills
    from rdmemory.sim.world import ObjectPose, SceneSpec
    from rdmemory.vocabulary import relation_index

    cube = assets.ObjectSpec("cube", "box", (0.025, 0.025, 0.025), (0.9, 0.1, 0.1, 1.0))
    world = World(SceneSpec((cube,), (ObjectPose(0.45, 0.2),)))
    world.settle(0.3)
    skill, name, (direction, length) = scenarios._edge_push(np.random.default_rng(0), world, "cube")
    assert skill == "push" and abs(direction - np.pi / 2) <= 0.15  # the left edge is nearest
    assert 0.45 - 0.2 - scenarios.EDGE_BAND[1] <= length <= 0.45 - 0.2 - scenarios.EDGE_BAND[0]
    boundary = relation_index("boundary")
    assert not world.label_relations()[1, 0, boundary]  # segment 1: the cube; 0: the table
    result = skills.execute(skills.Controller(world), skill, name, (direction, length))
    assert result.success, result.status
    assert world.label_relations()[1, 0, boundary]


def test_edge_pushes_end_short_of_the_band_in_it_and_past_the_edge_and_spare_what_fell():
    from rdmemory.sim import scenarios, skills
    from rdmemory.sim.world import ObjectPose, SceneSpec

    cube = assets.ObjectSpec("cube", "box", (0.025, 0.025, 0.025), (0.9, 0.1, 0.1, 1.0))
    world = World(SceneSpec((cube,), (ObjectPose(0.45, 0.3),)))  # 15 cm from the left edge
    world.settle(0.3)
    rng = np.random.default_rng(0)
    drawn = [scenarios.edge_action(rng, world, ["cube"]) for _ in range(200)]
    assert all(a[0] == "push" and abs(a[2][0] - np.pi / 2) <= 0.15 for a in drawn)
    # A push moves its object about 4 cm less than its length: ending short of the band (10 cm from the edge),
    # in it, and past the edge (15 cm away).
    length = np.array([a[2][1] for a in drawn])
    assert (length < 0.08).sum() >= 20 and ((length > 0.11) & (length < 0.17)).sum() >= 20
    assert (length > 0.21).sum() >= 20
    push = next(a for a in drawn if a[2][1] > 0.22)
    assert skills.execute(skills.Controller(world), *push).success
    world.settle(1.0)
    assert world.object_position(0)[2] < 0.0  # off the table
    cfg = EpisodeConfig("edge", 3, 0, assets.TRAIN_SHAPES)  # the episode's own scene is not used here
    assert list(episode_actions(rng, world, cfg)) == []  # nothing left on the table to push


def test_random_actions_put_objects_into_a_container_unless_it_is_spared():
    from rdmemory.sim import scenarios

    cfg = EpisodeConfig("container", 5, 0, assets.TRAIN_SHAPES, container="bowl")
    world = World(sample_scene(np.random.default_rng(1), cfg, TRAIN_CAMERA))
    world.settle(0.3)
    names = [o.name for o in world.scene.objects]
    cavity = np.asarray(scenarios._into_container(world, names[1])[2])
    rng = np.random.default_rng(0)

    def into(spare):
        drawn = [scenarios.random_action(rng, world, names[1:], spare=spare) for _ in range(200)]
        return sum(a[0] == "pick_and_place" and np.allclose(a[2], scenarios._into_container(world, a[1])[2])
                   for a in drawn)

    assert np.linalg.norm(cavity - world.object_position(0)[:2]) < 0.05
    assert into(()) >= 10  # about INTO_CONTAINER_SHARE of the placements
    assert into((names[0],)) == 0


def test_near_actions_aim_across_where_a_relation_stops():
    from rdmemory.sim import scenarios
    from rdmemory.vocabulary import WORKSPACE

    cfg = EpisodeConfig("near", 5, 0, assets.TRAIN_SHAPES)
    scenes = [sample_scene(np.random.default_rng(s), cfg, TRAIN_CAMERA) for s in range(6)]
    assert all(sc.objects[0].is_container for sc in scenes)
    world = World(next(sc for sc in scenes if sc.shelf is not None))
    world.settle(0.3)
    container = world.scene.objects[0].name
    rng = np.random.default_rng(0)
    drawn = [scenarios.near_action(rng, world) for _ in range(400)]
    cavity = np.asarray(scenarios._into_container(world, world.scene.objects[1].name)[2])
    board = np.array([world.scene.shelf.x, world.scene.shelf.y])
    places = np.array([a[2] for a in drawn if a[0] == "pick_and_place" and a[1] != container])
    assert ((places[:, 0] >= WORKSPACE[0]) & (places[:, 0] <= WORKSPACE[1])).all()
    to_cavity = np.linalg.norm(places - cavity, axis=1)
    to_board = np.linalg.norm(places - board, axis=1)
    # Into the cavity, beside it and in between: the near misses the other scenarios lack.
    assert (to_cavity < 0.03).sum() >= 10 and ((to_cavity > 0.05) & (to_cavity < 0.12)).sum() >= 40
    assert (to_board < 0.18).sum() >= 30
    # The container is pushed and set down beside the small objects, which no other scenario does.
    covers = [a for a in drawn if a[0] == "pick_and_place" and a[1] == container]
    small = [world.object_position(i)[:2] for i in range(1, len(world.scene.objects))]
    assert len(covers) >= 20 and all(min(np.linalg.norm(np.asarray(a[2]) - p) for p in small) <= 0.15
                                     for a in covers)
    pushes = [a for a in drawn if a[0] == "push"]
    assert sum(a[1] == container for a in pushes) >= 30
    assert len({round(a[2][1], 3) for a in pushes}) > 40  # lengths spread about the band, not one per object


def test_contained_placements_aim_at_the_hidden_object_and_across_where_the_contact_stops():
    from rdmemory.sim import scenarios

    cfg = EpisodeConfig("contained", 5, 0, assets.TRAIN_SHAPES)
    world = World(sample_scene(np.random.default_rng(2), cfg, TRAIN_CAMERA))
    world.settle(0.3)
    assert world.scene.objects[0].shape == "pitcher"
    cavity = np.asarray(scenarios._into_container(world, world.scene.objects[1].name)[2])
    offsets = []
    for seed in range(60):  # not executed: every draw sees the pitcher where it stands
        actions = list(episode_actions(np.random.default_rng(seed), world, cfg))
        assert actions[0][0] == "pick_and_place" and len(actions) <= 5
        hidden = actions[0][1]
        placed = [a for a in actions[1:] if a[1] not in (world.scene.objects[0].name, hidden)]
        assert len(placed) == 1 and placed[0][0] == "pick_and_place"
        offsets.append(np.linalg.norm(np.asarray(placed[0][2]) - cavity))
    offsets = np.array(offsets)
    assert (offsets <= scenarios.CONTAINED_EXACT + 1e-9).sum() >= 20  # onto the hidden object
    assert ((offsets > 0.05) & (offsets <= scenarios.CONTAINED_OFFSET + 1e-9)).sum() >= 10  # beside, on the rim
