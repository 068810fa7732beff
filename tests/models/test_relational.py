import json

import numpy as np
import pytest
import torch

from rdmemory.models.config import ModelConfig
from rdmemory.models.relational import RelationalDynamics, encode_action_params


@pytest.fixture
def m(tiny_config):
    torch.manual_seed(0)
    return RelationalDynamics(tiny_config("doom")).eval()


def test_decoder_shapes(m):
    x = torch.rand(2, 5, 64)
    out = m.decode(x)
    assert out["pose"].shape == (2, 5, 3) and out["relations"].shape == (2, 5, 5, 9)
    assert out["env"].shape == (2, 5)


def test_padded_slots_do_not_change_the_others(m):
    pts, ids = torch.rand(1, 4, 128, 3), torch.tensor([[3, 1, 0, 2]])
    present = torch.tensor([[True, True, True, False]])
    x1 = m.encoder(m.tokens(pts, ids), present)
    pts2 = pts.clone()
    pts2[0, 3] = 5.0  # garbage in the absent slot
    x2 = m.encoder(m.tokens(pts2, ids), present)
    torch.testing.assert_close(x1[:, :3], x2[:, :3])
    assert x2[0, 3].abs().max() == 0  # absent slots are zero


def test_predictions_follow_a_permutation_of_slots_and_ids(m):
    pts, ids = torch.rand(1, 4, 128, 3), torch.tensor([[5, 1, 7, 2]])
    present = torch.ones(1, 4, dtype=torch.bool)
    perm = torch.tensor([2, 0, 3, 1])
    x = m.encoder(m.tokens(pts, ids), present)
    xp = m.encoder(m.tokens(pts[:, perm], ids[:, perm]), present)
    torch.testing.assert_close(xp, x[:, perm], atol=1e-5, rtol=1e-4)
    r, rp = m.decode(x)["relations"], m.decode(xp)["relations"]
    torch.testing.assert_close(rp, r[:, perm][:, :, perm], atol=1e-5, rtol=1e-4)
    theta = torch.rand(1, 3)
    step = m.step(x, present, ids, torch.tensor([1]), torch.tensor([2]), theta)
    # The actor is slot 2 before the permutation, slot 0 after it.
    stepp = m.step(xp, present, ids[:, perm], torch.tensor([1]), torch.tensor([0]), theta)
    torch.testing.assert_close(stepp, step[:, perm], atol=1e-5, rtol=1e-4)


def test_mixed_skills_in_one_batch_use_their_own_dynamics(m):
    x = torch.rand(3, 4, 64)
    present = torch.ones(3, 4, dtype=torch.bool)
    ids = torch.arange(4).expand(3, 4)
    theta = torch.rand(1, 3).expand(3, 3)
    mixed = m.step(x, present, ids, torch.tensor([0, 1, 2]), torch.zeros(3, dtype=torch.long), theta)
    for k in range(3):
        alone = m.step(x[k:k + 1], present[:1], ids[:1], torch.tensor([k]), torch.zeros(1, dtype=torch.long),
                       theta[:1])
        torch.testing.assert_close(mixed[k:k + 1], alone)
    assert (mixed[0] - mixed[1]).abs().max() > 1e-4


def test_action_params_encoding():
    push = encode_action_params(0, np.array([np.pi / 2, 0.2, np.nan]))
    np.testing.assert_allclose(push, [0, 0.2, 0.2], atol=1e-6)
    np.testing.assert_allclose(encode_action_params(1, np.array([0.5, -0.1, np.nan])), [0.5, -0.1, 0.0])
    with pytest.raises(ValueError, match="skill"):
        encode_action_params(7, np.zeros(3))


@pytest.mark.parametrize("kwargs, msg", [({"memory": "lstm"}, "memory"), ({"point_dim": 100}, "width"),
                                         ({"heads": 3}, "heads"), ({"dropout": 1.5}, "dropout")])
def test_config_errors_name_the_field(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        ModelConfig(**kwargs)


def test_config_json_round_trip(tiny_config):
    cfg = tiny_config("loom")
    import json
    assert ModelConfig.from_dict(json.loads(cfg.to_json())) == cfg


def test_relation_pairs_match_the_full_decoder(m):
    x = torch.rand(2, 5, 64)
    full = m.relation_decoder(x)
    a, b = torch.tensor([0, 3, 4]), torch.tensor([1, 1, 2])
    torch.testing.assert_close(m.relation_decoder.pairs(x, a, b), full[:, a, b])
    a2, b2 = torch.tensor([[0, 1], [2, 3]]), torch.tensor([[4, 4], [0, 1]])
    torch.testing.assert_close(m.relation_decoder.pairs(x, a2, b2), full[torch.arange(2)[:, None], a2, b2])


def _model(tiny_config, memory="doom", **options):
    """A seeded tiny model with ``ModelConfig`` options (``relative_action=True``, ``box_relations=True``)."""
    from dataclasses import replace

    torch.manual_seed(0)
    return RelationalDynamics(replace(tiny_config(memory), **options)).eval()


def test_relative_action_target_is_measured_from_each_decoded_position(tiny_config):
    m = _model(tiny_config, relative_action=True)
    x = torch.rand(1, 3, 64)
    pos = m.pose_decoder(x)[0, :, :2].detach()
    place = torch.tensor([[pos[2, 0], pos[2, 1], 0.0]])  # place the actor (slot 0) onto slot 2
    rel = m._relative_target(x, torch.tensor([1]), torch.tensor([0]), place)
    torch.testing.assert_close(rel[0, 2], torch.zeros(3), atol=1e-6, rtol=0)
    torch.testing.assert_close(rel[0, 0, :2], pos[2] - pos[0])
    push = torch.tensor([[0.1, 0.0, 0.1]])  # a push moves the actor by theta's displacement
    rel = m._relative_target(x, torch.tensor([0]), torch.tensor([1]), push)
    torch.testing.assert_close(rel[0, 1], torch.tensor([0.1, 0.0, 0.1]))


def test_relative_action_keeps_slot_permutation_equivariance_and_changes_the_step(tiny_config, m):
    rm = _model(tiny_config, relative_action=True)
    pts, ids = torch.rand(1, 4, 128, 3), torch.tensor([[5, 1, 7, 2]])
    present = torch.ones(1, 4, dtype=torch.bool)
    perm = torch.tensor([2, 0, 3, 1])
    x = rm.encoder(rm.tokens(pts, ids), present)
    theta = torch.rand(1, 3)
    step = rm.step(x, present, ids, torch.tensor([1]), torch.tensor([2]), theta)
    stepp = rm.step(x[:, perm], present, ids[:, perm], torch.tensor([1]), torch.tensor([0]), theta)
    torch.testing.assert_close(stepp, step[:, perm], atol=1e-5, rtol=1e-4)
    # The same weights without the relative embedding give another step.
    rm.relative_action = None
    assert (rm.step(x, present, ids, torch.tensor([1]), torch.tensor([2]), theta) - step).abs().max() > 1e-4


def test_push_target_gives_the_push_token_the_strokes_world_target(tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint

    m = _model(tiny_config, push_target=True)
    seen = []
    m.action_encoders[0].register_forward_hook(lambda mod, inp, out: seen.append(inp[0]))
    x = torch.rand(2, 3, 64)
    present, ids = torch.ones(2, 3, dtype=torch.bool), torch.tensor([[1, 2, 3], [4, 5, 6]])
    theta = torch.tensor([[0.1, 0.0, 0.1], [0.3, 0.4, 0.0]])  # a push, then a placement
    m.step(x, present, ids, torch.tensor([0, 1]), torch.tensor([2, 0]), theta)
    (push_in,) = seen  # the push encoder saw the push alone, with its target appended: (1, 5)
    target = m.pose_decoder(x[0, 2])[:2] + theta[0, :2]
    torch.testing.assert_close(push_in[0], torch.cat([theta[0], target]).detach())
    assert m.action_encoders[1].mlp[0].in_features == 3  # placements keep theta
    loaded, _ = load_checkpoint(save_checkpoint(tmp_path / "ck", m))
    assert loaded.cfg.push_target and loaded.action_encoders[0].mlp[0].in_features == 5
    assert ModelConfig().push_target is False


def test_gated_dynamics_steps_from_each_token_by_its_gate(tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint

    m = _model(tiny_config, gated_dynamics=True)
    x = torch.rand(1, 3, 64)
    present, ids = torch.tensor([[True, True, False]]), torch.tensor([[1, 2, 3]])
    skill, actor, theta = torch.tensor([0]), torch.tensor([1]), torch.tensor([[0.1, 0.0, 0.1]])
    dyn = m.dynamics[0]
    torch.nn.init.zeros_(dyn.gate.weight)
    torch.nn.init.constant_(dyn.gate.bias, -1e4)  # gate shut: every present token keeps its latent exactly
    torch.testing.assert_close(m.step(x, present, ids, skill, actor, theta)[0, :2], x[0, :2], rtol=0, atol=0)
    torch.nn.init.constant_(dyn.gate.bias, 1e4)  # gate open: the transformer's output, as without the gate
    plain = _model(tiny_config)
    plain.load_state_dict({k: v for k, v in m.state_dict().items() if ".gate." not in k})
    torch.testing.assert_close(m.step(x, present, ids, skill, actor, theta),
                               plain.step(x, present, ids, skill, actor, theta))
    assert m.step(x, present, ids, skill, actor, theta)[0, 2].abs().max() == 0  # absent slots stay zero
    loaded, _ = load_checkpoint(save_checkpoint(tmp_path / "ck", m))
    assert loaded.cfg.gated_dynamics and loaded.dynamics[0].gate is not None
    assert plain.dynamics[0].gate is None and ModelConfig().gated_dynamics is False


def test_actor_token_marks_the_acted_on_token_in_what_delta_l_reads(tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint

    m = _model(tiny_config, actor_token=True, gated_dynamics=True)
    plain = _model(tiny_config, gated_dynamics=True)
    plain.load_state_dict({k: v for k, v in m.state_dict().items() if k != "actor"})
    x = torch.rand(1, 3, 64)
    present, ids = torch.ones(1, 3, dtype=torch.bool), torch.tensor([[1, 2, 3]])
    skill, actor, theta = torch.tensor([1]), torch.tensor([2]), torch.tensor([[0.4, 0.1, 0.0]])
    # the vectors start at zero: the model starts as one without them (so --init can grow them)
    torch.testing.assert_close(m.step(x, present, ids, skill, actor, theta),
                               plain.step(x, present, ids, skill, actor, theta))
    with torch.no_grad():
        m.actor[1] = 0.5
    read = []
    m.dynamics[1].tf.register_forward_hook(lambda mod, inp, out: read.append(inp[0]))
    m.step(x, present, ids, skill, actor, theta)
    torch.testing.assert_close(read[0][0, :3], x[0] + torch.tensor([0.0, 0.0, 0.5]).unsqueeze(-1))
    dyn = m.dynamics[1]
    torch.nn.init.zeros_(dyn.gate.weight)
    torch.nn.init.constant_(dyn.gate.bias, -1e4)  # gate shut: the latents stay as they were, the cue not added
    torch.testing.assert_close(m.step(x, present, ids, skill, actor, theta), x, rtol=0, atol=0)
    loaded, _ = load_checkpoint(save_checkpoint(tmp_path / "ck", m))
    assert loaded.cfg.actor_token and loaded.actor.shape == (3, 64)
    assert ModelConfig().actor_token is False and plain.actor is None


def test_configs_without_relative_action_load_as_the_paper_model():
    d = ModelConfig().__dict__.copy()
    d.pop("relative_action")
    d["pointconv"] = ModelConfig().pointconv.__dict__
    assert ModelConfig.from_dict(d).relative_action is False


def test_extent_token_feeds_each_cloud_extent_into_its_token(tiny_config, tmp_path):
    from dataclasses import replace

    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint

    torch.manual_seed(0)
    model = RelationalDynamics(replace(tiny_config("doom"), extent_token=True)).eval()
    pts = torch.rand(1, 2, 128, 3) * 0.05
    ids = torch.arange(2).unsqueeze(0)
    stretched = pts.clone()
    stretched[0, 1, :, 0] *= 4  # the second cloud four times as deep along x
    with torch.no_grad():
        a, b = model.tokens(pts, ids), model.tokens(stretched, ids)
        extent_only = model.extent(stretched) - model.extent(pts)
    assert a.shape == (1, 2, model.cfg.width) and torch.equal(a[0, 0], b[0, 0])
    assert extent_only[0, 1].abs().max() > 1e-4 and torch.equal(extent_only[0, 0], torch.zeros_like(extent_only[0, 0]))
    save_checkpoint(tmp_path / "ck", model)
    loaded, _ = load_checkpoint(tmp_path / "ck")
    assert loaded.cfg.extent_token and torch.equal(loaded.tokens(pts, ids), model.tokens(pts, ids))


def test_centred_clouds_see_shape_in_the_cloud_frame_and_position_through_its_embedding(tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint

    model = _model(tiny_config, centred_clouds=True)
    pts = torch.rand(1, 2, 128, 3) * 0.05
    ids = torch.arange(2).unsqueeze(0)
    moved = pts.clone()
    moved[0, 1, :, 0] += 0.02  # the second cloud 2 cm farther along x, same shape
    with torch.no_grad():
        a, b = model.tokens(pts, ids), model.tokens(moved, ids)
        (c_moved, _), (c_pts, _) = model.frame(moved), model.frame(pts)
        centred = c_moved - c_pts
        shape = model.point_encoder(moved - c_moved.unsqueeze(-2))
        shape0 = model.point_encoder(pts - c_pts.unsqueeze(-2))
    assert torch.allclose(centred[0, 1], torch.tensor([0.02, 0.0, 0.0]), atol=1e-6)
    assert torch.allclose(shape, shape0, atol=1e-5)  # E_p is blind to where the cloud is ...
    assert torch.equal(a[0, 0], b[0, 0]) and (a[0, 1] - b[0, 1]).abs().max() > 1e-3  # ... the token is not
    save_checkpoint(tmp_path / "ck", model)
    loaded, _ = load_checkpoint(tmp_path / "ck")
    assert loaded.cfg.centred_clouds and torch.equal(loaded.tokens(pts, ids), model.tokens(pts, ids))
    old = {k: v for k, v in json.loads(model.cfg.to_json()).items() if k != "centred_clouds"}
    assert ModelConfig.from_dict(old).centred_clouds is False  # checkpoints before the option: the paper's E_p


def test_box_relations_decode_a_box_and_pairs_match_the_full_decoder(tiny_config):
    m = _model(tiny_config, box_relations=True)
    x = torch.rand(2, 5, 64)
    out = m.decode(x)
    assert out["box"].shape == (2, 5, 6) and (out["box"][..., 3:] > 0).all()  # half-sizes are positive
    a, b = torch.tensor([0, 3, 4]), torch.tensor([1, 1, 2])
    torch.testing.assert_close(m.relation_decoder.pairs(x, a, b), out["relations"][:, a, b])


def test_box_relations_read_the_decoded_box_but_do_not_train_it(tiny_config):
    m = _model(tiny_config, box_relations=True).train()
    x = torch.rand(1, 3, 64)
    logits = m.relation_decoder(x)
    logits.sum().backward()
    assert all(p.grad is None for p in m.relation_decoder.box.parameters())  # the box loss alone trains it
    with torch.no_grad():  # a different box changes the relations
        m.relation_decoder.box.mlp[-1].bias[:3] += 0.5
    assert (m.relation_decoder(x) - logits.detach()).abs().max() > 1e-4


def test_box_loss_is_zero_only_at_the_true_box(tiny_config):
    from rdmemory.training.loss import decode_loss

    m = _model(tiny_config, box_relations=True)
    x = torch.rand(1, 3, 64)
    box = m.decode(x)["box"].detach()
    present = torch.ones(1, 3, dtype=torch.bool)
    rel, env = torch.zeros(1, 3, 3, 9), torch.zeros(1, 3)
    exact = decode_loss(m, x, present, box[..., :3], rel, env, size=box[..., 3:])
    assert float(exact["box"].detach()) < 1e-10
    off = decode_loss(m, x, present, box[..., :3] + 0.01, rel, env, size=box[..., 3:])
    assert float(off["box"].detach()) == pytest.approx(100 * 3 * 1e-4, rel=1e-3)
    with pytest.raises(ValueError, match="size"):
        decode_loss(m, x, present, box[..., :3], rel, env)


def test_a_deeper_relation_decoder_round_trips_and_old_configs_keep_one_layer(tiny_config, tmp_path):
    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint
    from rdmemory.models.config import ModelConfig

    m = _model(tiny_config, relation_layers=2)
    assert sum(isinstance(layer, torch.nn.Linear) for layer in m.relation_decoder.mlp) == 3
    x = torch.rand(2, 5, 64)
    a, b = torch.tensor([0, 3]), torch.tensor([1, 2])
    torch.testing.assert_close(m.relation_decoder.pairs(x, a, b), m.decode(x)["relations"][:, a, b])
    save_checkpoint(tmp_path / "ck", m)
    loaded, _ = load_checkpoint(tmp_path / "ck")
    assert loaded.cfg.relation_layers == 2
    torch.testing.assert_close(loaded.decode(x)["relations"], m.decode(x)["relations"])
    legacy = {k: v for k, v in json.loads(ModelConfig().to_json()).items() if k != "relation_layers"}
    assert ModelConfig.from_dict(legacy).relation_layers == 1  # checkpoints written before the field


@pytest.mark.parametrize("memory", ["doom", "loom", "baseline", "nomemory"])
def test_box_state_holds_each_seen_cloud_box_and_moves_it_by_the_predicted_position_change(tiny_config, memory,
                                                                                          hidden_sample):
    from rdmemory.models.memory import rollout_sequence
    from rdmemory.models.relational import cloud_box
    from rdmemory.training.dataset import SequenceDataset, collate

    model = _model(tiny_config, memory, box_state=True)
    w = model.cfg.width
    assert model.cfg.state_dim == w + 6
    batch = collate([SequenceDataset([hidden_sample], model.cfg.n_ids, random_ids=False)[0]])
    with torch.no_grad():
        roll = rollout_sequence(model, batch)
    states, obs = roll["states"], batch["observed"]
    assert states.shape[-1] == w + 6 and roll["predicted"].shape[-1] == w + 6
    # Where a cloud is seen, the state's box is that cloud's box, exactly, in decimetres.
    torch.testing.assert_close(states[..., w:][obs], cloud_box(batch["points"])[obs])
    # One step moves every box by D_p's predicted position change; sizes stay.
    x0, present = states[:, 0], roll["present"][:, 0]
    with torch.no_grad():
        x1 = model.step(x0, present, batch["ids"], batch["skill"][:, 0], batch["actor"][:, 0], batch["theta"][:, 0])
        move = 10 * (model.pose_decoder(x1) - model.pose_decoder(x0))
    torch.testing.assert_close(x1[..., w:], (x0[..., w:] + move.repeat(1, 1, 2)) * present.unsqueeze(-1))
    assert model.decode(x1)["relations"].shape[-1] == 9
    # Segment 2 is hidden at frame 1: DOOM re-encodes its moved cloud, LOOM carries its moved box; the Baseline's
    # implicit memory has no box of it (f_t = 0), no memory drops it.
    hidden = states[0, 1, 2, w:]
    if memory in ("nomemory", "baseline"):
        assert not hidden.any()
    else:
        assert hidden.abs().sum() > 0


def test_box_state_checkpoints_round_trip_and_old_configs_have_none(tiny_config, tmp_path):
    from dataclasses import replace

    from rdmemory.models.checkpoint import load_checkpoint, save_checkpoint

    model = _model(tiny_config, "loom", box_state=True)
    save_checkpoint(tmp_path / "ck", model)
    loaded, _ = load_checkpoint(tmp_path / "ck")
    x = torch.rand(1, 3, model.cfg.state_dim)
    assert loaded.cfg.box_state and torch.equal(loaded.decode(x)["relations"], model.decode(x)["relations"])
    old = {k: v for k, v in json.loads(model.cfg.to_json()).items() if k != "box_state"}
    assert ModelConfig.from_dict(old).box_state is False
    with pytest.raises(ValueError, match="box_state and box_relations"):
        replace(tiny_config("doom"), box_state=True, box_relations=True)


def test_pair_geometry_reads_face_gaps_and_pairs_match_the_full_decoder(tiny_config):
    from dataclasses import replace

    from rdmemory.models.relational import PairGeometry

    lo, hi = torch.tensor([0.0, 0.0, 0.0]), torch.tensor([1.0, 2.0, 3.0])
    faces = PairGeometry.faces(torch.cat([lo, hi]), torch.cat([lo + 2, hi + 2]))
    assert torch.allclose(faces[:3], torch.tensor([-3.0, -4.0, -5.0]))  # lo_i - hi_j: i wholly before j
    assert torch.allclose(faces[12:], torch.tensor([0.5, 1.0, 1.5, 0.5, 1.0, 1.5]))
    with pytest.raises(ValueError, match="box_pairs reads the boxes of box_state"):
        replace(tiny_config("doom"), box_pairs=True)
    m = _model(tiny_config, box_state=True, box_pairs=True)
    torch.nn.init.normal_(m.relation_decoder.geometry.mlp[-1].weight)
    x = torch.randn(2, 4, m.cfg.state_dim)
    full = m.relation_decoder(x)
    a, b = torch.tensor([0, 2, 3]), torch.tensor([1, 0, 2])
    assert torch.allclose(m.relation_decoder.pairs(x, a, b), full[:, a, b], atol=1e-6)
    moved = x.clone()
    moved[..., m.cfg.width:] += torch.randn(2, 4, 6)  # other boxes, same latents: other relations
    assert not torch.allclose(m.relation_decoder(moved), full)
