"""ROS 2 bags: the sample sequence as a bag replays as the folder does; bad bags are named."""

import json

import numpy as np
import pytest

from rdmemory.cli.main import main
from rdmemory.data.recorded import RecordingError, read_recording
from rdmemory.data.rosbag import BagTopics, read_bag, write_bag


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    seq = tmp_path_factory.mktemp("seq") / "s"
    assert main(["sample-sequence", str(seq)]) == 0
    return seq


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_holds_the_same_frames_camera_and_actions(folder, tmp_path, storage):
    bag = write_bag(folder, tmp_path / "bag", storage=storage)
    a, b = read_recording(folder), read_bag(bag)
    assert len(a) == len(b) and [x.frame for x in a.actions] == [x.frame for x in b.actions]
    np.testing.assert_allclose(a.camera.T_base_camera, b.camera.T_base_camera, atol=1e-9)
    assert (a.camera.fx, a.camera.cx, a.camera.width) == (b.camera.fx, b.camera.cx, b.camera.width)
    for k in range(len(a)):
        for x, y in zip(a.frame(k), b.frame(k), strict=True):
            np.testing.assert_array_equal(x, y)


def test_depth_in_metres_reads_as_millimetres(folder, tmp_path):
    bag = write_bag(folder, tmp_path / "bag", depth_encoding="32FC1")
    np.testing.assert_array_equal(read_recording(folder).frame(1)[1], read_bag(bag).frame(1)[1])


def test_replay_of_the_bag_gives_the_folders_tracks_and_plan(folder, tmp_path):
    assert main(["sample-sequence", str(tmp_path / "bag"), "--format", "mcap"]) == 0
    runs = {}
    for name, source in (("folder", ["--sequence", str(folder)]), ("bag", ["--bag", str(tmp_path / "bag")])):
        assert main(["replay", *source, "--goal", "left(t2, t4)", "--out", str(tmp_path / name)]) == 0
        runs[name] = json.loads((tmp_path / name / "replay.json").read_text())
    strip = [{k: f[k] for k in ("in_view", "remembered", "relations")} for f in runs["folder"]["frames"]]
    assert strip == [{k: f[k] for k in ("in_view", "remembered", "relations")} for f in runs["bag"]["frames"]]
    assert runs["folder"]["plan"]["steps"] == runs["bag"]["plan"]["steps"]


def _bag_with_encoding(tmp_path, encoding):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="cam")
    step = 6 if encoding == "rgb8" else 4  # 2 pixels a row: 3 bytes each in rgb8, 2 in yuv422
    img = t["sensor_msgs/msg/Image"](header=header, height=2, width=2, encoding=encoding, is_bigendian=0, step=step,
                                     data=np.zeros(2 * step, np.uint8))
    path = tmp_path / "odd"
    with Writer(path, version=9) as w:
        for topic in (BagTopics.color, BagTopics.depth, BagTopics.camera_info):
            kind = "sensor_msgs/msg/CameraInfo" if topic == BagTopics.camera_info else "sensor_msgs/msg/Image"
            conn = w.add_connection(topic, kind, typestore=store)
            if kind.endswith("Image"):
                w.write(conn, 0, store.serialize_cdr(img, kind))
    return path


def test_bad_bags_are_named(folder, tmp_path, capsys):
    bag = write_bag(folder, tmp_path / "bag")
    with pytest.raises(RecordingError, match="no topic '/elsewhere/image'"):
        read_bag(bag, BagTopics(color="/elsewhere/image"))
    with pytest.raises(RecordingError, match="no transform from 'world'"):
        read_bag(bag, BagTopics(base_frame="world"))
    pose = read_recording(folder).camera.T_base_camera
    assert read_bag(bag, BagTopics(base_frame="world"), tuple(pose.reshape(-1))).camera.width == 640
    with pytest.raises(RecordingError, match="image encoding 'yuv422'"):
        read_bag(_bag_with_encoding(tmp_path, "yuv422"))
    with pytest.raises(RecordingError, match="no camera info"):
        read_bag(_bag_with_encoding(tmp_path / "x", "rgb8"))
    (bag / "actions.json").unlink()
    assert main(["replay", "--bag", str(bag), "--out", str(tmp_path / "r")]) == 2
    assert "actions.json: missing" in capsys.readouterr().err
    assert main(["replay", "--bag", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "not a ROS 2 bag" in capsys.readouterr().err
