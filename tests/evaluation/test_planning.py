from dataclasses import replace

import pytest

from rdmemory.evaluation.planning import EvalPlanningConfig, cells, markdown, step_budget, summarise_trials


def test_cells_follow_the_paper():
    names = [c[0] for c in cells()]
    assert names == ["objects=4", "objects=5", "objects=6", "objects=7", "distractors=1", "distractors=2",
                     "distractors=3"]


def test_a_split_runs_its_panel_with_the_seeds_of_the_full_run():
    full = {c[0]: c for c in cells()}
    objects, distractors = cells("test-objects"), cells("test-distractors")
    assert [c[0] for c in objects] == ["objects=4", "objects=5", "objects=6", "objects=7"]
    assert [c[0] for c in distractors] == ["distractors=1", "distractors=2", "distractors=3"]
    assert all(full[c[0]] == c for c in objects + distractors)
    with pytest.raises(ValueError, match="split"):
        EvalPlanningConfig(split="test-shelf")


def test_reveal_boundary_gets_steps_per_object():
    cfg = EvalPlanningConfig(classes=("reveal-boundary", "dump"))
    assert step_budget(cfg, "reveal-boundary", 5) == 11
    assert step_budget(replace(cfg, boundary_steps=1), "reveal-boundary", 5) == 6
    assert step_budget(cfg, "dump", 5) == cfg.run.max_steps
    with pytest.raises(ValueError, match="boundary_steps must be >= 1, got 0"):
        EvalPlanningConfig(boundary_steps=0)


def test_success_rates_and_table():
    trials = [{"model": "doom", "cell": "objects=4", "reached": r, "literals_held": [r, True]}
              for r in (True, True, False)]
    trials += [{"model": "baseline", "cell": "objects=4", "reached": False}]
    table = summarise_trials(trials)
    assert table["doom"]["objects=4"] == {"reached": 2, "trials": 3, "skipped": 0, "success": 2 / 3,
                                          "literals_held": 5, "literals": 6}
    md = markdown(table)
    assert "| doom | 2/3 | - |" in md and md.splitlines()[2].endswith("| 5/6 |")
    assert "| baseline | 0/1 |" in md and md.splitlines()[3].endswith("| - |")


def test_trials_without_a_goal_are_skipped_not_failed():
    table = summarise_trials([{"model": "doom", "cell": "objects=4", "reached": False, "error": "no goal"},
                              {"model": "doom", "cell": "objects=4", "reached": True}])
    assert table["doom"]["objects=4"] == {"reached": 1, "trials": 1, "skipped": 1, "success": 1.0,
                                          "literals_held": 0, "literals": 0}


def _after_setup(kind, scenario, seed, distractors=0):
    import numpy as np

    from rdmemory.evaluation.planning import class_setup
    from rdmemory.sim import assets
    from rdmemory.sim.camera import NOVEL_CAMERA, RGBDCamera
    from rdmemory.sim.observation import observe
    from rdmemory.sim.scenarios import EpisodeConfig, sample_scene
    from rdmemory.sim.skills import Controller, execute
    from rdmemory.sim.world import World

    rng = np.random.default_rng(seed)
    world = World(sample_scene(rng, EpisodeConfig(scenario, 5, distractors, assets.TEST_SHAPES,
                                                  container="pitcher" if scenario == "container" else ""),
                               NOVEL_CAMERA))
    world.settle(0.3)
    ctrl, acted = Controller(world), []
    for skill, name, params in class_setup(kind, distractors)(rng, world):
        execute(ctrl, skill, name, params)
        world.settle(0.2)
        acted.append((skill, name))
    cam = RGBDCamera(world.model, world.scene.camera)
    try:
        return world, observe(world, cam, rng), acted
    finally:
        cam.close()


def test_goal_classes_pose_their_kind_of_goal():
    from rdmemory.evaluation.goal_choice import NoGoal, SetupFailed, class_goal
    from rdmemory.planning.goals import parse_goal

    world, kf, acted = _after_setup("dump", "container", seed=3, distractors=1)
    tracked = set(range(world.n_segments))
    assert acted[0][0] == "pick_and_place" and acted[1] == ("pick_and_place", "pitcher_0")
    assert len(acted) == 3 and acted[2][1] not in ("pitcher_0", acted[0][1])  # the distractor spares both
    names = {n: s for s, n in enumerate(world.segment_names)}
    try:
        goal = class_goal("dump", world, kf, tracked)
    except SetupFailed:
        goal = None  # the object stayed in view or fell out: such a set-up is skipped
    if goal is not None:
        assert goal.startswith("contact(") and "& !inside(" in goal and "pitcher_0" in goal
        parse_goal(goal, names, set(range(world.scene.n_env, world.n_segments)))
    inside = class_goal("inside", world, kf, tracked)
    assert inside.startswith("inside(") and inside.endswith(", pitcher_0)")
    with pytest.raises(ValueError, match="unknown goal class"):
        class_goal("juggle", world, kf, tracked)
    try:
        both = class_goal("conjunction", world, kf, tracked)
        assert " & !" in both
    except NoGoal:
        pass  # nothing hidden in view here: a conjunction about a hidden object needs one


def test_reveal_boundary_asks_for_every_object_but_the_occluder():
    from rdmemory.evaluation.goal_choice import class_goal
    from rdmemory.planning.goals import parse_goal

    world, kf, acted = _after_setup("reveal-boundary", "behind", seed=4, distractors=0)
    assert acted[0] == ("push", "tall_box_0")
    names = {n: s for s, n in enumerate(world.segment_names)}
    goal = parse_goal(class_goal("reveal-boundary", world, kf, set(range(world.n_segments))), names)
    movable = [n for s, n in enumerate(world.segment_names) if not world.is_env[s]]
    assert {world.segment_names[lit.a] for lit in goal.literals} == set(movable) - {"tall_box_0"}
    assert all(lit.relation == "boundary" and lit.b == names["table"] and lit.value for lit in goal.literals)


def test_unknown_classes_are_named():
    with pytest.raises(ValueError, match="classes: unknown"):
        EvalPlanningConfig(classes=("juggling",))


def test_a_bad_checkpoint_is_refused_before_any_trial(tmp_path):
    with pytest.raises(ValueError, match="checkpoints: 'doom=.*nope': .*nope: no such directory"):
        EvalPlanningConfig(checkpoints=(f"doom={tmp_path / 'nope'}",), out=str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()
