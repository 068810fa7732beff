"""Fault injection: corrupt, crafted or careless input gives exit status 2 and a message naming the fault.

Each case builds its bad input itself (flipped bytes, NaN, out-of-range values, wrong types, crafted paths, a
FIFO, a decompression bomb, a killed writer's leftovers) and asserts what the command line says, so that no
bad input gives a silently wrong answer, a traceback or a hang.
"""

import json
import os
import shutil
import struct
import time
import zlib

import h5py
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rdmemory.cli.main import main
from rdmemory.data.schema import DatasetError
from rdmemory.data.storage import read_episode
from rdmemory.models.checkpoint import save_checkpoint
from rdmemory.models.relational import RelationalDynamics
from rdmemory.planning.goals import GoalError, parse_goal


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "d"
    assert main(["generate", "--split", "test-distractors", "--episodes", "1", "--seed", "4", "--out", str(out)]) == 0
    return out


@pytest.fixture
def copy(dataset, tmp_path):
    """A fresh copy of the one-episode dataset and its episode file."""
    d = tmp_path / "d"
    shutil.copytree(dataset, d)
    return d, d / "ep_000000.h5"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from tests.conftest import _tiny_config

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ck") / "doom"
    save_checkpoint(path, RelationalDynamics(_tiny_config("doom")).eval())
    return path


def _fails(capsys, argv, *words):
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, (w, err)
    assert "Traceback" not in err
    return err


def _set(path, field, index, value):
    with h5py.File(path, "a") as f:
        data = f[field][()]
        data[index] = value
        del f[field]
        f[field] = data


@pytest.mark.parametrize(("field", "index", "value"), [
    ("action_params", 0, struct.unpack("<f", b"\x7f\x7f\x7f\x7f")[0]),  # the bytes overwritten with 0x7F
    ("boxes", (0, 1, 0, 0), np.nan),
    ("action_segment", 0, 999),
    ("points", 5, np.inf),
])
def test_corrupt_values_are_refused_by_every_reader(capsys, copy, checkpoint, field, index, value):
    d, ep = copy
    _set(ep, field, index, value)
    for argv in (["show", d, "--out", d / "x.png"], ["eval", "tracking", "--data", d, "--out", d / "t"],
                 ["eval", "relations", "--checkpoints", checkpoint, "--data", d, "--out", d / "r"]):
        _fails(capsys, argv, "ep_000000.h5", field)


def test_a_mesh_path_from_a_data_file_never_reaches_the_filesystem(capsys, copy):
    d, ep = copy
    with h5py.File(ep, "a") as f:
        scene = json.loads(f.attrs["scene_json"])
        scene["objects"][0] = {**scene["objects"][0], "shape": "mesh", "mesh": "/etc/passwd"}
        f.attrs["scene_json"] = json.dumps(scene)
    for argv in (["show", d, "--out", d / "x.png"], ["relabel", d]):
        _fails(capsys, argv, "ep_000000.h5", "'/etc/passwd' is not one of the shipped meshes")
    with h5py.File(ep, "a") as f:
        scene["objects"][0]["mesh"] = "../../../../../../dev/zero"
        f.attrs["scene_json"] = json.dumps(scene)
    _fails(capsys, ["show", d, "--out", d / "x.png"], "is not one of the shipped meshes")


def test_a_scene_json_that_is_not_a_scene_is_named(capsys, copy):
    d, ep = copy
    with h5py.File(ep, "a") as f:
        f.attrs["scene_json"] = json.dumps([1, 2])
    _fails(capsys, ["show", d], "ep_000000.h5", "scene_json")


@pytest.mark.parametrize("kind", ["nan", "integer", "n_ids_text", "n_ids_negative"])
def test_bad_weights_and_configs_are_refused_on_load(capsys, copy, checkpoint, tmp_path, kind):
    from safetensors.torch import load_file, save_file

    d, _ = copy
    ck = tmp_path / "ck"
    shutil.copytree(checkpoint, ck)
    state = load_file(str(ck / "model.safetensors"))
    meta = json.loads((ck / "model.json").read_text())
    if kind == "nan":
        state = {k: torch.full_like(v, float("nan")) for k, v in state.items()}
    elif kind == "integer":
        state = {k: v.to(torch.int32) for k, v in state.items()}
    else:
        meta["model"]["n_ids"] = "16" if kind == "n_ids_text" else -1
    save_file(state, str(ck / "model.safetensors"))
    (ck / "model.json").write_text(json.dumps(meta))
    word = {"nan": "NaN", "integer": "torch.int32", "n_ids_text": "n_ids", "n_ids_negative": "n_ids"}[kind]
    for argv in (["eval", "relations", "--checkpoints", ck, "--data", d, "--out", tmp_path / "r"],
                 ["run", "--model", ck, "--out", tmp_path / "run"]):
        _fails(capsys, argv, str(ck), word)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    seq = tmp_path_factory.mktemp("seq") / "s"
    assert main(["sample-sequence", str(seq)]) == 0
    return seq


@pytest.fixture
def seq(sequence, tmp_path):
    s = tmp_path / "s"
    shutil.copytree(sequence, s)
    return s


def _png_bomb(path, width=100_000, height=100_000):
    """A valid PNG signature and header claiming width x height pixels, with one tiny compressed row."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))


@pytest.mark.parametrize("case", ["nan_point", "nan_params", "huge_params", "camera_null", "camera_number",
                                  "nan_translation", "inf_depth_scale", "broken_png", "bomb", "fifo", "symlink"])
def test_bad_recordings_are_refused_before_any_frame_is_processed(capsys, seq, checkpoint, tmp_path, case):
    actions = json.loads((seq / "actions.json").read_text())
    camera = json.loads((seq / "camera.json").read_text())
    frame = seq / "color" / "000001.png"
    if case in ("nan_point", "nan_params", "huge_params"):
        key, value = {"nan_point": ("point", [float("nan")] * 3), "nan_params": ("params", [float("nan")] * 2),
                      "huge_params": ("params", [1e308, 1e308])}[case]
        actions[0][key] = value
        (seq / "actions.json").write_text(json.dumps(actions))
        word = "actions.json: action 0"
    elif case in ("camera_null", "camera_number"):
        (seq / "camera.json").write_text("null" if case == "camera_null" else "5")
        word = "camera.json: must be a JSON object"
    elif case in ("nan_translation", "inf_depth_scale"):
        if case == "nan_translation":
            camera["T_base_camera"][0][3] = float("nan")
        else:
            camera["depth_scale"] = float("inf")
        (seq / "camera.json").write_text(json.dumps(camera))
        word = "camera.json: intrinsics, depth_scale and T_base_camera must be finite"
    elif case == "broken_png":
        frame.write_bytes(frame.read_bytes()[:60])
        word = "000001.png: not a readable PNG"
    elif case == "bomb":
        _png_bomb(frame)
        word = "000001.png: not a readable PNG (DecompressionBombError"
    elif case == "fifo":
        frame.unlink()
        os.mkfifo(frame)
        word = "000001.png: not a regular file"
    else:
        outside = tmp_path / "elsewhere.png"
        shutil.copyfile(frame, outside)
        frame.unlink()
        frame.symlink_to(outside)
        word = "points outside the sequence folder"
    t0 = time.perf_counter()
    _fails(capsys, ["replay", "--sequence", seq, "--model", checkpoint, "--out", tmp_path / "out"], word)
    assert time.perf_counter() - t0 < 20  # no hang
    assert not (tmp_path / "out" / "frame_000.png").exists()  # checked before the first frame was processed


def test_filesystem_faults_are_named_before_any_work(capsys, tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    _fails(capsys, ["generate", "--out", a_file], "is a file")
    _fails(capsys, ["generate", "--out", a_file / "below"], "is a file")
    t0 = time.perf_counter()
    _fails(capsys, ["run", "--out", a_file], "is a file")
    assert time.perf_counter() - t0 < 5  # refused before the simulation
    _fails(capsys, ["generate", "--episodes", "99999999999999999999", "--out", tmp_path / "g"], "episodes must be")


@pytest.mark.parametrize("content", ["", "[1, 2]", "{\"seed\": 1}", "dir"])
def test_a_broken_manifest_is_named(capsys, copy, content):
    d, _ = copy
    manifest = d / "dataset.json"
    manifest.unlink()
    if content == "dir":
        manifest.mkdir()
    else:
        manifest.write_text(content)
    _fails(capsys, ["eval", "tracking", "--data", d, "--out", d / "t"], "dataset.json")


def test_a_killed_writers_leftovers_are_cleaned_and_the_rerun_resumes(copy):
    d, ep = copy
    stale = d / ".ep_000001.h5.999999999.tmp"  # no such process
    stale.write_bytes(b"half an episode")
    live = d / f".ep_000002.h5.{os.getpid()}.tmp"
    live.write_bytes(b"being written")
    before = ep.read_bytes()
    assert main(["generate", "--split", "test-distractors", "--episodes", "1", "--seed", "4", "--out", str(d)]) == 0
    assert not stale.exists() and live.exists() and ep.read_bytes() == before


def test_interrupt_is_a_message_not_a_traceback(capsys, monkeypatch, tmp_path):
    import rdmemory.data.generate as generate

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(generate, "generate", interrupted)
    assert main(["generate", "--out", str(tmp_path / "g")]) == 130
    assert "interrupted; what was written is kept" in capsys.readouterr().err


@pytest.mark.parametrize(("goal", "fault"), [
    ("left(#\uff12, #3)", "unknown object '#\uff12'"),  # a full-width digit is not an ID
    ("left(table, shelf)", "relates two environment segments"),
    ("left(a, b)" + " " * 9_000 + "x", "expected '&'"),
    ("x" * 20_000, "at most"),
])
def test_goal_faults(goal, fault):
    t0 = time.perf_counter()
    with pytest.raises(GoalError, match=fault):
        parse_goal(goal, {"a": 2, "b": 3, "table": 0, "shelf": 1}, {2, 3})
    assert time.perf_counter() - t0 < 0.5


def test_a_goal_typo_fails_before_the_set_up_is_simulated(capsys, tmp_path):
    t0 = time.perf_counter()
    _fails(capsys, ["run", "--goal", "lefft(obj_1, obj_0)", "--out", tmp_path / "r"], "unknown relation 'lefft'")
    assert time.perf_counter() - t0 < 10


NAMES = {"cup": 2, "mug": 3, "table": 0, "shelf": 1}


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("left(cup,mug)&!#*_ 0123456789xyzinsdeabov\t\n\uff12")), max_size=80))
def test_goal_parser_gives_a_goal_or_a_goal_error(text):
    try:
        goal = parse_goal(text, NAMES, {2, 3})
    except GoalError:
        return
    assert goal.literals and all(lit.a in NAMES.values() and lit.b in NAMES.values() for lit in goal.literals)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_dataset_reader_gives_an_episode_or_a_dataset_error(dataset, tmp_path, data):
    """Random bytes flipped anywhere in an episode file: read_episode returns an episode or raises DatasetError."""
    raw = bytearray((dataset / "ep_000000.h5").read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    path = tmp_path / "ep_000000.h5"
    path.write_bytes(bytes(raw))
    try:
        ep = read_episode(path)
    except DatasetError:
        return
    assert np.isfinite(ep.boxes).all() and all(0 <= a.segment < ep.n_segments for a in ep.actions)


def test_training_with_every_episode_held_out_names_the_fix(capsys, dataset, tmp_path):
    _fails(capsys, ["train", "--model", "nomemory", "--data", dataset, "--out", tmp_path / "run", "--epochs", "1",
                    "--val-fraction", "0.5"], "no episode left to train on", "--val-fraction")
