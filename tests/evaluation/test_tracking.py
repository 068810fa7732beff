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


def _tracked(track_ids: list[int | None], occluded: list[bool]):
    """One object (segment 1) over len(track_ids) frames: the tracker's ID for it, or None (not detected)."""
    from types import SimpleNamespace

    from rdmemory.evaluation.tracking import TrackedEpisode
    from rdmemory.perception.segmentation import Segment
    from rdmemory.perception.tracking import TrackedSegment

    frames, labels, assignment = [], [], []
    for tid, occ in zip(track_ids, occluded, strict=True):
        lab = np.zeros(10, np.int64)
        if not occ:
            lab[5:] = 1
        out = [] if tid is None else [TrackedSegment(tid, Segment(np.zeros((5, 3)), np.zeros((5, 3)), "object",
                                                                  np.arange(5, 10)))]
        frames.append(out)
        labels.append(lab)
        assignment.append({} if tid is None else {1: tid})
    occ = np.array([[False, o] for o in occluded])
    ep = SimpleNamespace(n_segments=2, is_env=np.array([True, False]), occluded=occ)
    return ep, TrackedEpisode(frames, labels, [0.01] * len(frames), assignment)


def test_reidentification_is_judged_at_the_first_detection_and_misses_are_counted_apart():
    # Seen as 2, hidden, back in view but not segmented, then detected as 2 again.
    m = tracking_metrics([_tracked([2, None, None, 2], [False, True, False, False])])
    assert (m["reid_events"], m["reid_accuracy"], m["reappear_missed"], m["reid_strict"]) == (1, 1.0, 1, 0.0)
    # Detected at once under a new ID: a failed re-identification and a false new ID.
    m = tracking_metrics([_tracked([2, None, 3], [False, True, False])])
    assert (m["reid_events"], m["reid_accuracy"], m["reappear_missed"], m["false_new_ids"]) == (1, 0.0, 0, 1)
