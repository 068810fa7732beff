import copy
import json

import h5py
import numpy as np
import pytest

from rdmemory.data.generate import simulate_episode
from rdmemory.data.relabel import relabel, rerender
from rdmemory.data.schema import DatasetError
from rdmemory.data.storage import episode_path, list_episodes, read_episode, write_episode
from rdmemory.sim.camera import NOVEL_CAMERA
from rdmemory.vocabulary import relation_index


@pytest.fixture(scope="module")
def episode():
    return simulate_episode("train", 7, 0)


def test_round_trip(tmp_path, episode):
    path = tmp_path / "ep_000000.h5"
    write_episode(path, episode)
    back = read_episode(path)
    assert back.segment_names == episode.segment_names
    np.testing.assert_array_equal(back.relations, episode.relations)
    np.testing.assert_array_equal(back.point_offsets, episode.point_offsets)
    assert [a.skill for a in back.actions] == [a.skill for a in episode.actions]
    pts, cols = back.segment_points(0, 0)
    assert pts.shape[1] == 3 and cols.dtype == np.uint8 and len(pts) > 0
    assert list_episodes(tmp_path) == [path]


def test_wrong_schema_version_names_file_and_field(tmp_path, episode):
    path = tmp_path / "ep_000000.h5"
    write_episode(path, episode)
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = 1  # the labels before the shelf board and the container rule
    with pytest.raises(DatasetError, match=r"ep_000000.h5.*schema_version' is 1.*generate --config configs/data"):
        read_episode(path)


def test_missing_field_is_named(tmp_path, episode):
    path = tmp_path / "ep_000000.h5"
    write_episode(path, episode)
    with h5py.File(path, "a") as f:
        del f["relations"]
    with pytest.raises(DatasetError, match="missing field 'relations'"):
        read_episode(path)


def test_wrong_shape_is_named(tmp_path, episode):
    path = tmp_path / "ep_000000.h5"
    write_episode(path, episode)
    with h5py.File(path, "a") as f:
        data = f["occluded"][()]
        del f["occluded"]
        f["occluded"] = data[:, :-1]
    with pytest.raises(DatasetError, match="'occluded' has shape"):
        read_episode(path)


def test_truncated_file_is_reported(tmp_path, episode):
    path = tmp_path / "ep_000000.h5"
    write_episode(path, episode)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DatasetError, match="ep_000000.h5"):
        read_episode(path)


def test_missing_directory():
    with pytest.raises(DatasetError, match="no such dataset directory"):
        list_episodes("/nonexistent/rdmemory")



def test_relabel_reproduces_the_labels_of_a_fresh_episode(tmp_path, episode):
    broken = copy.deepcopy(episode)
    broken.boxes = broken.boxes + 0.05
    broken.relations = ~broken.relations
    path = episode_path(tmp_path, 0)
    write_episode(path, broken)
    assert relabel(tmp_path)["episodes"] == 1
    fixed = read_episode(path)
    np.testing.assert_allclose(fixed.boxes, episode.boxes, atol=1e-4)  # float32 on disk
    # Contacts are re-detected at the stored positions (grazing ones may flip); the rest must match.
    geometric = np.arange(9) != relation_index("contact")
    np.testing.assert_array_equal(fixed.relations[..., geometric], episode.relations[..., geometric])
    assert (fixed.relations != episode.relations).mean() < 0.02
    np.testing.assert_array_equal(fixed.points, episode.points)


def test_rerender_draws_the_stored_states_again_into_a_new_directory(tmp_path, episode):
    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    (src / "dataset.json").write_text('{"schema_version": 1, "split": "train", "seed": 7}')
    blind = copy.deepcopy(episode)
    blind.visible_pixels = np.zeros_like(blind.visible_pixels)
    blind.occluded = np.ones_like(blind.occluded)
    write_episode(episode_path(src, 0), blind)
    counts = rerender(src, out)
    assert counts["episodes"] == 1 and counts["occluded_flags_changed"] == int((~episode.occluded).sum())
    again = read_episode(episode_path(out, 0))
    # The same picture of the same state (a pixel may flip at an edge: the live frame's state came from stepping).
    np.testing.assert_allclose(again.visible_pixels, episode.visible_pixels, atol=2)
    np.testing.assert_array_equal(again.occluded, episode.occluded)
    np.testing.assert_array_equal(again.qpos, episode.qpos)
    assert [a.status for a in again.actions] == [a.status for a in episode.actions]
    assert read_episode(episode_path(src, 0)).occluded.all()  # the source is kept
    assert rerender(src, out)["skipped"] == 1  # a second run resumes: nothing left to do
    with pytest.raises(ValueError, match="is the source"):
        rerender(src, src)


def test_rerender_from_another_viewpoint_records_it_and_refuses_to_mix(tmp_path, episode):
    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    (src / "dataset.json").write_text('{"schema_version": 2, "split": "train", "seed": 7}')
    write_episode(episode_path(src, 0), episode)
    with pytest.raises(ValueError, match="camera must be one of"):
        rerender(src, out, camera="side")
    assert not out.exists()  # refused before anything was written
    rerender(src, out, camera="novel")
    again = read_episode(episode_path(out, 0))
    stored = np.array(episode.scene["camera"]["position"])
    novel = np.array(again.scene["camera"]["position"])
    assert np.linalg.norm(novel - np.array(NOVEL_CAMERA.position)) < 0.1 < np.linalg.norm(novel - stored)
    # Another viewpoint sees other faces: the clouds change, the simulated states and the labels do not.
    assert again.points.shape != episode.points.shape or not np.allclose(again.points, episode.points)
    np.testing.assert_array_equal(again.qpos, episode.qpos)
    geometric = np.arange(9) != relation_index("contact")
    np.testing.assert_array_equal(again.relations[..., geometric], episode.relations[..., geometric])
    assert json.loads((out / "dataset.json").read_text())["rerender_camera"] == "novel"
    with pytest.raises(ValueError, match="not the manifest"):
        rerender(src, out)  # the stored camera into a directory drawn from the novel one
