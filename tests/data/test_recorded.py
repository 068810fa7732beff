import json
import shutil
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from rdmemory.data.recorded import RecordingError, read_recording

SAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sample_sequence"


@pytest.fixture
def sample(tmp_path) -> Path:
    d = tmp_path / "seq"
    shutil.copytree(SAMPLE, d)
    return d


def test_sample_reads_and_unprojects_onto_the_table():
    rec = read_recording(SAMPLE)
    assert len(rec) == 3 and [a.frame for a in rec.actions] == [1, 2]
    rgb, depth = rec.frame(0)
    assert rgb.shape == (480, 640, 3) and depth.dtype == np.uint16
    pts, pix = rec.camera.unproject(depth)
    # The camera looks at the table, whose top is z = 0 in the base frame: the most common height.
    hist, edges = np.histogram(pts[:, 2], bins=np.arange(-0.5, 0.5, 0.004))
    assert abs(edges[np.argmax(hist)]) < 0.006
    assert np.all(rec.joints == rec.joints[0])  # no joints.json: the arm at home
    # project() inverts unproject(): pixels come back where they were read.
    for k in (0, len(pix) // 2, len(pix) - 1):
        u, v = rec.camera.project(pts[k])
        assert (round(u), round(v)) == (pix[k] % rec.camera.width, pix[k] // rec.camera.width)


def _write_json(path: Path, change) -> None:
    d = json.loads(path.read_text())
    change(d)
    path.write_text(json.dumps(d))


def test_missing_depth_frame_is_named(sample):
    (sample / "depth" / "000001.png").unlink()
    with pytest.raises(RecordingError, match=r"depth missing for \['000001.png'\]"):
        read_recording(sample)


def test_gap_in_frame_numbers_is_named(sample):
    for kind in ("color", "depth"):
        (sample / kind / "000002.png").rename(sample / kind / "000005.png")
    with pytest.raises(RecordingError, match="000002.png missing"):
        read_recording(sample)


def test_8_bit_depth_is_refused(sample):
    d = imageio.imread(sample / "depth" / "000000.png")
    imageio.imwrite(sample / "depth" / "000000.png", (d // 256).astype(np.uint8))
    with pytest.raises(RecordingError, match=r"000000.png: depth must be a 16-bit"):
        read_recording(sample).frame(0)


def test_intrinsics_that_do_not_fit_the_images_are_named(sample):
    _write_json(sample / "camera.json", lambda d: d.update(width=200))
    with pytest.raises(RecordingError, match="principal point"):
        read_recording(sample)
    _write_json(sample / "camera.json", lambda d: d.update(width=800, cx=400.0))
    with pytest.raises(RecordingError, match="image is 640x480, camera.json says 800x480"):
        read_recording(sample).frame(0)


@pytest.mark.parametrize("field, value, msg", [
    ("fx", -1.0, "fx, fy must be > 0"),
    ("depth_scale", 0.0, "depth_scale"),
    ("T_base_camera", [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "not a rotation"),
])
def test_bad_camera_fields_are_named(sample, field, value, msg):
    _write_json(sample / "camera.json", lambda d: d.update({field: value}))
    with pytest.raises(RecordingError, match=msg):
        read_recording(sample)


def test_bad_actions_are_named(sample):
    _write_json(sample / "actions.json", lambda d: d[1].update(skill="throw"))
    with pytest.raises(RecordingError, match=r"action 1: skill 'throw'"):
        read_recording(sample)
    _write_json(sample / "actions.json", lambda d: d[1].update(skill="push", frame=7))
    with pytest.raises(RecordingError, match=r"action 1: frame 7 outside 1..2"):
        read_recording(sample)
    (sample / "actions.json").write_text("[{")
    with pytest.raises(RecordingError, match="actions.json: not valid JSON"):
        read_recording(sample)
