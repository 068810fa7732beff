import json
from pathlib import Path

import pytest

from rdmemory.planning.replay import ReplayConfig, replay

SAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sample_sequence"


def test_sample_sequence_tracks_and_remembers_the_pushed_object(tmp_path, tiny_checkpoint):
    out = tmp_path / "replay"
    result = replay(ReplayConfig(sequence=str(SAMPLE), model=tiny_checkpoint, out=str(out), goal="left(t2, t4)"),
                    progress=False)
    f0, f1, f2 = result["frames"]
    objects0 = [n for n in f0["in_view"] if n not in ("table", "shelf")]
    assert len(objects0) == 3  # the three objects of the sample scene, tracked from the first frame
    # Frame 1: the first action pushed one object under the shelf; it is out of view but still in memory.
    assert f1["action"].startswith("push(") and f1["remembered"] == [f1["action"][5:-1]]
    assert f2["remembered"] == f1["remembered"]
    assert set(f2["positions"]) >= set(objects0)  # the model gives every known object a position
    assert result["plan"]["steps"]
    assert json.loads((out / "replay.json").read_text())["frames"][1]["remembered"] == f1["remembered"]
    assert (out / "replay.gif").exists() and len(list(out.glob("frame_*.png"))) == 3


def test_goal_on_an_unknown_track_is_refused(tmp_path, tiny_checkpoint):
    with pytest.raises(Exception, match="t9"):
        replay(ReplayConfig(sequence=str(SAMPLE), model=tiny_checkpoint, out=str(tmp_path / "r"), goal="left(t9, t2)"),
               progress=False)


def test_workspace_box_is_validated():
    with pytest.raises(ValueError, match="workspace"):
        ReplayConfig(workspace=(1.0, 0.0, -1, 1, 0, 1))
