"""ROS 2 bags (MCAP or SQLite storage) as recordings, read and written with ``rosbags`` (pure Python, no ROS).

A bag for ``rdmemory replay --bag`` holds, on topics named by :class:`BagTopics` (realsense-ros names by default):

- colour images (``sensor_msgs/Image``, ``rgb8`` or ``bgr8``), one per frame;
- depth images aligned to colour (``16UC1`` in millimetres or ``32FC1`` in metres), matched to each colour frame
  by time stamp (within ``MATCH_SECONDS``);
- the colour camera's ``sensor_msgs/CameraInfo`` (its ``k`` matrix; its ``header.frame_id`` names the camera);
- the camera's pose: ``tf2_msgs/TFMessage`` on ``/tf_static`` (or ``/tf``) from ``base_frame`` to the camera
  frame, through any chain of transforms, or given outright (``camera_pose``, 16 numbers, row-major);
- optionally ``sensor_msgs/JointState``: then only frames with the arm at home are key frames, as the
  simulator's are (``HOME_TOLERANCE``); without it every colour frame is one.

The executed skills are ``actions.json`` in the bag's folder, in the recorded format's form (``recorded.py``),
``frame`` counting key frames. Recording on a robot::

    ros2 bag record -s mcap /camera/color/image_raw /camera/aligned_depth_to_color/image_raw \\
        /camera/color/camera_info /tf_static /joint_states
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rdmemory.data.recorded import CameraModel, Recording, RecordingError, read_actions, read_recording
from rdmemory.sim.robot import HOME_Q

MATCH_SECONDS = 0.05  # a depth image belongs to the colour frame at most this far in time
HOME_TOLERANCE = 0.05  # rad, every arm joint: the arm at home, a key frame
TF_TOPICS = ("/tf_static", "/tf")


@dataclass(frozen=True)
class BagTopics:
    """Where a bag keeps what replay needs (realsense-ros and a Franka driver's names by default)."""

    color: str = "/camera/color/image_raw"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info: str = "/camera/color/camera_info"
    joints: str = "/joint_states"
    base_frame: str = "panda_link0"


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _image(msg, where: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` as RGB uint8 (H, W, 3) or depth in metres (H, W) float32."""
    h, w, enc = int(msg.height), int(msg.width), str(msg.encoding)
    data = np.frombuffer(bytes(msg.data), np.uint8)
    kinds = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "16UC1": (np.uint16, 1), "mono16": (np.uint16, 1),
             "32FC1": (np.float32, 1)}
    if enc not in kinds:
        raise RecordingError(f"{where}: image encoding {enc!r} is not one of {sorted(kinds)}")
    dtype, channels = kinds[enc]
    row = w * channels * np.dtype(dtype).itemsize
    if int(msg.step) < row or data.size < int(msg.step) * h:
        raise RecordingError(f"{where}: {enc} image of {w}x{h} needs {row} bytes a row, has {msg.step}")
    rows = data[: int(msg.step) * h].reshape(h, int(msg.step))[:, :row].copy()
    img = rows.view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")).reshape(h, w, channels)
    if enc == "bgr8":
        return img[..., ::-1].copy()
    if enc == "rgb8":
        return img
    depth = img[..., 0].astype(np.float32)
    return depth * 0.001 if dtype == np.uint16 else np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)


def _transform(t) -> np.ndarray:
    """A ``geometry_msgs/Transform`` as a 4x4 matrix."""
    x, y, z, w = (float(t.rotation.x), float(t.rotation.y), float(t.rotation.z), float(t.rotation.w))
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(n) or n < 1e-6:
        raise RecordingError(f"a transform has an invalid rotation quaternion ({x}, {y}, {z}, {w})")
    x, y, z, w = x / n, y / n, z / n, w / n
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = [float(t.translation.x), float(t.translation.y), float(t.translation.z)]
    return m


def _quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix, from its largest diagonal term (stable for every rotation)."""
    t = np.trace(r)
    if t > 0:
        s = 2 * np.sqrt(1 + t)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + r[i, i] - r[j, j] - r[k, k])
        v = np.zeros(3)
        v[i], v[j], v[k] = s / 4, (r[j, i] + r[i, j]) / s, (r[k, i] + r[i, k]) / s
        q = (*v, (r[k, j] - r[j, k]) / s)
    return tuple(float(x) for x in q)


def _chain(edges: dict[tuple[str, str], np.ndarray], base: str, target: str) -> np.ndarray | None:
    """The pose of ``target`` in ``base`` through the transforms ``edges[(parent, child)]``, either direction."""
    graph: dict[str, list[tuple[str, np.ndarray]]] = {}
    for (parent, child), m in edges.items():
        graph.setdefault(parent, []).append((child, m))
        graph.setdefault(child, []).append((parent, np.linalg.inv(m)))
    seen, queue = {base}, deque([(base, np.eye(4))])
    while queue:
        frame, pose = queue.popleft()
        if frame == target:
            return pose
        for nxt, m in graph.get(frame, []):
            if nxt not in seen:
                seen.add(nxt)
                queue.append((nxt, pose @ m))
    return None


def read_bag(path: str | Path, topics: BagTopics = BagTopics(), camera_pose: tuple[float, ...] = ()) -> Recording:
    """A recording from a ROS 2 bag folder (see the module docstring); RecordingError naming what is missing."""
    from rosbags.rosbag2 import Reader

    root = Path(path)
    if not (root / "metadata.yaml").is_file():
        raise RecordingError(f"{root}: not a ROS 2 bag (a folder with metadata.yaml)")
    store = _typestore()
    colour, depth, joints, edges, info = [], [], [], {}, None
    try:
        with Reader(root) as reader:
            have = {c.topic for c in reader.connections}
            for topic in (topics.color, topics.depth, topics.camera_info):
                if topic not in have:
                    raise RecordingError(f"{root}: no topic {topic!r} (the bag has {sorted(have)})")
            wanted = [c for c in reader.connections
                      if c.topic in (topics.color, topics.depth, topics.camera_info, topics.joints, *TF_TOPICS)]
            for conn, _, raw in reader.messages(connections=wanted):
                msg = store.deserialize_cdr(raw, conn.msgtype)
                where = f"{root}: {conn.topic}"
                if conn.topic == topics.color:
                    colour.append((_stamp(msg), _image(msg, where)))
                elif conn.topic == topics.depth:
                    depth.append((_stamp(msg), _image(msg, where)))
                elif conn.topic == topics.camera_info and info is None:
                    info = msg
                elif conn.topic == topics.joints:
                    joints.append((_stamp(msg), dict(zip(msg.name, np.asarray(msg.position, float), strict=False))))
                elif conn.topic in TF_TOPICS:
                    for t in msg.transforms:
                        edges[(str(t.header.frame_id), str(t.child_frame_id))] = _transform(t.transform)
    except RecordingError:
        raise
    except Exception as exc:  # rosbags raises its own types for damaged bags
        raise RecordingError(f"{root}: not a readable ROS 2 bag ({type(exc).__name__}: {exc})") from None
    if not colour:
        raise RecordingError(f"{root}: no colour frames on {topics.color!r}")
    if info is None:
        raise RecordingError(f"{root}: no camera info on {topics.camera_info!r}")
    k = np.asarray(info.k, float).reshape(3, 3)
    if camera_pose:
        pose = np.asarray(camera_pose, float).reshape(4, 4)
    else:
        pose = _chain(edges, topics.base_frame, str(info.header.frame_id))
        if pose is None:
            raise RecordingError(f"{root}: no transform from {topics.base_frame!r} to the camera frame "
                                 f"{info.header.frame_id!r} on {TF_TOPICS}; give the camera's pose instead")
    camera = CameraModel(int(info.width), int(info.height), k[0, 0], k[1, 1], k[0, 2], k[1, 2], 0.001, pose)
    frames, sources = [], []
    for i, (t, rgb) in enumerate(colour):
        if not depth:
            raise RecordingError(f"{root}: no depth frames on {topics.depth!r}")
        j = int(np.argmin([abs(t - td) for td, _ in depth]))
        if abs(depth[j][0] - t) > MATCH_SECONDS:
            raise RecordingError(f"{root}: colour frame {i} has no depth frame within {MATCH_SECONDS} s")
        if joints:
            q = min(joints, key=lambda js: abs(js[0] - t))[1]
            arm = np.array([q.get(f"panda_joint{n}", np.nan) for n in range(1, 8)])
            if not np.all(np.abs(arm - HOME_Q) < HOME_TOLERANCE):
                continue  # the arm is moving: not a key frame
        mm = np.round(depth[j][1] * 1000.0)
        frames.append((rgb, np.clip(mm, 0, 65535).astype(np.uint16)))
        sources.append(Path(f"{root}#{topics.color}/{i}"))
    actions = read_actions(root / "actions.json", len(frames))
    home = np.tile(np.r_[HOME_Q, 0.04, 0.04], (len(frames), 1))
    rec = Recording(root, camera, sources, sources, actions, home, images=frames)
    for k_, path_ in enumerate(sources):  # every frame checked against the camera before any is processed
        try:
            rec.frame(k_)
        except RecordingError as exc:
            raise RecordingError(f"{path_}: {exc}") from None
    return rec


def write_bag(folder: str | Path, out: str | Path, storage: str = "mcap", topics: BagTopics = BagTopics(),
              camera_frame: str = "camera_color_optical_frame", depth_encoding: str = "16UC1") -> Path:
    """The recorded-format sequence in ``folder`` as a ROS 2 bag at ``out`` (MCAP or SQLite storage): colour,
    aligned depth (``16UC1`` millimetres or ``32FC1`` metres), camera info and the camera's pose on
    ``/tf_static``, one frame every 0.5 s; its ``actions.json`` beside."""
    import shutil

    from rosbags.rosbag2 import StoragePlugin, Writer

    if depth_encoding not in ("16UC1", "32FC1"):
        raise ValueError(f"depth_encoding must be 16UC1 or 32FC1, got {depth_encoding!r}")
    rec = read_recording(folder)
    store = _typestore()
    types = store.types
    out = Path(out)
    if out.exists():
        raise ValueError(f"{out}: exists; a bag is written into a new folder")
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]

    def header(t: float, frame: str):
        return types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](
            sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id=frame)

    def image(t: float, arr: np.ndarray, enc: str):
        h, w = arr.shape[:2]
        data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
        return types["sensor_msgs/msg/Image"](header=header(t, camera_frame), height=h, width=w, encoding=enc,
                                              is_bigendian=0, step=data.size // h, data=data)

    c = rec.camera
    r, p = c.T_base_camera[:3, :3], c.T_base_camera[:3, 3]
    quat = _quaternion(r)
    tf = types["tf2_msgs/msg/TFMessage"](transforms=[types["geometry_msgs/msg/TransformStamped"](
        header=header(0.0, topics.base_frame), child_frame_id=camera_frame,
        transform=types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
            rotation=types["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3])))])
    info = types["sensor_msgs/msg/CameraInfo"](
        header=header(0.0, camera_frame), height=c.height, width=c.width, distortion_model="plumb_bob",
        d=np.zeros(5), k=np.array([c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1], float), r=np.eye(3).reshape(-1),
        p=np.array([c.fx, 0, c.cx, 0, 0, c.fy, c.cy, 0, 0, 0, 1, 0], float), binning_x=0, binning_y=0,
        roi=types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    with Writer(out, version=9, storage_plugin=plugin) as writer:
        conns = {name: writer.add_connection(topic, kind, typestore=store) for name, topic, kind in (
            ("tf", "/tf_static", "tf2_msgs/msg/TFMessage"), ("info", topics.camera_info, "sensor_msgs/msg/CameraInfo"),
            ("color", topics.color, "sensor_msgs/msg/Image"), ("depth", topics.depth, "sensor_msgs/msg/Image"))}
        writer.write(conns["tf"], 0, store.serialize_cdr(tf, "tf2_msgs/msg/TFMessage"))
        for k in range(len(rec)):
            t = 0.5 * k
            rgb, dep = rec.frame(k)
            stamp = int(t * 1e9)
            writer.write(conns["info"], stamp, store.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
            writer.write(conns["color"], stamp, store.serialize_cdr(image(t, rgb, "rgb8"), "sensor_msgs/msg/Image"))
            dep = dep if depth_encoding == "16UC1" else dep.astype(np.float32) * np.float32(c.depth_scale)
            writer.write(conns["depth"], stamp, store.serialize_cdr(image(t, dep, depth_encoding),
                                                                    "sensor_msgs/msg/Image"))
    shutil.copyfile(Path(folder) / "actions.json", out / "actions.json")
    return out
