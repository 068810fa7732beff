"""The tabletop world: a table, an optional shelf, a Franka Panda, movable objects and a camera.

A :class:`SceneSpec` is pure data (JSON round-trips) and :class:`World` compiles it to MuJoCo.
Segments are what the model sees: segment 0 is the table, 1 the shelf (when present), then the
movable objects in scene order. Frame: robot base at the origin, x forward, y left, z up; the
table top is the plane z = 0.

The shelf is a board on two front legs with a back panel and an outer side panel: open towards
the robot (so the arm can push things under it) and closed towards the camera, so what is pushed
under it disappears from the camera's view.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from rdmemory.sim import assets
from rdmemory.sim.assets import CONTAINER_GEOMETRY, ObjectSpec
from rdmemory.sim.camera import TRAIN_CAMERA, CameraSpec
from rdmemory.sim.relations import relations
from rdmemory.sim.robot import ARM_JOINTS, FINGER_JOINTS, HOME_Q, panda_spec

TABLE_CENTER = (0.35, 0.0)
TABLE_HALF = (0.5, 0.45, 0.02)  # top slab: x in [-0.15, 0.85], y in [-0.45, 0.45], z in [-0.04, 0]
# The table top's extent (x_min, x_max, y_min, y_max), m.
TABLE_XY = (TABLE_CENTER[0] - TABLE_HALF[0], TABLE_CENTER[0] + TABLE_HALF[0], TABLE_CENTER[1] - TABLE_HALF[1],
            TABLE_CENTER[1] + TABLE_HALF[1])
SHELF_BOARD_HALF = (0.13, 0.11, 0.01)
SHELF_CLEARANCE = 0.19  # underside of the board above the table
# World.settle_still: still = no object moves more than SETTLE_TOLERANCE in SETTLE_CHUNK seconds.
SETTLE_CHUNK = 0.1  # s
SETTLE_TOLERANCE = 0.0005  # m
SETTLE_LONGEST = 3.0  # s
BACKGROUND_SEGMENT = -1
ROBOT_SEGMENT = -2
ENV_CONTYPE = 1


@dataclass(frozen=True)
class ShelfSpec:
    x: float = 0.55
    y: float = 0.27

    def __post_init__(self) -> None:
        if not (0.4 <= self.x <= 0.7 and 0.18 <= abs(self.y) <= 0.32):
            raise ValueError(f"shelf centre ({self.x}, {self.y}) is outside the reachable band")

    @property
    def side(self) -> float:
        return float(np.sign(self.y))

    def footprint(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        hx, hy = SHELF_BOARD_HALF[0] + margin, SHELF_BOARD_HALF[1] + margin
        return (self.x - hx, self.x + hx, self.y - hy, self.y + hy)

    def covers(self, x: float, y: float, margin: float = 0.0) -> bool:
        """(x, y) lies under the board (its footprint grown by ``margin``)."""
        x0, x1, y0, y1 = self.footprint(margin)
        return bool(x0 < x < x1 and y0 < y < y1)


@dataclass(frozen=True)
class ObjectPose:
    x: float
    y: float
    yaw: float = 0.0
    z: float | None = None  # None: resting on the table


@dataclass(frozen=True)
class SceneSpec:
    objects: tuple[ObjectSpec, ...]
    poses: tuple[ObjectPose, ...]
    shelf: ShelfSpec | None = None
    camera: CameraSpec = field(default_factory=lambda: TRAIN_CAMERA)

    def __post_init__(self) -> None:
        if len(self.objects) != len(self.poses):
            raise ValueError(f"{len(self.objects)} objects but {len(self.poses)} poses")
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names) or {"table", "shelf"} & set(names):
            raise ValueError(f"object names must be unique and not table/shelf: {names}")

    @property
    def segment_names(self) -> list[str]:
        env = ["table"] + (["shelf"] if self.shelf else [])
        return env + [o.name for o in self.objects]

    @property
    def n_env(self) -> int:
        return 2 if self.shelf else 1

    def to_dict(self) -> dict:
        return {
            "objects": [o.to_dict() for o in self.objects],
            "poses": [[p.x, p.y, p.yaw, p.z] for p in self.poses],
            "shelf": None if self.shelf is None else [self.shelf.x, self.shelf.y],
            "camera": self.camera.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> SceneSpec:
        """The scene a dict (``to_dict``, a dataset's ``scene_json``) describes; ValueError naming what is wrong."""
        try:
            return cls._from_dict(d)
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"not a scene description ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _from_dict(cls, d: dict) -> SceneSpec:
        return cls(
            objects=tuple(ObjectSpec.from_dict(o) for o in d["objects"]),
            poses=tuple(ObjectPose(*p) for p in d["poses"]),
            shelf=None if d["shelf"] is None else ShelfSpec(*d["shelf"]),
            camera=CameraSpec.from_dict(d["camera"]),
        )


def _add_box(body, name: str, half, pos, rgba, **kw) -> None:
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), pos=list(pos), rgba=list(rgba),
        contype=ENV_CONTYPE, conaffinity=ENV_CONTYPE | 2, **kw,
    )


def _add_table(world) -> None:
    body = world.add_body(name="table", pos=[TABLE_CENTER[0], TABLE_CENTER[1], 0.0])
    _add_box(body, "table/top", TABLE_HALF, (0, 0, -TABLE_HALF[2]), (0.72, 0.6, 0.45, 1))
    for sx in (-1, 1):
        for sy in (-1, 1):
            body.add_geom(
                name=f"table/leg{sx}{sy}", type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.025, 0.025, 0.35], rgba=[0.5, 0.4, 0.3, 1], contype=0, conaffinity=0,
                pos=[sx * (TABLE_HALF[0] - 0.05), sy * (TABLE_HALF[1] - 0.05), -0.39],
            )


def _add_shelf(world, shelf: ShelfSpec) -> None:
    hx, hy, hz = SHELF_BOARD_HALF
    body = world.add_body(name="shelf", pos=[shelf.x, shelf.y, 0.0])
    grey = (0.45, 0.47, 0.5, 1)
    _add_box(body, "shelf/board", (hx, hy, hz), (0, 0, SHELF_CLEARANCE + hz), grey)
    h = SHELF_CLEARANCE / 2
    _add_box(body, "shelf/back", (0.01, hy, h), (hx - 0.01, 0, h), grey)
    _add_box(body, "shelf/side", (hx, 0.01, h), (0, shelf.side * (hy - 0.01), h), grey)
    for sy in (-1, 1):
        if sy == shelf.side:
            continue
        body.add_geom(
            name="shelf/leg", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.008, h],
            pos=[-hx + 0.01, sy * (hy - 0.01), h], rgba=list(grey),
            contype=ENV_CONTYPE, conaffinity=ENV_CONTYPE | 2,
        )


def _add_object(spec: mujoco.MjSpec, obj: ObjectSpec) -> None:
    body = spec.worldbody.add_body(name=obj.name)
    body.add_freejoint(name=f"{obj.name}/joint")
    kw = dict(
        rgba=list(obj.rgba), contype=ENV_CONTYPE, conaffinity=ENV_CONTYPE | 2, condim=4,
        friction=[0.9, 0.02, 0.002],
    )
    hx, hy, hz = obj.half_extents
    G = mujoco.mjtGeom
    if obj.shape in ("sphere", "capsule", "ellipsoid"):
        # Rolling friction, so that round things come to rest on the table: without it an ellipsoid rocked
        # off its resting side rolled on for 20 cm, away from the hand closing on it.
        kw["condim"] = 6
    if obj.shape in ("box", "tall_box"):
        body.add_geom(name=f"{obj.name}/g", type=G.mjGEOM_BOX, size=[hx, hy, hz], mass=obj.mass, **kw)
    elif obj.shape == "cylinder":
        body.add_geom(name=f"{obj.name}/g", type=G.mjGEOM_CYLINDER, size=[hx, hz], mass=obj.mass, **kw)
    elif obj.shape == "sphere":
        body.add_geom(name=f"{obj.name}/g", type=G.mjGEOM_SPHERE, size=[hx], mass=obj.mass, **kw)
    elif obj.shape == "capsule":
        body.add_geom(
            name=f"{obj.name}/g", type=G.mjGEOM_CAPSULE, size=[hx, hz - hx], mass=obj.mass, **kw
        )
    elif obj.shape == "ellipsoid":
        body.add_geom(
            name=f"{obj.name}/g", type=G.mjGEOM_ELLIPSOID, size=[hx, hy, hz], mass=obj.mass, **kw
        )
    elif obj.shape == "mesh":
        lo, hi = assets.mesh_bounds(obj.mesh)
        centre = (lo + hi) / 2 * obj.mesh_scale
        # Vertices and faces given directly: MuJoCo's OBJ loader keeps only the first object's faces.
        verts, faces = assets.load_obj(obj.mesh)
        mesh = spec.add_mesh(
            name=f"{obj.name}/mesh", uservert=verts.ravel().tolist(), userface=faces.ravel().tolist(),
            scale=[obj.mesh_scale] * 3,
        )
        # Meshes in the wheel are not all watertight: take inertia from the convex hull.
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
        body.add_geom(
            name=f"{obj.name}/g", type=G.mjGEOM_MESH, meshname=f"{obj.name}/mesh",
            pos=list(-centre), mass=obj.mass, **kw,
        )
    elif obj.is_container:
        _add_container_geoms(body, obj, kw)
    else:  # pragma: no cover - ObjectSpec validates shapes
        raise ValueError(obj.shape)


def _add_container_geoms(body, obj: ObjectSpec, kw: dict) -> None:
    g = CONTAINER_GEOMETRY[obj.shape]
    cx = g.cavity_centre()[0]
    half_h = g.height / 2
    n = g.n_walls
    mass_each = obj.mass / (n + 2)
    body.add_geom(
        name=f"{obj.name}/base", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[g.radius, 0.004], pos=[cx, 0, -half_h + 0.004], mass=mass_each, **kw,
    )
    seg_half = g.radius * np.tan(np.pi / n) + 0.002
    for i in range(n):
        a = 2 * np.pi * i / n
        body.add_geom(
            name=f"{obj.name}/wall{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[g.wall / 2, seg_half, half_h],
            pos=[cx + (g.radius - g.wall / 2) * np.cos(a), (g.radius - g.wall / 2) * np.sin(a), 0],
            quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)], mass=mass_each, **kw,
        )
    tab_kw = dict(kw)
    tab_kw["friction"] = [1.5, 0.02, 0.002]
    body.add_geom(
        name=f"{obj.name}/tab", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(g.tab),
        pos=list(g.tab_centre()), mass=mass_each,
        **tab_kw,
    )


def build_spec(scene: SceneSpec) -> mujoco.MjSpec:
    spec = panda_spec()
    spec.compiler.fusestatic = False  # keep table and shelf as bodies: they are segments
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.noslip_iterations = 2
    spec.visual.quality.shadowsize = 0
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.visual.map.znear = 0.02
    spec.visual.map.zfar = 10.0
    world = spec.worldbody
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, -0.74],
        rgba=[0.3, 0.32, 0.35, 1], contype=ENV_CONTYPE, conaffinity=ENV_CONTYPE | 2,
    )
    world.add_light(pos=[0.4, 0.0, 1.5], dir=[0, 0, -1], castshadow=False, diffuse=[0.4] * 3)
    _add_table(world)
    if scene.shelf is not None:
        _add_shelf(world, scene.shelf)
    for obj in scene.objects:
        _add_object(spec, obj)
    cam = scene.camera
    c = world.add_camera(name="front", pos=list(cam.position), fovy=cam.fovy)
    c.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    c.alt.xyaxes = list(cam.xyaxes())
    return spec


class World:
    """A compiled scene: model, data, and the maps from geoms and bodies to segments."""

    def __init__(self, scene: SceneSpec) -> None:
        self.scene = scene
        self.model = build_spec(scene).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.segment_names = scene.segment_names
        self.n_segments = len(self.segment_names)
        self.is_env = np.array([i < scene.n_env for i in range(self.n_segments)])
        index = {name: i for i, name in enumerate(self.segment_names)}
        self.geom_segment = np.full(m.ngeom, BACKGROUND_SEGMENT, dtype=np.int16)
        for g in range(m.ngeom):
            body = m.body(m.geom_bodyid[g]).name
            if body.startswith("panda_") or (body == "world" and m.geom(g).name != "floor"):
                self.geom_segment[g] = ROBOT_SEGMENT
            elif body in index:
                self.geom_segment[g] = index[body]
        # Each segment's collision geoms: its boxes and extents. Visual-only geoms (table legs) are not the segment.
        self.segment_geoms = [np.nonzero((self.geom_segment == s) & (m.geom_contype != 0))[0]
                              for s in range(self.n_segments)]
        self.segment_body = np.array([m.body(n).id for n in self.segment_names])
        # (N_seg,) bool: what ``inside`` may hold of as the outer object.
        self.is_container = np.array([False] * scene.n_env + [o.is_container for o in scene.objects])
        # What "the shelf" is to the relations: its board. The box over the legs and panels spans the table up to
        # the board, so nothing could be below the shelf, however far under the board it lies.
        self.label_geoms = list(self.segment_geoms)
        if scene.shelf is not None:
            self.label_geoms[index["shelf"]] = np.array([m.geom("shelf/board").id])
        self.arm_qadr = np.array([m.joint(n).qposadr[0] for n in ARM_JOINTS])
        self.arm_dadr = np.array([m.joint(n).dofadr[0] for n in ARM_JOINTS])
        self.finger_qadr = np.array([m.joint(n).qposadr[0] for n in FINGER_JOINTS])
        self.object_qadr = np.array(
            [m.joint(f"{o.name}/joint").qposadr[0] for o in scene.objects], dtype=int
        )
        self.object_dadr = np.array(
            [m.joint(f"{o.name}/joint").dofadr[0] for o in scene.objects], dtype=int
        )
        self.n_arm_act = len(ARM_JOINTS)
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.arm_qadr] = HOME_Q
        d.qpos[self.finger_qadr] = 0.04
        d.ctrl[: self.n_arm_act] = HOME_Q
        d.ctrl[self.n_arm_act] = 0.04
        for obj, pose, adr in zip(self.scene.objects, self.scene.poses, self.object_qadr, strict=True):
            z = pose.z if pose.z is not None else obj.half_extents[2] + 0.002
            d.qpos[adr : adr + 3] = (pose.x, pose.y, z)
            d.qpos[adr + 3 : adr + 7] = (np.cos(pose.yaw / 2), 0, 0, np.sin(pose.yaw / 2))
        mujoco.mj_forward(m, d)

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    def settle(self, seconds: float = 0.4) -> None:
        self.step(int(seconds / self.model.opt.timestep))

    def settle_still(self, tolerance: float = SETTLE_TOLERANCE, longest: float = SETTLE_LONGEST) -> float:
        """Step until no object moves more than ``tolerance`` (m) in ``SETTLE_CHUNK`` seconds, ``longest``
        seconds at most (after ``SETTLE_CHUNK`` at least); returns the seconds stepped. A scene is built with
        objects dropped just above their support: mesh objects rock for a while, and a first key frame taken
        at once would put them where they are not."""
        n = len(self.scene.objects)
        elapsed = 0.0
        while elapsed < longest:
            before = np.array([self.object_position(i) for i in range(n)]).reshape(n, 3)
            self.settle(SETTLE_CHUNK)
            elapsed += SETTLE_CHUNK
            after = np.array([self.object_position(i) for i in range(n)]).reshape(n, 3)
            if not n or np.abs(after - before).max() < tolerance:
                break
        return elapsed

    def object_index(self, name: str) -> int:
        """Index into ``scene.objects`` (not the segment index)."""
        for i, o in enumerate(self.scene.objects):
            if o.name == name:
                return i
        raise KeyError(f"no object named {name!r}; scene has {[o.name for o in self.scene.objects]}")

    def object_position(self, i: int) -> np.ndarray:
        adr = self.object_qadr[i]
        return self.data.qpos[adr : adr + 3].copy()

    def object_quat(self, i: int) -> np.ndarray:
        adr = self.object_qadr[i]
        return self.data.qpos[adr + 3 : adr + 7].copy()

    def segment_poses(self) -> np.ndarray:
        """(N_seg, 7) position + wxyz quaternion of every segment's body."""
        out = np.zeros((self.n_segments, 7))
        out[:, :3] = self.data.xpos[self.segment_body]
        out[:, 3:] = self.data.xquat[self.segment_body]
        return out

    def segment_boxes(self) -> np.ndarray:
        """(N_seg, 2, 3) world axis-aligned boxes (min, max) over each segment's geoms, exact: a mesh's vertices,
        a primitive's own extent (not its local box's corners turned with it: up to sqrt(3) too large for a tumbled
        ellipsoid, capsule or cylinder)."""
        out = np.stack([np.full((self.n_segments, 3), np.inf), np.full((self.n_segments, 3), -np.inf)], axis=1)
        for s, geoms in enumerate(self.segment_geoms):
            for g in geoms:
                lo, hi = self._geom_interval(g, np.eye(3))
                out[s, 0], out[s, 1] = np.minimum(out[s, 0], lo), np.maximum(out[s, 1], hi)
        return out

    def label_boxes(self) -> np.ndarray:
        """(N_seg, 2, 3) the boxes the labels are made from: ``segment_boxes``, the shelf's being its board's."""
        out = self.segment_boxes()
        for s, geoms in enumerate(self.label_geoms):
            if geoms is not self.segment_geoms[s]:
                spans = [self._geom_interval(g, np.eye(3)) for g in geoms]
                out[s] = np.min([lo for lo, _ in spans], 0), np.max([hi for _, hi in spans], 0)
        return out

    def label_relations(self, boxes: np.ndarray | None = None) -> np.ndarray:
        """(N_seg, N_seg, 9) the nine relations of the scene now, from ``label_boxes`` (or ``boxes``, the same
        computed already), the contacts, the containers and the occluders' footprints (``sim.relations``)."""
        boxes = self.label_boxes() if boxes is None else boxes
        return relations(boxes, self.contact_matrix(), self.is_env, self.is_container, self.label_footprints())

    def label_footprints(self) -> dict[int, np.ndarray]:
        """Segment -> (4, 2) corners (x, y) of its oriented footprint, for the occluders (``sim.relations``)."""
        out = {}
        for i, obj in enumerate(self.scene.objects):
            if obj.shape not in assets.OCCLUDERS:
                continue
            s = self.scene.n_env + i
            g = self.segment_geoms[s][0]
            rot, pos = self.data.geom_xmat[g].reshape(3, 3), self.data.geom_xpos[g]
            hx, hy = self.model.geom_size[g][:2]
            local = np.array([[hx, hy, 0], [-hx, hy, 0], [-hx, -hy, 0], [hx, -hy, 0]])  # counter-clockwise
            out[s] = (pos + local @ rot.T)[:, :2]
        return out

    def segment_interval(self, s: int, u: np.ndarray) -> tuple[float, float]:
        """(min, max) over segment ``s``'s collision geoms of the world points' projection on unit vector ``u``."""
        dirs = np.asarray(u, float)[None]  # (1, 3)
        spans = [self._geom_interval(g, dirs) for g in self.segment_geoms[s]]
        return min(float(lo[0]) for lo, _ in spans), max(float(hi[0]) for _, hi in spans)

    def _geom_interval(self, g: int, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(min, max), each (K,), of geom g's world points projected on each of the unit vectors ``dirs`` (K, 3)."""
        m, d = self.model, self.data
        rot = d.geom_xmat[g].reshape(3, 3)
        c = dirs @ d.geom_xpos[g]  # (K,)
        local = rot.T @ dirs.T  # (3, K): the directions in the geom's frame
        size, kind = m.geom_size[g], m.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            # MuJoCo turns a mesh into its principal-inertia frame; the corners of that frame's box would
            # inflate the extent by up to sqrt(3). The vertices give the exact one.
            mesh = m.geom_dataid[g]
            a, n = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            p = m.mesh_vert[a:a + n] @ local  # (n, K)
            return c + p.min(0), c + p.max(0)
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            e = np.full(len(dirs), size[0])
        elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            e = np.linalg.norm(local * size[:3, None], axis=0)
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # radius, half-length along local z
            e = np.abs(local[2]) * size[1] + size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            e = np.abs(local[2]) * size[1] + size[0] * np.sqrt(np.clip(1.0 - local[2] ** 2, 0.0, None))
        else:  # boxes and anything else: the local box (exact for a box)
            centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            c = c + centre @ local
            e = half @ np.abs(local)
        return c - e, c + e

    def contact_matrix(self) -> np.ndarray:
        """(N_seg, N_seg) bool: segments touching now, from MuJoCo's contacts (symmetric)."""
        out = np.zeros((self.n_segments, self.n_segments), dtype=bool)
        d = self.data
        for k in range(d.ncon):
            con = d.contact[k]
            if con.dist > 0.002:
                continue
            a, b = self.geom_segment[con.geom1], self.geom_segment[con.geom2]
            if a >= 0 and b >= 0 and a != b:
                out[a, b] = out[b, a] = True
        return out
