from dataclasses import replace

import numpy as np
import pytest
import torch

from rdmemory.data.generate import GenerateConfig, generate
from rdmemory.data.schema import DatasetError
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import CACHE_NAME, SequenceDataset, collate, load_samples, rotated, shifted
from rdmemory.training.loss import DecodeWeights, latent_rollout_loss, pose_error, relation_pos_weight, sequence_loss
from rdmemory.training.train import COSINE_FLOOR, WARMUP_STEPS, TrainConfig, learning_rate, train
from rdmemory.vocabulary import Skill


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    generate(GenerateConfig(split="train", episodes=3, workers=1, seed=5, out=str(out)))
    return out


def test_samples_match_the_episodes(tiny_dataset):
    samples = load_samples(tiny_dataset, progress=False)
    assert len(samples) == 3
    for s in samples:
        f, n = s.observed.shape
        assert s.points.shape == (f, n, 128, 3) and s.relations.shape == (f, n, n, 9)
        assert s.skill.shape == (f - 1,) and s.env[0]  # segment 0 is the table
        # Unobserved segments carry no points.
        assert not s.points[~s.observed].any()
    again = load_samples(tiny_dataset, progress=False)  # from the cache
    np.testing.assert_array_equal(again[0].points, samples[0].points)
    assert (tiny_dataset / CACHE_NAME).exists()
    boxes = read_episode(list_episodes(tiny_dataset)[0]).boxes
    np.testing.assert_allclose(samples[0].size, (boxes[:, :, 1] - boxes[:, :, 0]) / 2)  # half-sizes for the box loss


def test_random_ids_are_distinct_and_in_range(synthetic_sample):
    ds = SequenceDataset([synthetic_sample(np.ones((2, 5), bool))], n_ids=8, random_ids=True)
    draws = []
    for epoch in range(20):
        ds.set_key(0, epoch)
        draws.append(ds[0][1])
        np.testing.assert_array_equal(ds[0][1], draws[-1])  # an access's draw depends on its key alone
    assert all(len(set(d)) == 5 and max(d) < 8 for d in draws)
    assert len({tuple(d) for d in draws}) > 1


@pytest.mark.parametrize("memory, relative, box", [("doom", False, False), ("loom", False, False),
                                                   ("baseline", False, False), ("nomemory", False, False),
                                                   ("doom", True, False), ("loom", False, True)])
def test_a_few_steps_reduce_the_loss(tiny_dataset, tiny_config, memory, relative, box):
    from dataclasses import replace

    torch.manual_seed(0)
    model = RelationalDynamics(replace(tiny_config(memory), relative_action=relative, box_relations=box))
    ds = SequenceDataset(load_samples(tiny_dataset, progress=False), 8, random_ids=False)
    batch = collate([ds[i] for i in range(len(ds))])
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first, _ = sequence_loss(model, batch)
    for _ in range(15):
        loss, parts = sequence_loss(model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert set(parts) == {"L_c", "L_ls", "L_d"}
    assert float(loss.detach()) < 0.7 * float(first.detach())


def test_train_writes_checkpoints_and_resumes(tiny_dataset, tiny_config, tmp_path):
    cfg = TrainConfig(model="loom", data=str(tiny_dataset), out=str(tmp_path / "run"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3)
    rec = train(cfg, tiny_config("loom"), progress=False)
    assert rec["next_epoch"] == 1 and len(rec["epochs"]) == 1
    for d in ("last", "best"):
        assert (tmp_path / "run" / d / "model.safetensors").exists()
    assert list((tmp_path / "run" / "tb").glob("events.*"))
    with pytest.raises(ValueError, match="--resume"):
        train(cfg, tiny_config("loom"), progress=False)
    other = TrainConfig(**{**cfg.__dict__, "epochs": 2, "resume": True, "grad_clip": 5.0,
                           "extra_data": (str(tmp_path / "missing"),)})
    with pytest.raises(ValueError, match=r"other training options than the run's: .*grad_clip: 100.0 -> 5.0"):
        train(other, tiny_config("loom"), progress=False)
    resumed = TrainConfig(**{**cfg.__dict__, "epochs": 2, "resume": True})
    rec2 = train(resumed, tiny_config("loom"), progress=False)
    assert rec2["next_epoch"] == 2 and [e["epoch"] for e in rec2["epochs"]] == [1, 2]
    assert rec2["train_config"]["epochs"] == 2  # the record says what was trained
    with pytest.raises(ValueError, match=r"model config differs .* in relation_layers: 1 -> 2"):
        train(TrainConfig(**{**resumed.__dict__, "epochs": 3}), replace(tiny_config("loom"), relation_layers=2),
              progress=False)


@pytest.mark.parametrize("ema", [0.0, 0.9])
def test_a_run_stopped_within_an_epoch_resumes_to_the_uninterrupted_weights(tiny_dataset, tiny_config, tmp_path,
                                                                             monkeypatch, ema):
    import rdmemory.training.train as train_module
    from rdmemory.models.checkpoint import load_checkpoint

    cfg = TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "whole"), epochs=2, batch_size=1,
                      val_fraction=0.0, lr=1e-3, checkpoint_every=1, ema=ema)
    train(cfg, tiny_config("doom"), progress=False)

    class Stopped(Exception):
        pass

    saved = train_module.save_optimizer

    def stop_after_a_step_checkpoint(path, opt, state):
        saved(path, opt, state)
        if state.get("next_epoch") == 1 and state.get("next_step") == 2:
            raise Stopped

    monkeypatch.setattr(train_module, "save_optimizer", stop_after_a_step_checkpoint)
    cut = TrainConfig(**{**cfg.__dict__, "out": str(tmp_path / "cut")})
    with pytest.raises(Stopped):
        train(cut, tiny_config("doom"), progress=False)
    monkeypatch.setattr(train_module, "save_optimizer", saved)
    rec = train(TrainConfig(**{**cut.__dict__, "resume": True}), tiny_config("doom"), progress=False)
    assert rec["next_epoch"] == 2 and "next_step" not in rec and [e["epoch"] for e in rec["epochs"]] == [1, 2]
    for part in ("last", "last/ema", "best") if ema else ("last",):  # the average too continues where it stopped
        whole = load_checkpoint(tmp_path / "whole" / part)[0].state_dict()
        resumed = load_checkpoint(tmp_path / "cut" / part)[0].state_dict()
        for name, tensor in whole.items():
            torch.testing.assert_close(resumed[name], tensor, msg=f"{part}: {name}")


def test_with_ema_validation_and_best_read_the_weights_average(tiny_dataset, tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint
    from rdmemory.training.train import split_train_val, validation_loss

    cfg = TrainConfig(model="loom", data=str(tiny_dataset), out=str(tmp_path / "run"), epochs=1, batch_size=1,
                      val_fraction=0.34, lr=1e-3, ema=0.5)
    rec = train(cfg, tiny_config("loom"), progress=False)
    raw = load_checkpoint(tmp_path / "run" / "last")[0]
    average = load_checkpoint(tmp_path / "run" / "last" / "ema")[0]
    best = load_checkpoint(tmp_path / "run" / "best")[0]
    assert rec["ema_updates"] == 2  # two training episodes, one per step
    name = next(iter(raw.state_dict()))
    assert not torch.equal(raw.state_dict()[name], average.state_dict()[name])
    torch.testing.assert_close(best.state_dict()[name], average.state_dict()[name])
    held = split_train_val(3, cfg.val_fraction, cfg.seed)[1]
    val = SequenceDataset([load_samples(tiny_dataset, progress=False)[i] for i in held], 8, random_ids=False)
    loader = torch.utils.data.DataLoader(val, batch_size=1, collate_fn=collate)
    assert validation_loss(average, loader, torch.device("cpu"), DecodeWeights(
        100.0, torch.tensor(rec["relation_pos_weight"]))) == pytest.approx(rec["epochs"][0]["val_loss"], rel=1e-5)
    with pytest.raises(ValueError, match="ema must be a decay in \\[0, 1\\).*got 1.0"):
        TrainConfig(ema=1.0)


def test_nan_points_are_refused_naming_the_file_and_field(tiny_dataset, tmp_path):
    import shutil

    import h5py

    bad = tmp_path / "bad"
    shutil.copytree(tiny_dataset, bad)
    (bad / CACHE_NAME).unlink(missing_ok=True)
    with h5py.File(bad / "ep_000001.h5", "r+") as f:
        pts = f["points"][...]
        pts[:] = np.nan
        f["points"][...] = pts
    with pytest.raises(DatasetError, match="ep_000001.h5: field 'points' holds a non-finite"):
        load_samples(bad, progress=False)


def test_relation_weights_follow_label_frequency():
    r = np.zeros((2, 3, 3, 9), dtype=bool)  # 2 frames x 6 ordered pairs = 12 labels per relation
    r[:, 0, 1, 0] = True  # relation 0: 2 of 12 -> sqrt(10 / 2)
    r[:, 0, 1, 1] = r[:, 1, 0, 1] = r[:, 0, 2, 1] = True  # relation 1: 6 of 12 -> 1
    r[:, 2, 2, 2] = True  # the diagonal does not count: relation 2 never holds -> cap
    w = relation_pos_weight([r], cap=4.0)
    assert w[0] == pytest.approx(np.sqrt(5.0)) and w[1] == pytest.approx(1.0) and w[2] == pytest.approx(4.0)


def test_pair_kind_weights_count_the_pairs_with_the_environment_apart():
    r = np.zeros((1, 4, 4, 9), dtype=bool)  # segment 0 the table: 6 pairs with it, 6 of two objects
    r[0, 1:, 0, 6] = r[0, 0, 1:, 6] = True  # contact: every pair with the table
    r[0, 1, 2, 6] = True  # and 1 of the 6 object pairs
    env = np.array([True, False, False, False])
    w = relation_pos_weight([r], env=[env])
    assert w.shape == (2, 9)
    assert w[0, 6] == pytest.approx(np.sqrt(5.0)) and w[1, 6] == pytest.approx(1.0)
    assert relation_pos_weight([r])[6] == pytest.approx(1.0)  # 7 of 12 pairs together: the object pair unweighed


def test_pair_kind_weights_at_least_pooled_only_ever_raise_a_weight():
    r = np.zeros((1, 4, 4, 9), dtype=bool)  # segment 0 the table: 6 pairs with it, 6 of two objects
    r[0, 1:, 0, 6] = r[0, 0, 1:, 6] = True  # contact: every pair with the table, 1 of the 6 object pairs
    r[0, 1, 2, 6] = True
    r[0, 1, 2, 8] = r[0, 2, 3, 8] = True  # inside: 2 of the 6 object pairs, 2 of all 12
    env = np.array([True, False, False, False])
    split = relation_pos_weight([r], env=[env])
    floored = relation_pos_weight([r], env=[env], at_least_pooled=True)
    pooled = relation_pos_weight([r])
    assert split[0, 8] == pytest.approx(np.sqrt(2.0)) and pooled[8] == pytest.approx(np.sqrt(5.0))
    assert floored[0, 8] == pytest.approx(np.sqrt(5.0))  # inside keeps its pooled weight
    assert floored[0, 6] == pytest.approx(np.sqrt(5.0))  # the contact of two objects still weighs its own
    assert torch.all(floored >= pooled) and torch.all(floored >= split)
    with pytest.raises(ValueError, match="needs env"):
        relation_pos_weight([r], at_least_pooled=True)


def test_the_pair_kind_weight_weighs_an_object_pairs_positive_by_its_own_kind():
    from rdmemory.training.loss import relation_loss

    logits = torch.zeros(1, 3, 3, 9)
    rel = torch.zeros(1, 3, 3, 9)
    rel[0, 1, 2, 6] = 1.0  # one positive between two objects
    present, env = torch.ones(1, 3, dtype=torch.bool), torch.tensor([[1.0, 0.0, 0.0]])
    w = torch.ones(2, 9)
    base = relation_loss(logits, rel, present, w, env=env)
    w[0, 6] = 3.0  # object pairs' contact weighs 3: the one positive's term triples
    heavier = relation_loss(logits, rel, present, w, env=env)
    term = float(torch.nn.functional.softplus(torch.tensor(0.0))) / (6 * 9)  # -log sigmoid(0), mean over 6 pairs
    assert float(heavier - base) == pytest.approx(2 * term, rel=1e-5)
    w2 = torch.ones(2, 9)
    w2[1, 6] = 3.0  # the table's pairs' weight leaves it alone
    assert float(relation_loss(logits, rel, present, w2, env=env)) == pytest.approx(float(base))
    with pytest.raises(ValueError, match="environment flags"):
        relation_loss(logits, rel, present, w)


def test_weighted_training_records_its_weights(tiny_dataset, tiny_config, tmp_path):
    cfg = TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "run"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3, relation_weighting="sqrt")
    rec = train(cfg, tiny_config("doom"), progress=False)
    assert len(rec["relation_pos_weight"]) == 9 and all(1.0 <= w <= 10.0 for w in rec["relation_pos_weight"])
    pairs = train(replace(cfg, out=str(tmp_path / "pairs"), relation_weighting="sqrt-pairs"), tiny_config("doom"),
                  progress=False)
    assert np.array(pairs["relation_pos_weight"]).shape == (2, 9)
    floored = train(replace(cfg, out=str(tmp_path / "max"), relation_weighting="sqrt-pairs-max"), tiny_config("doom"),
                    progress=False)
    assert np.all(np.array(floored["relation_pos_weight"]) >= np.array(rec["relation_pos_weight"]) - 1e-3)


@pytest.mark.parametrize("kwargs, msg", [({"model": "rnn"}, "model"), ({"epochs": 0}, "epochs"),
                                         ({"lr": 0.0}, "lr"), ({"device": "tpu"}, "device"),
                                         ({"relation_weighting": "log"}, "relation_weighting"),
                                         ({"lr_schedule": "step"}, "lr_schedule"), ({"grad_clip": -1.0}, "grad_clip"),
                                         ({"shift": 1.0}, "shift"), ({"rotate": 1.5}, "rotate"),
                                         ({"relation_layers": 0}, "relation_layers"),
                                         ({"layers": 0}, "layers"), ({"ff": 0}, "ff"),
                                         ({"pointconv": "huge"}, "pointconv"),
                                         ({"checkpoint_every": -1}, "checkpoint_every"),
                                         ({"pose_huber": -0.05}, "pose_huber"),
                                         ({"actor_weight": 0.5}, "actor_weight"),
                                         ({"model": "loom", "predicted_displacement": True},
                                          "predicted_displacement")])
def test_config_errors_name_the_field(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        TrainConfig(**kwargs)


def test_capacity_options_size_the_trained_model(tiny_dataset, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint

    cfg = TrainConfig(model="loom", data=str(tiny_dataset), out=str(tmp_path / "run"), epochs=1, batch_size=2,
                      val_fraction=0.34, layers=1, ff=64, pointconv="reference")
    train(cfg, progress=False)
    model, _ = load_checkpoint(tmp_path / "run" / "last")
    assert (model.cfg.layers, model.cfg.ff) == (1, 64)
    assert model.cfg.pointconv.centres == (128, 64) and model.cfg.pointconv.weight_channels == 16
    assert len(model.encoder.tf.layers) == 1 and model.encoder.tf.layers[0].linear1.out_features == 64


def test_fine_tuning_starts_from_the_init_weights_and_adds_the_extra_data(tiny_dataset, tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint

    base = TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "base"), epochs=1, batch_size=2,
                       val_fraction=0.34, lr=1e-3)
    train(base, tiny_config("doom"), progress=False)
    tuned = TrainConfig(model="doom", data=str(tiny_dataset), extra_data=(str(tiny_dataset),),
                        init=str(tmp_path / "base"), out=str(tmp_path / "tuned"), epochs=1, batch_size=2,
                        val_fraction=0.34, lr=1e-12)
    rec = train(tuned, tiny_config("doom"), progress=False)
    assert rec["episodes"] == 6 and rec["data"] == [str(tiny_dataset)] * 2
    before = load_checkpoint(tmp_path / "base" / "best")[0].state_dict()  # a run directory starts from best/
    after = load_checkpoint(tmp_path / "tuned" / "last")[0].state_dict()
    for k in before:  # lr 1e-12: the weights are still the init's, not a fresh random draw
        torch.testing.assert_close(after[k], before[k], atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match=r"--init .*base.* in ff: \d+ -> 32"):  # another size: nothing to carry over
        train(TrainConfig(**{**tuned.__dict__, "out": str(tmp_path / "x")}), replace(tiny_config("doom"), ff=32),
              progress=False)


def test_a_baseline_can_start_from_a_doom_checkpoint(tiny_dataset, tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint

    train(TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "doom"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3), tiny_config("doom"), progress=False)
    rec = train(TrainConfig(model="baseline", data=str(tiny_dataset), init=str(tmp_path / "doom"),
                            out=str(tmp_path / "base"), epochs=1, batch_size=2, val_fraction=0.34, lr=1e-12),
                tiny_config("baseline"), progress=False)
    doom = load_checkpoint(tmp_path / "doom" / "best")[0].state_dict()
    base = load_checkpoint(tmp_path / "base" / "last")[0].state_dict()
    assert rec["init"]["fresh"] == sorted(k for k in base if k.startswith("history."))
    assert rec["init"]["fresh"] and set(doom) == set(base) - set(rec["init"]["fresh"])
    assert load_checkpoint(tmp_path / "base" / "best")[1]["init"] == rec["init"]  # exports keep it too
    for k in doom:
        torch.testing.assert_close(base[k], doom[k], atol=1e-6, rtol=0)


def test_a_model_can_grow_the_relative_action_embedding_from_a_checkpoint(tiny_dataset, tiny_config, tmp_path,
                                                                           hidden_sample):
    from rdmemory.models.checkpoint import load_checkpoint

    train(TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "doom"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3), tiny_config("doom"), progress=False)
    grown_cfg = replace(tiny_config("doom"), relative_action=True)
    rec = train(TrainConfig(model="doom", data=str(tiny_dataset), init=str(tmp_path / "doom"),
                            out=str(tmp_path / "grown"), epochs=1, batch_size=2, val_fraction=0.34, lr=1e-12,
                            relative_action=True), grown_cfg, progress=False)
    assert rec["init"]["fresh"] and all(k.startswith("relative_action.") for k in rec["init"]["fresh"])
    source = load_checkpoint(tmp_path / "doom" / "best")[0]
    grown = load_checkpoint(tmp_path / "grown" / "last")[0]
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    # The embedding starts at zero: the grown model predicts what its checkpoint does.
    torch.testing.assert_close(sequence_loss(grown, batch)[0], sequence_loss(source, batch)[0], atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="relative_action: True -> False"):  # it is not dropped again
        train(TrainConfig(model="doom", data=str(tiny_dataset), init=str(tmp_path / "grown"),
                          out=str(tmp_path / "x"), epochs=1, batch_size=2, val_fraction=0.34), tiny_config("doom"),
              progress=False)
    # A checkpoint without the gated delta_l (every one shipped so far) is not silently grown one: the error says
    # which flag keeps it as it is.
    with pytest.raises(ValueError, match="gated_dynamics: False -> True.*--no-gated-dynamics"):
        train(TrainConfig(model="doom", data=str(tiny_dataset), init=str(tmp_path / "doom"),
                          out=str(tmp_path / "y"), epochs=1, batch_size=2, val_fraction=0.34),
              replace(tiny_config("doom"), gated_dynamics=True), progress=False)


def test_a_model_can_grow_the_push_target_from_a_checkpoint(tiny_dataset, tiny_config, tmp_path, hidden_sample):
    from rdmemory.models.checkpoint import load_checkpoint

    train(TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "doom"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3), tiny_config("doom"), progress=False)
    rec = train(TrainConfig(model="doom", data=str(tiny_dataset), init=str(tmp_path / "doom"),
                            out=str(tmp_path / "grown"), epochs=1, batch_size=2, val_fraction=0.34, lr=1e-12,
                            push_target=True), replace(tiny_config("doom"), push_target=True), progress=False)
    assert rec["init"]["fresh"] == []  # every tensor comes from the checkpoint, the push encoder's first one grown
    source = load_checkpoint(tmp_path / "doom" / "best")[0]
    grown = load_checkpoint(tmp_path / "grown" / "last")[0]
    assert grown.action_encoders[0].mlp[0].weight.shape[1] == source.action_encoders[0].mlp[0].weight.shape[1] + 2
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    # The new inputs' weights start at zero: the grown model predicts what its checkpoint does.
    torch.testing.assert_close(sequence_loss(grown, batch)[0], sequence_loss(source, batch)[0], atol=1e-4, rtol=0)


def test_a_model_can_grow_the_actor_token_from_a_checkpoint(tiny_dataset, tiny_config, tmp_path, hidden_sample):
    from rdmemory.models.checkpoint import load_checkpoint

    train(TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "doom"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3), tiny_config("doom"), progress=False)
    rec = train(TrainConfig(model="doom", data=str(tiny_dataset), init=str(tmp_path / "doom"),
                            out=str(tmp_path / "grown"), epochs=1, batch_size=2, val_fraction=0.34, lr=1e-12,
                            actor_token=True), replace(tiny_config("doom"), actor_token=True), progress=False)
    assert rec["init"]["fresh"] == ["actor"]
    source = load_checkpoint(tmp_path / "doom" / "best")[0]
    grown = load_checkpoint(tmp_path / "grown" / "last")[0]
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    # The vectors start at zero: the grown model predicts what its checkpoint does.
    torch.testing.assert_close(sequence_loss(grown, batch)[0], sequence_loss(source, batch)[0], atol=1e-4, rtol=0)


def test_doom_can_train_on_its_own_predicted_displacement(tiny_config, hidden_sample):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom"))
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    true_l, _ = sequence_loss(model, batch)
    pred_l, _ = sequence_loss(model, batch, predicted_displacement=True)
    # Segment 2 moves while hidden: its remembered cloud lands elsewhere, so the state and the loss differ.
    assert abs(true_l.item() - pred_l.item()) > 1e-4
    loom = RelationalDynamics(tiny_config("loom"))  # no clouds to move: the flag changes nothing
    torch.testing.assert_close(sequence_loss(loom, batch)[0],
                               sequence_loss(loom, batch, predicted_displacement=True)[0])


def test_the_huber_pose_error_is_squared_near_and_linear_far():
    target = torch.zeros(3, 3)
    pred = torch.tensor([[0.03, 0.0, 0.0], [0.05, 0.0, 0.0], [0.75, 0.0, -0.05]])
    torch.testing.assert_close(pose_error(pred, target), torch.tensor([0.0009, 0.0025, 0.565]))
    huber = pose_error(pred, target, huber=0.05)
    # Up to 5 cm the two agree; a 75 cm miss (an object fallen off the table) costs 0.07, not 0.56.
    torch.testing.assert_close(huber[:2], torch.tensor([0.0009, 0.0025]))
    torch.testing.assert_close(huber[2], torch.tensor(0.05 * (2 * 0.75 - 0.05) + 0.0025))


def test_a_huber_pose_loss_is_lower_where_the_pose_misses_far(tiny_config, hidden_sample):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom"))
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    batch["pose"] = batch["pose"] + 1.0  # every pose 1.7 m off: past any small threshold
    plain, _ = sequence_loss(model, batch)
    huber, _ = sequence_loss(model, batch, DecodeWeights(pose_huber=0.05))
    assert huber.item() < 0.2 * plain.item()
    never_past = sequence_loss(model, batch, DecodeWeights(pose_huber=10.0))[0]
    torch.testing.assert_close(never_past, plain)  # no error reaches 10 m: the squared error


def test_the_actor_weight_counts_the_acted_on_slot_more_in_l_d(tiny_config, hidden_sample):
    from rdmemory.models.memory import rollout_sequence

    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom"))
    batch = collate([SequenceDataset([hidden_sample], 8, random_ids=False)[0]])
    roll = rollout_sequence(model, batch, true_displacement=True)
    states, present = roll["states"][:, :2], roll["present"][:, :2]  # one step: frame 0 -> 1
    actor = int(batch["actor"][0, 0])
    assert actor != 0  # slot 0 is never acted on in the synthetic sample

    def l_d(pose: torch.Tensor, w: float) -> float:
        return latent_rollout_loss(model, {**batch, "pose": pose}, states, present, DecodeWeights(actor_weight=w))[1]

    torch.testing.assert_close(l_d(batch["pose"], 1.0), latent_rollout_loss(model, batch, states, present)[1])
    for slot, heavier in ((actor, True), (0, False)):
        off = batch["pose"].clone()
        off[0, 1, slot] += 0.5  # this slot's target 50 cm off at frame 1
        # what the offset adds to L_d: the slot's share of the pose mean, larger when the slot weighs more
        added = {w: abs(l_d(off, w) - l_d(batch["pose"], w)) for w in (1.0, 4.0)}
        assert (added[4.0] > added[1.0]) == heavier


def test_cosine_schedule_warms_up_peaks_and_decays_to_its_floor():
    const = TrainConfig(lr=1e-3, lr_schedule="constant")
    assert learning_rate(const, 0, 1000) == learning_rate(const, 999, 1000) == 1e-3
    cos = TrainConfig(lr=1e-3, lr_schedule="cosine")
    total = 10 * WARMUP_STEPS
    lrs = [learning_rate(cos, k, total) for k in range(total)]
    assert lrs[0] == pytest.approx(1e-3 / WARMUP_STEPS, rel=0.05)  # warm-up starts near zero
    assert max(lrs) == pytest.approx(1e-3, rel=0.03)  # the decay runs during the warm-up too
    after = lrs[WARMUP_STEPS:]
    assert all(a >= b for a, b in zip(after[:-1], after[1:], strict=True))  # then only decays
    assert lrs[-1] == pytest.approx(COSINE_FLOOR * 1e-3)
    short = [learning_rate(cos, k, 20) for k in range(20)]  # a short run warms up over a tenth of its steps
    assert short[1] == pytest.approx(1e-3, rel=0.02) and short[-1] == pytest.approx(COSINE_FLOOR * 1e-3)


def test_shift_moves_clouds_poses_and_absolute_targets_but_not_relations(synthetic_sample):
    s = synthetic_sample(np.array([[True, True, False], [True, False, True]]))
    s.skill[:] = Skill.PICK_AND_PLACE
    s.theta[:] = [0.5, 0.1, 0.2]
    d = np.array([0.03, -0.05])
    t = shifted(s, d)
    obs = s.observed
    np.testing.assert_allclose(t.points[obs] - s.points[obs].astype(np.float32), np.broadcast_to([0.03, -0.05, 0.0],
                               t.points[obs].shape), atol=1e-3)  # float16 clouds
    assert not t.points[~obs].any()  # unobserved slots stay empty
    np.testing.assert_allclose(t.pose - s.pose, np.broadcast_to([0.03, -0.05, 0.0], s.pose.shape), atol=1e-6)
    np.testing.assert_allclose(t.theta, [[0.53, 0.05, 0.2]] * len(s.theta), atol=1e-6)
    np.testing.assert_array_equal(t.relations, s.relations)
    np.testing.assert_array_equal(t.size, s.size)
    s.skill[:] = Skill.PUSH  # a push's theta is a displacement: unchanged
    np.testing.assert_array_equal(shifted(s, d).theta, s.theta)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_a_quarter_turn_renames_the_labels_exactly_as_the_rules_on_turned_boxes(synthetic_sample, k):
    from rdmemory.sim.relations import relations

    rng = np.random.default_rng(k)
    s = synthetic_sample(np.ones((2, 6), bool), seed=k)
    s.pose[:] = np.concatenate([rng.uniform(0.0, 0.7, (2, 6, 2)), rng.uniform(0.0, 0.2, (2, 6, 1))], -1)
    s.size[:] = rng.uniform(0.01, 0.12, (2, 6, 3))
    s.pose[:, 0], s.size[:, 0] = [0.35, 0.0, -0.02], [0.5, 0.45, 0.02]  # the table under all of them
    contact = rng.random((6, 6)) < 0.3
    is_env, is_container = np.arange(6) == 0, np.arange(6) == 3

    def label(pose, size):
        return np.stack([relations(np.stack([p - h, p + h], 1), contact, is_env, is_container)
                         for p, h in zip(pose, size, strict=True)])

    s.relations = label(s.pose, s.size)
    assert s.relations[..., :4].any(axis=(0, 1, 2)).all()  # every direction occurs, so renaming is tested
    t = rotated(s, k)
    np.testing.assert_array_equal(t.relations, label(t.pose, t.size))
    assert not np.array_equal(t.relations, s.relations)
    np.testing.assert_allclose(rotated(t, 4 - k).pose, s.pose, atol=1e-5)  # a full turn is the identity
    np.testing.assert_array_equal(rotated(t, 4 - k).relations, s.relations)


def test_quarter_turns_pivot_on_the_simulated_table():
    from rdmemory.sim.world import TABLE_CENTER
    from rdmemory.training.dataset import TABLE_CENTRE

    assert TABLE_CENTRE == TABLE_CENTER


def test_a_quarter_turn_moves_clouds_targets_and_pushes(synthetic_sample):
    s = synthetic_sample(np.array([[True, True, False], [True, False, True], [True, True, True]]))
    s.skill[:] = [Skill.PUSH, Skill.PICK_AND_PLACE]
    s.theta[:] = [[0.1, 0.0, 0.1], [0.45, 0.2, 0.05]]
    t = rotated(s, 1, pivot=(0.35, 0.0))
    obs = s.observed
    x, y = s.points[obs][..., 0].astype(np.float32), s.points[obs][..., 1].astype(np.float32)
    np.testing.assert_allclose(t.points[obs][..., 0], 0.35 - y, atol=1e-3)  # (x, y) -> (0.35 - y, x - 0.35)
    np.testing.assert_allclose(t.points[obs][..., 1], x - 0.35, atol=1e-3)
    assert not t.points[~obs].any()
    np.testing.assert_allclose(t.theta, [[0.0, 0.1, 0.1], [0.15, 0.1, 0.05]], atol=1e-6)
    ds = SequenceDataset([s], n_ids=4, random_ids=True, rotate=1.0)
    assert not np.array_equal(ds[0][0].pose, s.pose)  # rotate=1: every access turned


def test_training_with_schedule_clipping_and_shift(tiny_dataset, tiny_config, tmp_path):
    cfg = TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "run"), epochs=2, batch_size=2,
                      val_fraction=0.34, lr=1e-3, lr_schedule="cosine", grad_clip=1.0, shift=0.05,
                      rotate=0.5)
    rec = train(cfg, tiny_config("doom"), progress=False)
    assert rec["next_epoch"] == 2 and all(np.isfinite(e["val_loss"]) for e in rec["epochs"])


def test_training_a_box_state_model_with_quarter_turns(tiny_dataset, tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint

    cfg = TrainConfig(model="doom", data=str(tiny_dataset), out=str(tmp_path / "run"), epochs=1, batch_size=2,
                      val_fraction=0.34, lr=1e-3, rotate=1.0, box_state=True)
    rec = train(cfg, replace(tiny_config("doom"), box_state=True), progress=False)
    assert rec["next_epoch"] == 1 and np.isfinite(rec["epochs"][0]["val_loss"])
    assert load_checkpoint(tmp_path / "run" / "best")[0].cfg.box_state


def test_a_run_without_held_out_episodes_says_so_and_a_nan_loss_stays_visible():
    from rdmemory.training.train import held_out

    assert held_out(0.12345) == "val 0.1235"
    assert held_out(float("nan")) == "val nan"  # a diverged held-out loss is not hidden
    assert "no episodes held out" in held_out(float("nan"), held=False)
