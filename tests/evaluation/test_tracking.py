import numpy as np
import pytest

from rdmemory.data.generate import simulate_episode
from rdmemory.evaluation.tracking import sample_from_tracking, track_episode, tracking_metrics
from rdmemory.training.dataset import sample_from_episode


@pytest.fixture(scope="module")
def tracked():
    ep = simulate_episode("test-distractors", seed=7, index=1)
    return ep, track_episode(ep)


def test_tracker_output_feeds_the_model_like_the_oracle(tracked):
    ep, tr = tracked
    oracle = sample_from_episode(ep)
    from_tracker = sample_from_tracking(ep, tr)
    assert from_tracker.points.shape == oracle.points.shape
    # Labels stay the simulator's; the tracker decides what is observed and with which points.
    np.testing.assert_array_equal(from_tracker.relations, oracle.relations)
    agree = (from_tracker.observed == oracle.observed).mean()
    assert agree > 0.8, (from_tracker.observed, oracle.observed)
    assert not from_tracker.points[~from_tracker.observed].any()


def test_metrics_are_in_range_and_time_is_measured(tracked):
    m = tracking_metrics([tracked])
    assert 0.0 <= m["idf1"] <= 1.0 and 0.0 <= m["segment_iou"] <= 1.0
    assert m["gt_detections"] > 0 and m["ms_per_frame_median"] > 0
    assert len(tracked[1].frames) == tracked[0].n_frames
