import numpy as np
import pytest
import torch

from rdmemory.models.memory import ObjectMemory, rollout_sequence, update_memory
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import SequenceDataset, collate


def _batch(sample):
    return collate([SequenceDataset([sample], 8, random_ids=False)[0]])


@pytest.mark.parametrize("memory, kept", [("doom", True), ("loom", True), ("baseline", True),
                                          ("nomemory", False)])
def test_memory_keeps_an_occluded_object_in_the_state(hidden_sample, tiny_config, memory, kept):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config(memory)).eval()
    with torch.no_grad():
        roll = rollout_sequence(model, _batch(hidden_sample))
    present = roll["present"][0]  # (F, S)
    assert present[0, 2] and present[3, 2]  # seen before and after
    assert bool(present[1, 2]) == kept and bool(present[2, 2]) == kept
    assert present[:, [0, 1, 3]].all()


def test_loom_carries_the_predicted_latent_and_drops_it_on_reappearance(hidden_sample, tiny_config):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("loom")).eval()
    with torch.no_grad():
        roll = rollout_sequence(model, _batch(hidden_sample))
    s, p = roll["states"][0], roll["predicted"][0]
    torch.testing.assert_close(s[1, 2], p[1, 2])  # hidden: the state holds x'_t
    torch.testing.assert_close(s[2, 2], p[2, 2])
    assert (s[3, 2] - p[3, 2]).abs().max() > 1e-4  # reappeared: the encoded observation replaces it


def test_doom_moves_the_remembered_cloud_by_the_predicted_displacement(hidden_sample, tiny_config):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom")).eval()
    mem = ObjectMemory(capacity=8)
    def seg(t):
        pts = hidden_sample.points[t].astype(np.float32)
        return {k: pts[k] for k in range(4) if hidden_sample.observed[t, k]}

    mem = update_memory(model, mem, seg(0))
    before = mem.carry.cloud[0, 2].clone()
    pose_before = model.pose_decoder(mem.carry.state)[0, 2]
    action = (int(hidden_sample.skill[0]), int(hidden_sample.actor[0]), np.array([0.3, 0.1, np.nan]))
    mem = update_memory(model, mem, seg(1), action)
    assert mem.in_state() == [0, 1, 2, 3] and mem.remembered(list(seg(1))) == [2]
    shift = model.pose_decoder(mem.last_prediction)[0, 2] - pose_before
    torch.testing.assert_close(mem.carry.cloud[0, 2], before + shift.detach(), atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("memory", ["doom", "loom", "baseline", "nomemory"])
def test_online_memory_matches_the_batched_rollout(hidden_sample, tiny_config, memory):
    """The ObjectMemory the tracker drives and the batched training path compute the same states."""
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config(memory)).eval()
    # Tracker IDs are arbitrary numbers; the memory maps them to slots in order of appearance.
    tids = [40, 7, 13, 99]
    mem = ObjectMemory(capacity=8)
    states = []
    for t in range(hidden_sample.points.shape[0]):
        seg = {tids[k]: hidden_sample.points[t, k].astype(np.float32)
               for k in range(4) if hidden_sample.observed[t, k]}
        action = None
        if t:
            # The batch stores encoded theta; feed raw params that encode to the same numbers for place.
            action = (1, tids[int(hidden_sample.actor[t - 1])], hidden_sample.theta[t - 1].astype(np.float64))
        mem = update_memory(model, mem, seg, action)
        states.append(mem.carry.state[0, :4])
    sample = hidden_sample
    sample.skill[:] = 1
    with torch.no_grad():
        roll = rollout_sequence(model, _batch(sample))
    for t, s in enumerate(states):
        torch.testing.assert_close(s, roll["states"][0, t], atol=1e-4, rtol=1e-4)


def test_update_memory_names_a_bad_object(tiny_config):
    model = RelationalDynamics(tiny_config("doom")).eval()
    with pytest.raises(ValueError, match="object 5: .*NaN"):
        update_memory(model, ObjectMemory(8), {5: np.full((10, 3), np.nan)})
    with pytest.raises(ValueError, match="object 6: .*empty"):
        update_memory(model, ObjectMemory(8), {6: np.zeros((0, 3))})
    mem = update_memory(model, ObjectMemory(8), {1: np.random.default_rng(0).random((50, 3))})
    with pytest.raises(KeyError, match="never seen"):
        update_memory(model, mem, {1: np.random.default_rng(0).random((50, 3))}, (0, 3, np.zeros(3)))
    with pytest.raises(ValueError, match="needs the action"):
        update_memory(model, mem, {1: np.random.default_rng(0).random((50, 3))})


class _InsideDecoder(torch.nn.Module):
    """A stand-in D_r (a test double): slot ``inner`` is inside slot ``outer``, nothing else holds."""

    def __init__(self, inner: int, outer: int) -> None:
        super().__init__()
        self.inner, self.outer = inner, outer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.full((*x.shape[:-1], x.shape[-2], 9), -10.0)
        out[..., self.inner, self.outer, 8] = 10.0  # relation 8 = inside
        return out


def _carried_pitcher(tiny_config, memory: str):
    """A model whose D_r (a test double) puts slot 1 inside slot 2, and two frames: a table, a thing and a
    pitcher; then the pitcher carried 12 cm with the thing unseen in it. Returns (model, frame0, frame1, the
    action that carried it)."""
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config(memory)).eval()
    model.relation_decoder = _InsideDecoder(inner=1, outer=2)
    rng = np.random.default_rng(0)
    table = rng.uniform([0, -0.3, 0], [0.8, 0.3, 0], (200, 3))
    thing, pitcher = rng.normal([0.5, 0.0, 0.05], 0.01, (60, 3)), rng.normal([0.5, 0.0, 0.06], 0.03, (200, 3))
    frame0, frame1 = {0: table, 1: thing, 2: pitcher}, {0: table, 2: pitcher + [0.0, 0.12, 0.0]}
    return model, frame0, frame1, (1, 2, np.array([0.5, 0.12, np.nan]))


def test_doom_can_move_a_remembered_object_with_the_container_it_is_in(tiny_config):
    model, frame0, frame1, carried = _carried_pitcher(tiny_config, "doom")
    other = (0, 0, np.array([0.0, 0.05, np.nan]))
    # Followed only when the container is the object acted on (else its centroid moved for another reason).
    for follow, action, expect in ((True, carried, 0.12), (False, carried, None), (True, other, None)):
        mem = update_memory(model, ObjectMemory(capacity=8, follow_containers=follow), frame0)
        before = mem.carry.cloud[0, 1].clone()
        mem = update_memory(model, mem, frame1, action)
        moved = (mem.carry.cloud[0, 1] - before).mean(0)
        if expect is not None:  # as the pitcher's cloud moved (its centroid, FPS-sampled: within 1 cm)
            torch.testing.assert_close(moved, torch.tensor([0.0, expect, 0.0]), atol=0.01, rtol=0)
        else:  # by D_p's prediction, which this untrained model does not tie to the pitcher
            assert abs(float(moved[1]) - 0.12) > 0.01


def test_loom_can_encode_a_remembered_object_from_its_cloud_set_at_its_container(tiny_config):
    model, frame0, frame1, carried = _carried_pitcher(tiny_config, "loom")
    for follow in (True, False):
        mem = update_memory(model, ObjectMemory(capacity=8, follow_containers=follow), frame0)
        before = mem.carry.cloud[0, 1].clone()
        mem = update_memory(model, mem, frame1, carried)
        moved = (mem.carry.cloud[0, 1] - before).mean(0)
        followed = not torch.allclose(mem.carry.state[0, 1], mem.last_prediction[0, 1])
        assert bool(mem.carry.present[0, 1])  # remembered either way
        if follow:  # its token now comes from its cloud, set where the pitcher is seen now
            centre = mem.carry.cloud[0, 1].mean(0)
            torch.testing.assert_close(centre, torch.tensor([0.5, 0.12, 0.06]), atol=0.01, rtol=0)
            assert followed
        else:  # the paper's LOOM: the predicted latent x'_t, the last cloud kept as it was
            torch.testing.assert_close(moved, torch.zeros(3))
            assert not followed


@pytest.mark.parametrize("memory", ["doom", "loom"])
def test_an_object_placed_out_of_view_is_remembered_where_it_was_set_down(tiny_config, memory):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config(memory)).eval()
    rng = np.random.default_rng(1)
    table = rng.uniform([0, -0.3, 0], [0.8, 0.3, 0], (200, 3))
    thing, other = rng.normal([0.6, 0.2, 0.03], 0.01, (60, 3)), rng.normal([0.4, 0.0, 0.03], 0.01, (60, 3))
    frame0, frame1 = {0: table, 1: thing, 2: other}, {0: table, 2: other}  # the thing is out of view after
    placed = (1, 1, np.array([0.45, -0.2, np.nan]))  # pick_and_place(thing, x=0.45, y=-0.2)
    pushed = (0, 1, np.array([0.0, 0.1, np.nan]))
    for follow, action in ((True, placed), (False, placed), (True, pushed)):
        mem = update_memory(model, ObjectMemory(capacity=8, follow_placements=follow), frame0)
        mem = update_memory(model, mem, frame1, action)
        centre = mem.carry.cloud[0, 1].mean(0)
        at_target = torch.allclose(centre[:2], torch.tensor([0.45, -0.2]), atol=0.005)
        assert bool(mem.carry.present[0, 1]) and at_target == (follow and action is placed), (follow, action)
        if memory == "loom":  # encoded from that cloud, not carried as delta's latent x'_t
            assert torch.allclose(mem.carry.state[0, 1], mem.last_prediction[0, 1]) != at_target
