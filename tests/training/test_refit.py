import json
from pathlib import Path

import pytest
import torch

from rdmemory.data.generate import GenerateConfig, generate
from rdmemory.models.checkpoint import CheckpointError, export_checkpoint, load_checkpoint, save_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import SequenceDataset, collate, load_samples
from rdmemory.training.refit import (
    RefitConfig,
    dynamics_refit_loss,
    freeze_all_but,
    joint_refit_loss,
    refit,
    refit_loss,
    with_box_pairs,
)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("refit-data")
    generate(GenerateConfig(split="train", episodes=3, workers=1, seed=7, out=str(out)))
    return out


@pytest.fixture
def source(tmp_path, tiny_config):
    torch.manual_seed(0)
    return str(save_checkpoint(tmp_path / "source", RelationalDynamics(tiny_config("doom")).eval(), {"epoch": 3}))


def _batch(root, model):
    ds = SequenceDataset(load_samples(root, progress=False), model.cfg.n_ids, random_ids=False)
    return collate([ds[i] for i in range(len(ds))])


def _changed(before, after) -> set[str]:
    """The state-dict entries that differ between two models of one config."""
    old, new = before.state_dict(), after.state_dict()
    return {k for k in old if not torch.equal(old[k], new[k])}


def _refit_lowers(loss, cfg: RefitConfig, data) -> tuple[dict, dict, set[str]]:
    """Refit by ``cfg``; asserts that ``loss`` of the best checkpoint is below the source's on the whole dataset.
    Returns the refit's record, the best checkpoint's metadata and the state-dict entries the refit changed."""
    record = refit(cfg, progress=False)
    before, _ = load_checkpoint(cfg.init)
    after, meta = load_checkpoint(Path(cfg.out) / "best")
    batch = _batch(data, before)
    with torch.no_grad():
        assert float(loss(after, batch, None)) < float(loss(before, batch, None))
    return record, meta, _changed(before, after)


def test_refit_fits_the_relation_decoder_and_leaves_the_rest(tmp_path, tiny_dataset, source):
    cfg = RefitConfig(init=source, out=str(tmp_path / "refit"), data=str(tiny_dataset), epochs=6, batch_size=1,
                      lr=3e-3, val_fraction=0.0, device="cpu")
    record, meta, changed = _refit_lowers(refit_loss, cfg, tiny_dataset)
    assert changed and all(k.startswith("relation_decoder.") for k in changed)
    assert record["refit_of"] == source and meta["refit"]["of"] == source
    assert meta["refit"]["record"]["epoch"] == 3  # the trained model's own record travels with the refit
    exported = export_checkpoint(str(tmp_path / "refit"), tmp_path / "export")
    assert load_checkpoint(exported)[1]["refit"]["of"] == source


def test_dynamics_refit_fits_delta_l_and_leaves_the_states_and_decoders(tmp_path, tiny_dataset, source):
    cfg = RefitConfig(init=source, out=str(tmp_path / "refit"), data=str(tiny_dataset), epochs=4, batch_size=1,
                      lr=1e-3, val_fraction=0.0, device="cpu", parts="dynamics")
    _, _, changed = _refit_lowers(dynamics_refit_loss, cfg, tiny_dataset)
    assert changed and all(k.startswith(("dynamics.", "action_encoders.")) for k in changed)
    with pytest.raises(ValueError, match="parts must be one of"):
        RefitConfig(init=source, out="o", parts="encoder")
    with pytest.raises(ValueError, match="--parts relations only, not --parts dynamics"):
        RefitConfig(init=source, out="o", parts="dynamics", box_pairs=True)


def test_joint_refit_fits_d_r_and_delta_l_each_at_its_rate(tmp_path, tiny_dataset, source):
    model, _ = load_checkpoint(source)
    groups = freeze_all_but(model, "both")
    assert {g["part"]: g["lr"] for g in groups} == {"relations": 3e-3, "dynamics": 3e-4}
    assert {g["part"]: g["lr"] for g in freeze_all_but(model, "both", 1e-3)} == {"relations": 1e-3, "dynamics": 1e-3}
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith(("relation_decoder.", "dynamics.", "action_encoders.")) for n in trainable)
    cfg = RefitConfig(init=source, out=str(tmp_path / "refit"), data=str(tiny_dataset), epochs=4, batch_size=1,
                      val_fraction=0.0, device="cpu", parts="both")
    assert cfg.lr == 0  # each part its own rate
    _, meta, changed = _refit_lowers(joint_refit_loss, cfg, tiny_dataset)
    assert {k.split(".")[0] for k in changed} == {"relation_decoder", "dynamics", "action_encoders"}
    assert meta["refit"]["parts"] == "both"
    record = json.loads((tmp_path / "refit" / "last" / "train_state.json").read_text())
    assert record["part_lr"] == {"relations": 3e-3, "dynamics": 3e-4}  # lr 0 in the config: the rates are here
    resumed = refit(RefitConfig(**{**cfg.__dict__, "resume": True, "epochs": 5}), progress=False)
    assert [e["epoch"] for e in resumed["epochs"]] == [1, 2, 3, 4, 5]
    with pytest.raises(ValueError, match="--parts relations only, not --parts both"):
        RefitConfig(init=source, out="o", parts="both", box_pairs=True)


def test_refit_resumes_and_refuses_other_options(tmp_path, tiny_dataset, source):
    cfg = RefitConfig(init=source, out=str(tmp_path / "refit"), data=str(tiny_dataset), epochs=1, batch_size=2,
                      device="cpu")
    refit(cfg, progress=False)
    with pytest.raises(ValueError, match="already holds a refit"):
        refit(cfg, progress=False)
    with pytest.raises(ValueError, match="lr: 0.003 -> 0.01"):  # refused before any data are read
        refit(RefitConfig(**{**cfg.__dict__, "resume": True, "epochs": 2, "lr": 1e-2,
                             "extra_data": (str(tmp_path / "missing"),)}), progress=False)
    record = refit(RefitConfig(**{**cfg.__dict__, "resume": True, "epochs": 2}), progress=False)
    assert record["next_epoch"] == 2 and [e["epoch"] for e in record["epochs"]] == [1, 2]
    state = json.loads((tmp_path / "refit" / "last" / "train_state.json").read_text())
    assert state["train_config"]["epochs"] == 2


def test_refit_names_a_bad_model_before_reading_data(tmp_path):
    with pytest.raises(CheckpointError, match="not a checkpoint"):
        refit(RefitConfig(init=str(tmp_path), out=str(tmp_path / "o"), data=str(tmp_path / "missing")),
              progress=False)
    with pytest.raises(ValueError, match="lr must be > 0"):
        RefitConfig(init="a", out="b", lr=-1.0)
    # lr 0 is the part's own rate: D_r's ten times the training's, delta_l's the training's
    assert RefitConfig(init="a", out="b").lr == 3e-3
    assert RefitConfig(init="a", out="b", parts="dynamics").lr == 3e-4


def test_box_pairs_refit_starts_from_the_trained_predictions_and_learns_the_geometry(tmp_path, tiny_dataset, source):
    before, _ = load_checkpoint(source)
    converted = with_box_pairs(before)
    assert converted.cfg.box_pairs and converted.cfg.box_state
    batch = _batch(tiny_dataset, before)
    with torch.no_grad():  # the new branch starts at zero: the same relations on the same states
        old = rollout_sequence(before, batch)["states"]
        new = rollout_sequence(converted, batch)["states"]
        assert torch.allclose(before.relation_decoder(old), converted.relation_decoder(new), atol=1e-4)
    cfg = RefitConfig(init=source, out=str(tmp_path / "refit"), data=str(tiny_dataset), epochs=6, batch_size=1,
                      lr=3e-3, val_fraction=0.0, device="cpu", box_pairs=True)
    refit(cfg, progress=False)
    after, _ = load_checkpoint(tmp_path / "refit" / "best")
    assert after.cfg.box_pairs
    assert any(p.abs().sum() > 0 for p in after.relation_decoder.geometry.mlp[-1].parameters())
    with torch.no_grad():
        assert float(refit_loss(after, batch, None)) < float(refit_loss(converted, batch, None))


def test_geometry_alone_refit_drops_the_latent_mlp(tmp_path, tiny_dataset, source):
    before, _ = load_checkpoint(source)
    alone = with_box_pairs(before, latents=False)
    assert alone.relation_decoder.mlp is None and not alone.cfg.relation_latents
    with pytest.raises(ValueError, match="pass --box-pairs too"):
        RefitConfig(init=source, out=str(tmp_path / "r"), relation_latents=False)
    refit(RefitConfig(init=source, out=str(tmp_path / "refit"), data=str(tiny_dataset), epochs=2, batch_size=1,
                      val_fraction=0.0, device="cpu", box_pairs=True, relation_latents=False), progress=False)
    after, _ = load_checkpoint(tmp_path / "refit" / "best")
    assert after.relation_decoder.mlp is None
    x = torch.randn(1, 3, after.cfg.state_dim)
    assert after.relation_decoder(x).shape == (1, 3, 3, 9)


@pytest.mark.parametrize("parts", ["relations", "dynamics"])
def test_refit_rolls_out_its_share_of_batches_with_the_planners_memory(tmp_path, tiny_dataset, source, monkeypatch,
                                                                       parts):
    import rdmemory.training.refit as refit_module

    with pytest.raises(ValueError, match="follow_share must be in"):
        RefitConfig(init=source, out=str(tmp_path / "r"), follow_share=1.5)
    seen = []
    real = refit_module.rollout_sequence

    def spy(model, batch, **kw):
        seen.append(kw["follow_containers"] and kw["follow_placements"])
        return real(model, batch, **kw)

    monkeypatch.setattr(refit_module, "rollout_sequence", spy)
    refit(RefitConfig(init=source, out=str(tmp_path / "all"), data=str(tiny_dataset), epochs=1, batch_size=1,
                      val_fraction=0.0, device="cpu", follow_share=1.0, parts=parts), progress=False)
    assert seen and all(seen)
    seen.clear()
    refit(RefitConfig(init=source, out=str(tmp_path / "none"), data=str(tiny_dataset), epochs=1, batch_size=1,
                      val_fraction=0.0, device="cpu", parts=parts), progress=False)
    assert seen and not any(seen)
