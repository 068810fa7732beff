"""The agent's memory of failed executions and what it sees outside (the loop itself runs in test_demo.py)."""

import numpy as np

from rdmemory.planning.agent import FailedPairs, seen_outside


def test_failed_pairs_are_excluded_after_their_limit_and_forgotten_when_the_scene_changes():
    f = FailedPairs()
    f.record("pick_and_dump", 4, "unreachable")
    assert f.excluded == {("pick_and_dump", 4)}
    f.record("pick_and_place", 5, "blocked")
    assert ("pick_and_place", 5) in f.excluded
    f.record("pick_and_place", 2, "grasp_missed")
    assert ("pick_and_place", 2) not in f.excluded  # one missed grasp is retried
    f.record("pick_and_place", 2, "grasp_missed")
    assert f.excluded == {("pick_and_dump", 4), ("pick_and_place", 5), ("pick_and_place", 2)}
    f.record("push", 3, "ok")  # the scene changed: everything may be tried again, but what is blocked
    assert f.excluded == {("pick_and_place", 5)} and not f.streak
    f.record("push", 5, "ok")  # ... until that object moves
    assert not f.excluded
    f.record("pick_and_place", 2, "grasp_missed")
    f.record("pick_and_place", 2, "misplaced")  # a misplaced object moved: not a failure without effect
    assert not f.excluded


def test_a_push_that_missed_twice_is_left_out():
    f = FailedPairs()
    f.record("push", 3, "missed")
    assert not f.excluded
    f.record("push", 3, "missed")
    assert f.excluded == {("push", 3)}


def _cloud(lo, hi, n=200, seed=0):
    return np.random.default_rng(seed).uniform(lo, hi, (n, 3))


def test_seen_outside_keeps_what_lies_over_another_footprint():
    bowl = _cloud((0.40, -0.08, 0.0), (0.56, 0.08, 0.06))
    in_bowl = _cloud((0.46, -0.02, 0.02), (0.50, 0.02, 0.05), seed=1)
    touching = _cloud((0.56, -0.02, 0.0), (0.60, 0.02, 0.04), seed=2)  # against the bowl's side
    far = _cloud((0.40, 0.20, 0.0), (0.44, 0.24, 0.04), seed=3)
    out = seen_outside({1: bowl, 2: in_bowl, 3: touching, 4: far, 5: np.zeros((0, 3))})
    # The bowl's centroid lies over the object in it too, but an object fits only in a larger one.
    assert out == {1, 3, 4}


def test_an_unfulfilled_step_is_left_out_until_another_step_changes_the_scene():
    f = FailedPairs()
    f.record("push", 3, "ok")
    f.record_unfulfilled("push", 3)
    assert f.excluded == {("push", 3)}
    f.record("pick_and_place", 2, "grasp_missed")  # no effect on the scene: still out
    assert ("push", 3) in f.excluded
    f.record("pick_and_place", 4, "blocked")
    f.record("pick_and_place", 2, "ok")  # the scene changed otherwise: the push may be tried again
    assert f.excluded == {("pick_and_place", 4)}
    f.record("push", 3, "ok")
    f.record_unfulfilled("push", 3)
    f.record("push", 3, "misplaced")  # the same pair again (the planner had it excluded; a caller may not)
    assert ("push", 3) in f.excluded
