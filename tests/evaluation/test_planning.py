import pytest

from rdmemory.evaluation.planning import EvalPlanningConfig, cells, markdown, summarise_trials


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


def test_success_rates_and_table():
    trials = [{"model": "doom", "cell": "objects=4", "reached": r} for r in (True, True, False)]
    trials += [{"model": "baseline", "cell": "objects=4", "reached": False}]
    table = summarise_trials(trials)
    assert table["doom"]["objects=4"] == {"reached": 2, "trials": 3, "skipped": 0, "success": 2 / 3}
    md = markdown(table)
    assert "| doom | 2/3 | - |" in md and "| baseline | 0/1 |" in md


def test_trials_without_a_goal_are_skipped_not_failed():
    table = summarise_trials([{"model": "doom", "cell": "objects=4", "reached": False, "error": "no goal"},
                              {"model": "doom", "cell": "objects=4", "reached": True}])
    assert table["doom"]["objects=4"] == {"reached": 1, "trials": 1, "skipped": 1, "success": 1.0}
