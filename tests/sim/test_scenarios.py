"""The scripted policies: a planning set-up is the data episode without its revealing last action."""

import numpy as np
import pytest

from rdmemory.sim import assets
from rdmemory.sim.camera import TRAIN_CAMERA
from rdmemory.sim.scenarios import EpisodeConfig, episode_actions, sample_scene
from rdmemory.sim.world import World


@pytest.mark.parametrize("scenario", ["container", "behind", "carry"])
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
