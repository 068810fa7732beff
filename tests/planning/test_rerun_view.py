"""The 3D view of the memory: a Rerun recording holds, per key frame, the tracked clouds, the remembered objects
drawn apart, the plan, the camera and the log (read back with the SDK's own ``rerun rrd print``)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from rdmemory.planning import rerun_view
from rdmemory.planning.replay import ReplayConfig, replay

rr = pytest.importorskip("rerun")
SAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sample_sequence"


def test_replay_writes_the_memory_view(tmp_path, tiny_checkpoint):
    rrd = tmp_path / "view" / "replay.rrd"
    result = replay(ReplayConfig(sequence=str(SAMPLE), model=tiny_checkpoint, out=str(tmp_path / "r"),
                                 goal="left(t2, t4)", rerun=str(rrd)), progress=False)
    found = rerun_view.recorded_entities(rrd)
    hidden = result["frames"][1]["remembered"][0]  # pushed under the shelf by the first action
    for name in result["frames"][0]["in_view"]:
        assert "Points3D" in found[f"/world/seen/{name}"]  # every tracked segment, by its track
    assert "Points3D" in found[f"/world/remembered/{hidden}"]  # DOOM: its moved cloud
    assert "Boxes3D" in found[f"/world/remembered/{hidden}/box"]
    assert "Arrows3D" in found["/world/plan"]
    assert {"Pinhole", "Transform3D"} <= found["/world/camera"]
    assert "TextLog" in found["/log"]
    assert rrd.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # its last key frame, drawn


def test_the_camera_pose_has_opencv_axes():
    pose = rerun_view.opencv_pose(np.array([1.0, 0.0, 1.0]), right=[0.0, 1.0, 0.0], up=[0.0, 0.0, 1.0])
    np.testing.assert_allclose(pose[:3, 2], [-1.0, 0.0, 0.0])  # looks along -x (at the robot)
    np.testing.assert_allclose(pose[:3, 1], [0.0, 0.0, -1.0])  # image y is down
    assert np.isclose(np.linalg.det(pose[:3, :3]), 1.0)


def test_asking_for_a_recording_without_the_sdk_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now fails
    with pytest.raises(RuntimeError, match=r"rdmemory\[rerun\]"):
        ReplayConfig(rerun="x.rrd")
