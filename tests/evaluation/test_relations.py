import numpy as np
import torch

from rdmemory.evaluation.relations import Counts, markdown_table, score_episodes, summarise
from rdmemory.models.relational import RelationalDynamics


def test_counts_f1_closed_form():
    c = Counts()
    pred = np.array([[1, 0, 0, 0, 0, 0, 0, 0, 0], [1, 1, 0, 0, 0, 0, 0, 0, 0]], bool)
    gt = np.array([[1, 0, 0, 0, 0, 0, 0, 0, 0], [0, 1, 1, 0, 0, 0, 0, 0, 0]], bool)
    c.add(pred, gt)  # tp 2, fp 1, fn 1
    assert c.f1() == 2 * 2 / (2 * 2 + 1 + 1)
    assert c.f1(0) == 2 / 3 and c.f1(2) == 0.0 and np.isnan(c.f1(5))


def test_scores_group_by_objects_and_count_occluded_pairs(tiny_config, synthetic_sample):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("nomemory"))
    obs4 = np.ones((3, 4), bool)
    obs4[:, 3] = False  # segment 3 never seen (revealed later in a real episode)
    samples = [synthetic_sample(obs4, seed=1), synthetic_sample(np.ones((3, 5), bool), seed=2)]
    samples[0].relations[:, 3] = True  # relations of a segment not in the state cannot be predicted
    scores = score_episodes(model, samples)
    assert [s.n_objects for s in scores] == [4, 5]
    # Frames 1, 2 x 12 ordered pairs; 6 of them involve the hidden segment 3 in each frame.
    assert scores[0].all_pairs.pairs == 24 and scores[0].occluded_pairs.pairs == 12
    assert scores[0].occluded_pairs.tp.sum() == 0  # it is not in the state: all predicted false
    summ = summarise(scores)
    assert set(summ["objects"]) == {4, 5} and 0 <= summ["all"] <= 1
    assert summ["pairs"]["occluded"] == 12
    md = markdown_table({"nomemory": {"test-objects": summ}})
    assert "| nomemory |" in md and "Obj 4" in md
