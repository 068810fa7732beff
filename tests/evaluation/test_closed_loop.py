"""The simulator-side closed loop's rules (the loop itself runs in test_demo.py)."""

import numpy as np
import pytest

from rdmemory.evaluation.closed_loop import RunConfig, pickable
from rdmemory.sim import assets


def test_only_what_the_training_data_picks_ispickable():
    rng = np.random.default_rng(0)
    assert not pickable(assets.make_occluder(rng, "tall_box_0"))  # only ever pushed in the data
    assert pickable(assets.make_container(rng, "bowl", "bowl_0"))  # picked by its tab
    assert pickable(assets.ObjectSpec("cube", "box", (0.02, 0.02, 0.02), (1, 0, 0, 1)))
    assert not pickable(assets.ObjectSpec("slab", "box", (0.06, 0.06, 0.02), (1, 0, 0, 1)))  # too wide


@pytest.mark.parametrize(("field", "value", "message"), [
    ("camera", "ceiling", "camera must be one of .*got 'ceiling'"),
    ("container", "mug", "container must be .*got 'mug'"),
    ("tracker", "magic", "tracker must be one of .*got 'magic'"),
    ("goal_confidence", 0.4, "goal_confidence must be in .*got 0.4"),
    ("max_push", 0.01, "max_push must be in .*got 0.01"),
    ("dump_x_min", 0.7, "dump_x_min must be in .*got 0.7"),
    ("horizon_limit", 1, "horizon_limit >= max_horizon, got 2, 1"),
])
def test_run_config_names_the_bad_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        RunConfig(**{field: value})


def test_the_run_config_builds_the_planner_it_asks_for():
    planner = RunConfig(horizon=3, horizon_limit=4, max_push=0.3, dump_x_min=0.5, seed=7).planner_config()
    assert (planner.max_horizon, planner.horizon_limit, planner.max_push, planner.dump_x_min,
            planner.cem.seed) == (3, 4, 0.3, 0.5, 7)
    assert planner.table_xy == pytest.approx((-0.15, 0.85, -0.45, 0.45))  # the table top's edges, for the check
    assert RunConfig(table_edge=False).planner_config().table_xy is None


def test_a_run_writes_its_rerun_recording(tmp_path, tiny_checkpoint):
    pytest.importorskip("rerun")
    from rdmemory.evaluation.closed_loop import run_episode
    from rdmemory.planning.rerun_view import recorded_entities

    rrd = tmp_path / "run.rrd"
    summary, _ = run_episode(RunConfig(scenario="shelf", model=tiny_checkpoint, objects=4, distractors=0, max_steps=1,
                                       horizon=1, out=str(tmp_path / "run"), rerun=str(rrd)))
    found = recorded_entities(rrd)
    assert "Points3D" in found["/world/seen/table"]
    assert any(e.startswith("/world/remembered/obj_") for e in found)  # the object pushed under the shelf
    assert "TextLog" in found["/log"] and "Pinhole" in found["/world/camera"]


def test_a_plan_on_a_track_the_tracker_handed_to_the_table_stops_the_run(tmp_path, tiny_checkpoint, monkeypatch):
    from rdmemory.evaluation import closed_loop
    from rdmemory.evaluation.closed_loop import run_episode

    # The geometric tracker can merge a pushed object's points into the table's: its track then maps to segment 0.
    monkeypatch.setattr(closed_loop.SimObserver, "segment_of", lambda self, track_id: 0)
    summary, _ = run_episode(RunConfig(scenario="shelf", model=tiny_checkpoint, objects=4, distractors=0, max_steps=2,
                                       horizon=1, tracker="oracle", out=str(tmp_path / "run")))
    assert summary["steps"] == 0 and not summary["reached"]
    assert summary["log"][-1].endswith("which no longer maps to a movable object: stop")
    assert summary["literals_held"] == [False] * len(summary["literals_held"]) and summary["literals_held"]
    centres = summary["final_centres"]  # every segment's true box centre at the end, the table's at the origin's height
    assert {"table", "shelf"} <= set(centres) and all(len(c) == 3 for c in centres.values())
    assert abs(centres["table"][2] + 0.02) < 1e-3 and centres["table"][0] == pytest.approx(0.35, abs=1e-3)


def test_the_goal_is_judged_on_the_segments_it_named_when_posed(tmp_path, tiny_checkpoint, monkeypatch):
    from rdmemory.evaluation import closed_loop
    from rdmemory.evaluation.closed_loop import run_episode

    # Once planning starts, the tracker hands every segment to a track nobody planned with (as when a box pushed
    # off the table took the table's track): the goal still asks about the objects it named.
    scrambled, plan, match = [False], closed_loop.Agent.plan, closed_loop.match_to_truth

    def planning(self, *args, **kwargs):
        scrambled[0] = True
        return plan(self, *args, **kwargs)

    monkeypatch.setattr(closed_loop.Agent, "plan", planning)
    monkeypatch.setattr(closed_loop, "match_to_truth",
                        lambda *a: {s: t + 100 for s, t in match(*a).items()} if scrambled[0] else match(*a))
    # inside(o, table) never holds (the table is no container) and !inside(o, table) always does.
    summary, _ = run_episode(RunConfig(scenario="shelf", model=tiny_checkpoint, objects=4, distractors=0, max_steps=2,
                                       horizon=1, tracker="oracle", goal="inside(obj_0, table) & !inside(obj_1, table)",
                                       out=str(tmp_path / "run")))
    assert summary["steps"] == 1 and summary["log"][-1].endswith("no longer maps to a movable object: stop")
    assert summary["literals_held"] == [False, True]
