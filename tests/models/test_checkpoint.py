import json

import numpy as np
import pytest
import torch

from rdmemory.models.checkpoint import CheckpointError, export_checkpoint, load_checkpoint, save_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import SequenceDataset, collate


@pytest.mark.parametrize("relative", [False, True])
def test_round_trip_reproduces_outputs_exactly(tmp_path, tiny_config, hidden_sample, relative):
    from dataclasses import replace

    torch.manual_seed(0)
    model = RelationalDynamics(replace(tiny_config("loom"), relative_action=relative)).eval()
    save_checkpoint(tmp_path / "ck", model, {"epoch": 3})
    loaded, record = load_checkpoint(tmp_path / "ck")
    assert record == {"epoch": 3} and loaded.cfg == model.cfg
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    with torch.no_grad():
        a, b = rollout_sequence(model, batch), rollout_sequence(loaded, batch)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert not list(tmp_path.glob("ck/*.tmp"))  # written atomically


def test_mismatched_config_names_the_tensor(tmp_path, tiny_config):
    save_checkpoint(tmp_path / "ck", RelationalDynamics(tiny_config("doom")))
    meta = json.loads((tmp_path / "ck" / "model.json").read_text())
    meta["model"]["decoder_hidden"] = 48
    (tmp_path / "ck" / "model.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="pose_decoder.*shape"):
        load_checkpoint(tmp_path / "ck")


def test_baseline_weights_do_not_load_as_doom(tmp_path, tiny_config):
    save_checkpoint(tmp_path / "ck", RelationalDynamics(tiny_config("baseline")))
    meta = json.loads((tmp_path / "ck" / "model.json").read_text())
    meta["model"]["memory"] = "doom"
    (tmp_path / "ck" / "model.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="unexpected.*history"):
        load_checkpoint(tmp_path / "ck")


def test_missing_and_corrupt_files_are_named(tmp_path, tiny_config):
    with pytest.raises(CheckpointError, match="model.json missing"):
        load_checkpoint(tmp_path)
    save_checkpoint(tmp_path / "ck", RelationalDynamics(tiny_config("doom")))
    (tmp_path / "ck" / "model.safetensors").write_bytes(np.zeros(10, np.uint8).tobytes())
    with pytest.raises(CheckpointError, match="model.safetensors"):
        load_checkpoint(tmp_path / "ck")
    (tmp_path / "ck" / "model.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(tmp_path / "ck")


def test_half_export_is_smaller_and_close(tmp_path, tiny_config, hidden_sample):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom")).eval()
    save_checkpoint(tmp_path / "run" / "best", model, {"epoch": 7})
    out = export_checkpoint(str(tmp_path / "run"), tmp_path / "shipped")
    full = (tmp_path / "run" / "best" / "model.safetensors").stat().st_size
    assert (out / "model.safetensors").stat().st_size < 0.6 * full
    loaded, record = load_checkpoint(out)
    assert record["epoch"] == 7 and record["float16"] and record["exported_from"].endswith("best")
    assert all(p.dtype == torch.float32 for p in loaded.parameters())  # cast back on load
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    with torch.no_grad():
        a, b = rollout_sequence(model, batch), rollout_sequence(loaded, batch)
    for k in a:
        assert torch.allclose(a[k], b[k], atol=2e-2, rtol=2e-2), k


def test_weights_are_as_readable_as_the_config(tmp_path, tiny_config):
    import os
    import stat

    from rdmemory.models.checkpoint import save_checkpoint
    from rdmemory.models.relational import RelationalDynamics

    old = os.umask(0o022)
    try:
        d = save_checkpoint(tmp_path / "ck", RelationalDynamics(tiny_config("doom")))
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in d.iterdir()}
    assert modes["model.safetensors"] == modes["model.json"] == 0o644  # others can read a shipped model


def test_checkpoint_problem_names_a_missing_folder_a_folder_without_config_and_the_repositorys_copy(
        tmp_path, monkeypatch, tiny_checkpoint):
    from rdmemory.models.checkpoint import checkpoint_problem

    assert checkpoint_problem(tiny_checkpoint) is None
    assert checkpoint_problem(tmp_path / "nope") == f"{tmp_path / 'nope'}: no such directory"
    assert "not a checkpoint (model.json missing)" in checkpoint_problem(tmp_path)
    monkeypatch.chdir(tmp_path)  # the shipped checkpoints/doom, asked for from elsewhere
    assert "this repository's is" in checkpoint_problem("checkpoints/doom")
    with pytest.raises(CheckpointError, match="no such directory"):
        load_checkpoint(tmp_path / "nope")
