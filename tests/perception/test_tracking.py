"""Segmentation and tracking on synthetic clouds (fast) and on a rendered scene (robot self-filter)."""

import numpy as np
import pytest

from rdmemory.perception.segmentation import GeometricSegmenter
from rdmemory.perception.tracking import FIRST_OBJECT_ID, TABLE_ID, FrameAction, GeometricTracker
from rdmemory.sim.robot import HOME_Q

Q = np.concatenate([HOME_Q, [0.04, 0.04]])
GREY, RED, BLUE = (150, 150, 150), (220, 30, 30), (30, 40, 220)


def table(rng, n=1500):
    pts = np.c_[rng.uniform(0.0, 0.8, n), rng.uniform(-0.4, 0.4, n), np.zeros(n)]
    return pts, np.tile(GREY, (n, 1))


def box(rng, centre, color, half=0.025, n=250):
    """Points on the visible faces (top and sides) of a box standing on the table."""
    u = rng.uniform(-1, 1, (n, 3))
    face = rng.integers(0, 3, n)
    u[face == 0, 2] = 1.0  # top
    u[face == 1, 0] = -1.0  # the camera-facing side
    u[face == 2, 1] = np.sign(u[face == 2, 1])
    h = np.broadcast_to(np.asarray(half, float), (3,))  # a cube's half size or (3,) half extents
    pts = np.asarray(centre) + h * u + [0, 0, h[2]]
    return pts, np.tile(color, (n, 1))


def frame(rng, objects):
    parts = [table(rng)] + [box(rng, c, col) for c, col in objects]
    return np.vstack([p for p, _ in parts]), np.vstack([c for _, c in parts]).astype(np.uint8)


def ids(out):
    return sorted(ts.track_id for ts in out if not ts.segment.is_env)


def test_two_identical_objects_keep_distinct_ids():
    rng = np.random.default_rng(0)
    tr = GeometricTracker()
    a, b = [0.4, -0.1, 0], [0.4, 0.1, 0]
    out = tr.update(*frame(rng, [(a, RED), (b, RED)]), Q)
    first = {ts.track_id: ts.segment.centroid[1] for ts in out if not ts.segment.is_env}
    assert len(first) == 2
    left_id = min(first, key=first.get)  # the one at y = -0.1
    # Push the left one 6 cm towards the other; both keep their IDs.
    push = FrameAction(0, left_id, np.array([np.pi / 2, 0.06, np.nan]))
    out = tr.update(*frame(rng, [([0.4, -0.04, 0], RED), (b, RED)]), Q, push)
    now = {ts.track_id: ts.segment.centroid[1] for ts in out if not ts.segment.is_env}
    assert set(now) == set(first) and now[left_id] < now[max(first, key=first.get)]


def test_hidden_object_keeps_its_id_over_three_actions():
    rng = np.random.default_rng(1)
    tr = GeometricTracker()
    out = tr.update(*frame(rng, [([0.55, 0.0, 0], RED), ([0.3, 0.2, 0], BLUE)]), Q)
    red = next(ts.track_id for ts in out if ts.segment.colors[0, 0] > 200)
    blue = next(ts.track_id for ts in out if ts.segment.colors[0, 2] > 200)
    # Red is pushed under the shelf and stays hidden while blue is pushed around three times.
    tr.update(*frame(rng, [([0.3, 0.15, 0], BLUE)]), Q, FrameAction(0, red, np.array([0.0, 0.1, np.nan])))
    for k in range(2):
        tr.update(*frame(rng, [([0.3 - 0.05 * (k + 1), 0.15, 0], BLUE)]), Q,
                  FrameAction(0, blue, np.array([np.pi, 0.05, np.nan])))
    assert red in tr.hidden_tracks()
    # Pulled out again, 15 cm from where it was last seen.
    out = tr.update(*frame(rng, [([0.5, -0.1, 0], RED), ([0.2, 0.15, 0], BLUE)]), Q,
                    FrameAction(0, red, np.array([np.pi, 0.1, np.nan])))
    back = {ts.track_id for ts in out if not ts.segment.is_env and ts.segment.colors[0, 0] > 200}
    assert back == {red} and ids(out) == sorted([red, blue])


def test_knocked_over_box_keeps_its_id():
    # The arm, placing red, knocks the tall box over: it lands 0.2 m away, lying down (other extents
    # seen), its top now lit (brighter). Past the visible gate and the strict appearance re-id; a visible
    # object does not vanish, so it is the same box.
    rng = np.random.default_rng(3)
    tr = GeometricTracker()
    purple, lit = (120, 60, 170), (150, 85, 200)
    standing = box(rng, [0.55, 0.0, 0], purple, half=np.array([0.022, 0.07, 0.08]), n=900)
    red = box(rng, [0.4, -0.2, 0], RED)
    out = tr.update(*_stack([table(rng), standing, red]), Q)
    tall = max((ts for ts in out if not ts.segment.is_env), key=lambda ts: len(ts.segment.points)).track_id
    red_id = next(i for i in ids(out) if i != tall)
    lying = box(rng, [0.6, 0.19, 0], lit, half=np.array([0.08, 0.07, 0.015]), n=900)
    placed = box(rng, [0.45, 0.05, 0], RED)
    out = tr.update(*_stack([table(rng), lying, placed]), Q, FrameAction(1, red_id, np.array([0.45, 0.05])))
    assert ids(out) == sorted([tall, red_id])


def _stack(parts):
    return np.vstack([p for p, _ in parts]), np.vstack([c for _, c in parts]).astype(np.uint8)


def test_revealed_object_gets_a_new_id():
    rng = np.random.default_rng(2)
    tr = GeometricTracker()
    out = tr.update(*frame(rng, [([0.5, 0.0, 0], RED)]), Q)
    red = ids(out)[0]
    out = tr.update(*frame(rng, [([0.5, 0.0, 0], RED), ([0.65, 0.0, 0], BLUE)]), Q)
    assert len(ids(out)) == 2 and red in ids(out)
    assert max(ids(out)) > red and min(ids(out)) >= FIRST_OBJECT_ID


def test_a_novel_object_unlike_every_hidden_one_gets_a_new_id():
    rng = np.random.default_rng(3)
    yellow, green = (220, 200, 30), (40, 200, 40)
    tr = GeometricTracker()
    out = tr.update(*frame(rng, [([0.5, 0.0, 0], RED), ([0.4, -0.2, 0], BLUE), ([0.35, 0.2, 0], yellow)]), Q)
    before = {tuple(ts.segment.colors[0]): ts.track_id for ts in out if not ts.segment.is_env}
    tr.update(*frame(rng, [([0.5, 0.0, 0], RED)]), Q)  # blue and yellow now hidden
    # Blue comes back far from where it was (re-identified by its looks); green is new.
    out = tr.update(*frame(rng, [([0.5, 0.0, 0], RED), ([0.7, 0.25, 0], BLUE), ([0.3, -0.3, 0], green)]), Q)
    now = {tuple(ts.segment.colors[0]): ts.track_id for ts in out if not ts.segment.is_env}
    assert now[BLUE] == before[BLUE]
    # Until 2026-12-15 the appearance-only pass paired green with the free yellow track at an infinite cost.
    assert now[green] not in before.values() and before[yellow] in tr.hidden_tracks()


def test_a_hidden_object_does_not_come_back_much_larger():
    rng = np.random.default_rng(8)
    tr = GeometricTracker()
    out = tr.update(*frame(rng, [([0.5, 0.0, 0], RED)]), Q)
    small = ids(out)[0]
    tr.update(*frame(rng, []), Q)  # hidden
    big_pts, big_cols = box(rng, [0.45, 0.25, 0], RED, half=(0.02, 0.1, 0.11), n=600)
    table_pts, table_cols = table(rng)
    out = tr.update(np.vstack([table_pts, big_pts]), np.vstack([table_cols, big_cols]).astype(np.uint8), Q)
    assert ids(out) != [small] and small in tr.hidden_tracks()


def test_hungarian_leaves_out_infinite_pairs_whatever_the_bound():
    from rdmemory.perception.tracking import _hungarian

    cost = np.array([[0.5, np.inf], [np.inf, np.inf]])
    assert _hungarian(cost, np.inf) == {0: 0}
    assert _hungarian(cost, 0.4) == {}


def test_empty_and_table_only_frames_give_no_objects():
    rng = np.random.default_rng(3)
    tr = GeometricTracker()
    assert tr.update(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), Q) == []
    out = tr.update(*table(rng), Q)
    assert [ts.track_id for ts in out] == [TABLE_ID]


@pytest.mark.parametrize("points, colors, msg", [
    (np.full((5, 3), np.nan), np.zeros((5, 3)), "NaN"),
    (np.zeros((5, 2)), np.zeros((5, 2)), "shape"),
    (np.zeros((5, 3)), np.zeros((4, 3)), "colors"),
])
def test_malformed_points_give_a_clear_error(points, colors, msg):
    with pytest.raises(ValueError, match=msg):
        GeometricTracker().update(points, colors, Q)


def test_action_on_an_unknown_track_is_named():
    with pytest.raises(KeyError, match="track 9"):
        GeometricTracker().update(np.zeros((0, 3)), np.zeros((0, 3)), Q, FrameAction(0, 9, np.zeros(3)))


def test_segmenter_splits_touching_objects_by_colour():
    rng = np.random.default_rng(4)
    segs = GeometricSegmenter().segment(*frame(rng, [([0.4, 0.0, 0], RED), ([0.4, 0.05, 0], BLUE)]), Q)
    objects = [s for s in segs if s.kind == "object"]
    assert len(objects) == 2 and {s.kind for s in segs} == {"table", "object"}


def test_object_fallen_off_the_table_is_still_an_object():
    rng = np.random.default_rng(5)
    pts, cols = frame(rng, [([0.4, 0.0, 0], RED)])
    floor_pts, floor_cols = box(rng, [1.1, 0.2, -0.75], BLUE)
    segs = GeometricSegmenter().segment(np.vstack([pts, floor_pts]), np.vstack([cols, floor_cols]).astype(np.uint8), Q)
    assert sorted(round(float(s.centroid[2]), 1) for s in segs if s.kind == "object") == [-0.7, 0.0]


def test_a_box_fallen_on_the_floor_face_up_is_an_object_and_the_table_stays_the_table():
    rng = np.random.default_rng(6)
    pts, cols = frame(rng, [([0.4, 0.0, 0], RED)])
    # A lying tall box: its top face alone is a horizontal plane of more than min_plane_points, 0.75 m down.
    floor_pts, floor_cols = box(rng, [0.5, 0.6, -0.75], BLUE, half=(0.12, 0.05, 0.03), n=900)
    segs = GeometricSegmenter().segment(np.vstack([pts, floor_pts]), np.vstack([cols, floor_cols]).astype(np.uint8), Q)
    (tab,) = [s for s in segs if s.kind == "table"]
    assert abs(float(np.median(tab.points[:, 2]))) < 0.01 and not any(s.kind == "shelf" for s in segs)
    assert sorted(round(float(s.centroid[2]), 1) for s in segs if s.kind == "object") == [-0.7, 0.0]


def test_a_small_piece_beside_its_object_joins_it_but_a_small_object_of_another_colour_stays():
    from rdmemory.perception.segmentation import SegmenterConfig

    rng = np.random.default_rng(6)
    half = (0.006, 0.006, 0.02)
    red_piece = box(rng, [0.4, -0.057, 0], RED, half=half, n=40)  # 2.5 cm gap: the radius graph splits it off
    blue_cube = box(rng, [0.4, 0.057, 0], BLUE, half=half, n=40)
    pts, cols = frame(rng, [([0.4, 0.0, 0], RED)])
    cloud = np.vstack([pts, red_piece[0], blue_cube[0]]), np.vstack([cols, red_piece[1], blue_cube[1]]).astype(np.uint8)

    def objects(cfg):
        segs = GeometricSegmenter(cfg).segment(*cloud, Q)
        return sorted((int(s.colors[0, 2] > 200), len(s.points)) for s in segs if s.kind == "object")

    alone = objects(SegmenterConfig(fragment_points=0))  # nothing absorbed: the red piece is an object
    assert [c for c, _ in alone] == [0, 0, 1]
    (_, n_a), (_, n_b), blue = alone
    assert objects(SegmenterConfig()) == [(0, n_a + n_b), blue]


def test_two_small_halves_of_one_object_become_one():
    rng = np.random.default_rng(7)
    half = (0.006, 0.006, 0.02)
    a, b = box(rng, [0.4, 0.0, 0], RED, half=half, n=40), box(rng, [0.4, 0.035, 0], RED, half=half, n=40)
    pts, cols = frame(rng, [])
    cloud = np.vstack([pts, a[0], b[0]]), np.vstack([cols, a[1], b[1]]).astype(np.uint8)
    objects = [s for s in GeometricSegmenter().segment(*cloud, Q) if s.kind == "object"]
    assert len(objects) == 1 and len(objects[0].points) > 60
