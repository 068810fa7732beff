import numpy as np
import pytest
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
    obs4[1:, 3] = False  # segment 3 seen at frame 0, hidden from frame 1 on
    never = np.ones((3, 4), bool)
    never[:, 2] = False  # segment 2 never seen: its pairs are not scored
    samples = [synthetic_sample(obs4, seed=1), synthetic_sample(np.ones((3, 5), bool), seed=2),
               synthetic_sample(never, seed=3)]
    rel = samples[0].relations
    rel[1, 3], rel[1, :, 3] = False, False  # frame 1: nothing true about segment 3 (no tp possible)
    rel[2, 3], rel[2, :, 3] = True, True  # frame 2: predicted from state 1, which no-memory emptied of it
    scores = score_episodes(model, samples)
    assert [s.n_objects for s in scores] == [4, 5, 4]
    # Frames 1, 2 x 12 ordered pairs; in each, 6 pairs involve the hidden segment 3.
    assert scores[0].all_pairs.pairs == 24 and scores[0].occluded_pairs.pairs == 12
    assert scores[0].occluded_pairs.tp.sum() == 0 and scores[0].occluded_pairs.fn.sum() == 6 * 9
    assert scores[2].all_pairs.pairs == 2 * 6 and scores[2].occluded_pairs.pairs == 0
    # Frame 2 is predicted from state 1, which holds segment 3 from memory only; the synthetic centres move
    # 0.05 m per axis per frame, so it moves in that action.
    assert scores[0].memory_pairs.pairs == 6 and scores[0].moved_pairs.pairs == 6
    summ = summarise(scores)
    assert set(summ["objects"]) == {4, 5} and 0 <= summ["all"] <= 1
    assert summ["pairs"]["occluded"] == 12
    # The counts behind each relation's F1 are the pooled ones: F1 = 2 tp / (2 tp + fp + fn).
    for r, c in summ["per_relation_counts"].items():
        if c["tp"] + c["fp"] + c["fn"]:
            assert summ["per_relation"][r] == pytest.approx(2 * c["tp"] / (2 * c["tp"] + c["fp"] + c["fn"]))
    assert sum(c["tp"] + c["fn"] for c in summ["per_relation_counts"].values()) == sum(
        int(s.all_pairs.tp.sum() + s.all_pairs.fn.sum()) for s in scores)
    # Pairs of two objects leave out the 6 with segment 0, the environment, of each frame's 12 (4 segments).
    assert scores[0].object_pairs.pairs == 2 * 6 and summ["pairs"]["object_pairs"] == 12 + 2 * 12 + 2 * 2
    for r, c in summ["per_relation_counts_object_pairs"].items():
        assert c["tp"] <= summ["per_relation_counts"][r]["tp"] and c["fn"] <= summ["per_relation_counts"][r]["fn"]
    md = markdown_table({"nomemory": {"test-objects": summ}})
    assert "| nomemory |" in md and "Obj 4" in md


def test_memory_moved_pairs_only_where_the_remembered_object_moved(tiny_config, synthetic_sample):
    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom"))
    obs = np.ones((4, 4), bool)
    obs[1:3, 3] = False  # segment 3 hidden at frames 1-2
    sample = synthetic_sample(obs, seed=4)
    sample.pose[:, 3] = sample.pose[0, 3]  # ... and stays put, but for action 2 (frames 2 -> 3)
    sample.pose[3, 3] += [0.1, 0.0, 0.0]
    score = score_episodes(model, [sample])[0]
    assert score.occluded_pairs.pairs == 12  # frames 1, 2 x 6 pairs with segment 3
    assert score.memory_pairs.pairs == 12  # frames 2, 3: predicted from states 1, 2 that remember it
    assert score.moved_pairs.pairs == 6  # frame 3 only
    assert "memory-moved (obj)" in markdown_table({"doom": {"test-objects": summarise([score])}})
    carry = markdown_table({"doom": {"test-carry": summarise([score])}})
    assert "| doom | test-carry |" in carry and "memory-moved |" in carry


def test_tuning_splits_fill_table_one_like_the_test_splits(tiny_config, synthetic_sample):
    from rdmemory.evaluation.relations import table_splits

    torch.manual_seed(0)
    model = RelationalDynamics(tiny_config("doom"))
    summ = summarise(score_episodes(model, [synthetic_sample(np.ones((3, 4), bool), seed=5)]))
    assert table_splits(["tune-objects", "tune-distractors"]) == ("tune-objects", "tune-distractors")
    assert table_splits(["tune-objects", "test-objects", "test-carry"]) == ("test-objects", None)
    md = markdown_table({"doom": {"tune-objects": summ}})
    row = next(line for line in md.splitlines() if line.startswith("| doom |"))
    assert row.split(" | ")[5] == f"{summ['all']:.3f}"  # the objects half's "all", not "-"
    assert "Objects columns: tune-objects" in md and "| doom | tune-objects |" not in md.split("Per relation")[0]


def test_a_tuning_directory_is_named_by_its_folder():
    from rdmemory.evaluation.relations import split_name

    assert split_name("data/tune-objects", "test-objects") == "tune-objects"  # a test-objects split, other seed
    assert split_name("data/test/test-objects", "test-objects") == "test-objects"
    assert split_name("data/mine", "test-distractors") == "test-distractors"  # a folder name that says nothing


def test_two_directories_scored_under_one_name_are_refused(tmp_path, tiny_checkpoint):
    import json

    from rdmemory.evaluation.relations import EvalRelationsConfig, evaluate_relations

    for parent in ("a", "b"):
        d = tmp_path / parent / "test-objects"
        d.mkdir(parents=True)
        (d / "dataset.json").write_text(json.dumps({"schema_version": 2, "split": "test-objects"}))
    cfg = EvalRelationsConfig(checkpoints=(tiny_checkpoint,), data=(str(tmp_path / "a" / "test-objects"),
                                                                    str(tmp_path / "b" / "test-objects")),
                              out=str(tmp_path / "out"))
    with pytest.raises(ValueError, match="both be scored as 'test-objects'"):
        evaluate_relations(cfg, progress=False)
    assert not (tmp_path / "out").exists()
