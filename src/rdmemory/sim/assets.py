"""Object catalogue: movable shapes, containers and an occluder, with a train/test split of shapes.

Every object is described by an :class:`ObjectSpec` (pure data, JSON-serialisable) so a scene can
be rebuilt exactly from what the dataset stores. Shapes are split into a train set and a disjoint
test set (shapes the model never trains on). Meshes come from the ``pybullet_data`` wheel
(``bunny``, ``duck``, ``lego``, ``random_urdfs/NNN``); MuJoCo collides a moving mesh as its convex
hull, which is right for solids. Containers are compound geoms (a base and walls) so they can hold
things; each has a grip tab on one side for the side grasp of ``pick_and_dump``.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from rdmemory.sim.robot import _pybullet_data_dir

PRIMITIVES = ("box", "cylinder", "sphere", "capsule", "ellipsoid")
CONTAINERS = ("bowl", "pitcher")
OCCLUDERS = ("tall_box",)

# pybullet_data's random_urdfs that are neither flat nor needle-like (every span within 0.6-1.5x
# the largest horizontal one): flat ones hide behind anything and cannot be grasped.
_TRAIN_RANDOM = (4, 8, 10, 12, 13, 17, 18, 19, 28, 29, 30, 31, 35, 40, 41, 42, 43, 44, 46, 49)
_TEST_RANDOM = (500, 501, 503, 508, 509, 516, 519, 520, 527, 529, 530, 534, 540, 542, 543, 545)
TRAIN_SHAPES: tuple[str, ...] = (
    "box",
    "cylinder",
    "sphere",
    "mesh:bunny.obj",
    "mesh:lego/lego.obj",
    *(f"mesh:random_urdfs/{i:03d}/{i:03d}.obj" for i in _TRAIN_RANDOM),
)
TEST_SHAPES: tuple[str, ...] = (
    "capsule",
    "ellipsoid",
    "mesh:duck.obj",
    *(f"mesh:random_urdfs/{i:03d}/{i:03d}.obj" for i in _TEST_RANDOM),
)
# Every mesh a scene may name: a scene read from a file names one of these or is refused, so that no path in a
# data file reaches the filesystem.
MESHES = frozenset(s.removeprefix("mesh:") for s in TRAIN_SHAPES + TEST_SHAPES if s.startswith("mesh:"))

PALETTE = (
    (0.85, 0.15, 0.15),
    (0.15, 0.55, 0.85),
    (0.95, 0.75, 0.10),
    (0.20, 0.70, 0.30),
    (0.60, 0.30, 0.75),
    (0.95, 0.50, 0.15),
    (0.10, 0.75, 0.75),
    (0.90, 0.40, 0.65),
    (0.55, 0.40, 0.25),
)


@dataclass(frozen=True)
class ObjectSpec:
    """One movable object. ``half_extents`` is its local axis-aligned half size (x, y, z)."""

    name: str
    shape: str
    half_extents: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    mass: float = 0.15
    mesh: str | None = None  # path inside pybullet_data, for shape "mesh"
    mesh_scale: float = 1.0

    def __post_init__(self) -> None:
        kinds = PRIMITIVES + CONTAINERS + OCCLUDERS + ("mesh",)
        if self.shape not in kinds:
            raise ValueError(f"object {self.name!r}: unknown shape {self.shape!r}; use {kinds}")
        if len(self.half_extents) != 3 or min(self.half_extents) <= 0:
            raise ValueError(
                f"object {self.name!r}: half_extents must be 3 positive numbers, "
                f"got {self.half_extents!r}"
            )
        if self.shape == "mesh" and self.mesh not in MESHES:
            raise ValueError(f"object {self.name!r}: mesh {self.mesh!r} is not one of the shipped meshes (bunny.obj, "
                             "duck.obj, lego/lego.obj, random_urdfs/NNN/NNN.obj of the train and test shapes)")
        try:
            numbers = np.asarray((*self.half_extents, *self.rgba, self.mass, self.mesh_scale), dtype=float)
        except (TypeError, ValueError):
            numbers = np.array([np.nan])
        if not np.isfinite(numbers).all():
            raise ValueError(f"object {self.name!r}: sizes, colour, mass and scale must be finite numbers")
        if not (0 < self.mass < 100 and 0 < self.mesh_scale < 100 and max(self.half_extents) < 1.0):
            raise ValueError(f"object {self.name!r}: mass, mesh scale or size out of range "
                             f"({self.mass}, {self.mesh_scale}, {self.half_extents})")

    @property
    def is_container(self) -> bool:
        return self.shape in CONTAINERS

    @property
    def graspable(self) -> bool:
        """Top-down graspable: narrower than the gripper opening along some horizontal axis."""
        return self.is_container or min(self.half_extents[:2]) * 2 < 0.07

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ObjectSpec:
        d = dict(d)
        d["half_extents"] = tuple(d["half_extents"])
        d["rgba"] = tuple(d["rgba"])
        return cls(**d)


@dataclass(frozen=True)
class ContainerGeometry:
    radius: float
    height: float
    wall: float = 0.008
    n_walls: int = 10
    tab: tuple[float, float, float] = field(default=(0.02, 0.012, 0.014))  # half sizes

    # Body origin = AABB centre; the tab sticks out along local -x, so the cavity sits at +tab_x.
    def cavity_centre(self) -> np.ndarray:
        """Centre of the cylinder (cavity) in the container's body frame."""
        return np.array([self.tab[0], 0.0, 0.0])

    def tab_centre(self) -> np.ndarray:
        """Centre of the grip tab in the container's body frame."""
        return np.array([-self.radius + 0.002, 0.0, self.height / 2 - self.tab[2] - 0.01])


CONTAINER_GEOMETRY = {
    "bowl": ContainerGeometry(radius=0.08, height=0.075),
    "pitcher": ContainerGeometry(radius=0.055, height=0.13),
}


def container_half_extents(shape: str) -> tuple[float, float, float]:
    g = CONTAINER_GEOMETRY[shape]
    # The tab sticks out along local -x; the box covers it so the AABB is honest.
    return (g.radius + g.tab[0], g.radius, g.height / 2)


@lru_cache(maxsize=256)
def load_obj(rel_path: str) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 vertices and (F, 3) int32 triangles of an OBJ mesh, every object in the file merged.

    MuJoCo's own OBJ loader keeps all vertices but only the first object's faces: pybullet_data's
    ``random_urdfs`` files are convex decompositions of 4 to 126 objects, so from the file the body collided
    as the hull of all pieces but rendered as its first piece alone (5 to 250 pixels of a 6 cm object, where
    a primitive of that size shows 300 to 700). Polygons are fanned into triangles.
    """
    root = os.path.realpath(_pybullet_data_dir())
    path = os.path.realpath(os.path.join(root, rel_path))
    if os.path.commonpath([root, path]) != root or not os.path.isfile(path):
        raise ValueError(f"mesh {rel_path!r} is not a file inside pybullet_data")
    return parse_obj(path)


def parse_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    """``load_obj``'s reader, for any OBJ file (read-only arrays)."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                # "f 1/1/1 2/2/2 3/3/3": the vertex index comes first; negative indices count from the end.
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    if not verts:
        raise ValueError(f"mesh {path} has no vertices")
    if not faces:
        raise ValueError(f"mesh {path} has no faces")
    v, f = np.asarray(verts, float), np.asarray(faces, np.int32)
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"mesh {path}: a face refers to a vertex outside 1..{len(v)}")
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def mesh_bounds(rel_path: str) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of an OBJ mesh's vertices."""
    v, _ = load_obj(rel_path)
    return v.min(axis=0), v.max(axis=0)


def _colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    base = np.asarray(PALETTE[rng.integers(len(PALETTE))])
    rgb = np.clip(base + rng.uniform(-0.08, 0.08, 3), 0.0, 1.0)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def sample_object(rng: np.random.Generator, shapes: tuple[str, ...], name: str) -> ObjectSpec:
    """A small graspable object of a random shape from ``shapes``."""
    shape = shapes[rng.integers(len(shapes))]
    rgba = _colour(rng)
    if shape.startswith("mesh:"):
        rel = shape.split(":", 1)[1]
        lo, hi = mesh_bounds(rel)
        span = hi - lo
        target = rng.uniform(0.05, 0.07)  # largest horizontal extent, metres
        scale = target / max(span[0], span[1])
        # Keep meshes squat enough to stand and short enough to hide.
        scale = min(scale, 0.08 / max(span[2], 1e-6))
        half = tuple(float(max(h, 0.004)) for h in span * scale / 2)
        return ObjectSpec(name, "mesh", half, rgba, mesh=rel, mesh_scale=float(scale))
    if shape == "box":
        half = (rng.uniform(0.018, 0.03), rng.uniform(0.018, 0.03), rng.uniform(0.018, 0.04))
    elif shape == "cylinder":
        r = rng.uniform(0.018, 0.03)
        half = (r, r, rng.uniform(0.02, 0.045))
    elif shape == "sphere":
        r = rng.uniform(0.02, 0.03)
        half = (r, r, r)
    elif shape == "capsule":
        r = rng.uniform(0.018, 0.026)
        half = (r, r, r + rng.uniform(0.005, 0.02))
    elif shape == "ellipsoid":
        # Resting on its shortest axis: on any other it rocks off and rolls away.
        half = tuple(sorted((rng.uniform(0.02, 0.03), rng.uniform(0.018, 0.028), rng.uniform(0.018, 0.03)),
                            reverse=True))
    else:
        raise ValueError(f"shape {shape!r} is not a small-object shape")
    return ObjectSpec(name, shape, tuple(float(h) for h in half), rgba)


def make_container(rng: np.random.Generator, shape: str, name: str) -> ObjectSpec:
    if shape not in CONTAINERS:
        raise ValueError(f"{shape!r} is not a container; use one of {CONTAINERS}")
    return ObjectSpec(name, shape, container_half_extents(shape), _colour(rng), mass=0.3)


def make_occluder(rng: np.random.Generator, name: str) -> ObjectSpec:
    """A tall thin box that can hide a small object behind it from the camera."""
    # 19-21 cm tall: an object set down 7 cm (scenarios.BEHIND_GAP) behind a 15-17 cm box stays in view of the novel
    # camera (0.95 m high) in more than half the scenes, its shadow ending before the far side of a 6 cm object; at
    # 20 cm it is hidden in nearly all (benchmarks/behind_hiding.py).
    half = (0.022, rng.uniform(0.065, 0.075), rng.uniform(0.095, 0.105))
    return ObjectSpec(name, "tall_box", half, _colour(rng), mass=0.3)
