"""The nine pairwise relations, computed from world axis-aligned boxes and MuJoCo contacts.

``relations(boxes, contact, is_env)[i, j, k]`` is relation ``RELATIONS[k]`` of the ordered pair
(segment i, segment j), read "i is <relation> j", e.g. ``left(i, j)``: i is left of j.
The exact rules, thresholds and axes are written down in ``docs/relations.md``; the short form:

World (= robot base) frame, x forward, y left, z up, as seen by the robot.
- left / right: +y / -y;  behind / front: +x / -x (behind = farther from the robot);
  above / below: +z / -z.  A relation along axis a in direction s holds when
  (1) i's centre is past j's face:     s * (c_i[a] - face_j) >= 0, face_j = j's max (s=+1) / min;
  (2) i does not reach j's centre:     s * (near_i[a] - c_j[a]) >= 0, near_i = i's min (s=+1) / max;
  (3) i's centre is inside the wedge of half-angle THETA grown from j's face: for each other axis
      b, the gap of c_i[b] outside j's extent [min_j[b], max_j[b]] is at most
      tan(THETA) * s * (c_i[a] - face_j)   (the Paxton et al. 2021 wedge test).
- The tall box (an occluder) is thin and stands turned towards the camera: its world-aligned box reaches far
  past its faces, and an object set down just behind it lay within that box, related to it by nothing. For it
  the horizontal directional relations measure its oriented footprint's faces instead: as j, its face at i's
  lateral position (condition 1); as i, its face towards j at j's lateral position (condition 2)
  (``footprint_face``). The wedge (condition 3) keeps its box.
- contact: MuJoCo reports a contact between a geom of i and a geom of j (symmetric).
- boundary(i, j): above(i, j), j's box larger than BOUNDARY_MIN_SUPPORT in x and y, and i's
  centre within BOUNDARY_DISTANCE (in xy) of the nearest edge of j's box.
- inside(i, j): j is a container (bowl, pitcher); i's box lies within j's box in x and y (with
  INSIDE_XY_TOLERANCE), i's bottom is not below j's bottom (INSIDE_BOTTOM_TOLERANCE), and i sticks
  out of j's top by at most INSIDE_TOP_TOLERANCE (3 cm, as in the paper).
Nothing relates a segment to itself.
"""

from __future__ import annotations

import numpy as np

from rdmemory.vocabulary import RELATIONS

THETA = np.pi / 4  # wedge half-angle of the directional relations
BOUNDARY_MIN_SUPPORT = 0.2  # m, in x and y
BOUNDARY_DISTANCE = 0.10  # m from i's centre to the nearest edge of j (xy)
INSIDE_TOP_TOLERANCE = 0.03  # m i may stick out of j's top
INSIDE_BOTTOM_TOLERANCE = 0.005  # m i's bottom may sit below j's bottom (contact penetration)
INSIDE_XY_TOLERANCE = 0.005  # m
# (relation index, axis, sign): left = +y, right = -y, front = -x, behind = +x, above / below.
_DIRECTIONAL = ((0, 1, +1), (1, 1, -1), (2, 0, -1), (3, 0, +1), (4, 2, +1), (5, 2, -1))
# name -> (axis, sign) of each directional relation, for :func:`directional`.
DIRECTIONAL_AXES = {RELATIONS[k]: (axis, sign) for k, axis, sign in _DIRECTIONAL}



def footprint_face(corners: np.ndarray, lateral: np.ndarray, axis: int, sign: int) -> np.ndarray:
    """The face of a convex footprint (K, 2) corners (x, y) along horizontal ``axis`` (0 or 1) in direction
    ``sign``, at each ``lateral`` coordinate (N,) of the other horizontal axis (clamped into the footprint's
    extent): max (sign +1) or min of the footprint's crossing with that line. (N,)"""
    b = 1 - axis
    lo, hi = corners[:, b].min(), corners[:, b].max()
    eps = 1e-9 * max(1.0, hi - lo)
    at = np.clip(lateral, lo + eps, hi - eps)[:, None]  # (N, 1)
    p, q = corners, np.roll(corners, -1, axis=0)  # the footprint's edges p -> q, (K, 2) each
    span = q[:, b] - p[:, b]  # (K,)
    # An edge parallel to the line (span 0) gives t = +-inf and, times its zero extent, NaN: masked out by ``ok``.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (at - p[None, :, b]) / span[None, :]  # (N, K) where each edge crosses the line
        cross = p[None, :, axis] + t * (q[None, :, axis] - p[None, :, axis])
    ok = (t >= 0) & (t <= 1) & (span[None, :] != 0)
    fill = -np.inf if sign > 0 else np.inf
    cross = np.where(ok, cross, fill)
    return cross.max(1) if sign > 0 else cross.min(1)


def directional(boxes: np.ndarray, axis: int, sign: int, footprints: dict[int, np.ndarray] | None = None
                ) -> np.ndarray:
    """(N, N) bool of the wedge test along ``axis`` in direction ``sign`` (see module doc). ``footprints``:
    segment -> (K, 2) corners of its oriented footprint, whose faces along a horizontal axis replace its box's
    (the tall box)."""
    lo, hi = boxes[:, 0], boxes[:, 1]  # (N, 3)
    c = (lo + hi) / 2
    face_j = hi[:, axis] if sign > 0 else lo[:, axis]  # (N,)
    near_i = lo[:, axis] if sign > 0 else hi[:, axis]
    n = len(boxes)
    face = np.broadcast_to(face_j[None, :], (n, n)).copy()  # (N_i, N_j)
    near = np.broadcast_to(near_i[:, None], (n, n)).copy()
    if footprints and axis < 2:
        for k, corners in footprints.items():
            corners = np.asarray(corners, float)
            face[:, k] = footprint_face(corners, c[:, 1 - axis], axis, sign)  # as j, at each i's lateral position
            near[k, :] = footprint_face(corners, c[:, 1 - axis], axis, -sign)  # as i, at each j's
    past = sign * (c[:, None, axis] - face)  # (N_i, N_j)
    reach = sign * (near - c[None, :, axis])
    ok = (past >= 0) & (reach >= 0)
    limit = np.tan(THETA) * np.maximum(past, 0.0)
    for b in range(3):
        if b == axis:
            continue
        gap = np.maximum(lo[None, :, b] - c[:, None, b], c[:, None, b] - hi[None, :, b])
        ok &= np.maximum(gap, 0.0) <= limit
    return ok


def relations(boxes: np.ndarray, contact: np.ndarray, is_env: np.ndarray, is_container: np.ndarray,
              footprints: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """All nine relations for every ordered pair.

    Args:
        boxes: (N, 2, 3) world axis-aligned boxes, [min, max]; the shelf's is its board's
            (``World.label_boxes``).
        contact: (N, N) bool, symmetric contact matrix.
        is_env: (N,) bool, True for environment segments (table, shelf).
        is_container: (N,) bool, True for the segments something can be inside (bowl, pitcher).
        footprints: segment -> (K, 2) corners (x, y) of an oriented footprint whose faces the horizontal
            directional relations measure instead of its box's (``World.label_footprints``: the tall box).
    Returns:
        (N, N, 9) bool, ``out[i, j, k]`` = RELATIONS[k](i, j); the diagonal is False.
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    n = boxes.shape[0]
    if boxes.shape != (n, 2, 3):
        raise ValueError(f"boxes must be (N, 2, 3), got {boxes.shape}")
    if not np.all(np.isfinite(boxes)):
        raise ValueError("boxes contain NaN or infinite values")
    out = np.zeros((n, n, len(RELATIONS)), dtype=bool)
    for k, axis, sign in _DIRECTIONAL:
        out[:, :, k] = directional(boxes, axis, sign, footprints)
    out[:, :, 6] = np.asarray(contact, dtype=bool) | np.asarray(contact, dtype=bool).T
    lo, hi = boxes[:, 0], boxes[:, 1]
    c = (lo + hi) / 2
    size = hi - lo
    large = (size[:, 0] > BOUNDARY_MIN_SUPPORT) & (size[:, 1] > BOUNDARY_MIN_SUPPORT)  # (N,) as j
    edge_x = np.minimum(c[:, None, 0] - lo[None, :, 0], hi[None, :, 0] - c[:, None, 0])
    edge_y = np.minimum(c[:, None, 1] - lo[None, :, 1], hi[None, :, 1] - c[:, None, 1])
    edge = np.minimum(edge_x, edge_y)  # (N_i, N_j) distance to the nearest edge, xy
    out[:, :, 7] = out[:, :, 4] & large[None, :] & (edge < BOUNDARY_DISTANCE)
    t = INSIDE_XY_TOLERANCE
    within_xy = np.ones((n, n), dtype=bool)
    for b in (0, 1):
        within_xy &= (lo[:, None, b] >= lo[None, :, b] - t) & (hi[:, None, b] <= hi[None, :, b] + t)
    bottom_ok = lo[:, None, 2] >= lo[None, :, 2] - INSIDE_BOTTOM_TOLERANCE
    top_ok = hi[:, None, 2] <= hi[None, :, 2] + INSIDE_TOP_TOLERANCE
    container_ok = np.asarray(is_container, dtype=bool)[None, :] & ~np.asarray(is_env, dtype=bool)[None, :]
    out[:, :, 8] = within_xy & bottom_ok & top_ok & container_ok
    out[np.arange(n), np.arange(n)] = False
    return out
