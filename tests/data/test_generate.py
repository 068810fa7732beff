import json

import numpy as np
import pytest

from rdmemory.data.generate import GenerateConfig, generate, simulate_episode
from rdmemory.data.storage import episode_path, list_episodes, read_episode

FIELDS = ("poses", "relations", "points", "occluded", "qpos")


def _same(a, b):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.scene == b.scene


def test_same_seed_same_data_whatever_the_worker_count(tmp_path):
    one = GenerateConfig("test-distractors", episodes=2, workers=1, seed=5, out=str(tmp_path / "a"))
    two = GenerateConfig("test-distractors", episodes=2, workers=2, seed=5, out=str(tmp_path / "b"))
    generate(one)
    generate(two)
    for i in range(2):
        _same(read_episode(episode_path(one.out, i)), read_episode(episode_path(two.out, i)))


def test_resume_after_interruption(tmp_path):
    out = tmp_path / "d"
    cfg = GenerateConfig("train", episodes=3, workers=1, seed=2, out=str(out))
    generate(GenerateConfig("train", episodes=2, workers=1, seed=2, out=str(out)))
    first = read_episode(episode_path(out, 0))
    mtime = episode_path(out, 0).stat().st_mtime_ns
    # What kill -9 leaves: a stray temporary file of an episode in flight.
    (out / ".ep_000002.h5.12345.tmp").write_bytes(b"partial")
    totals = generate(cfg)
    assert totals["skipped"] == 2 and totals["episodes"] == 1
    assert episode_path(out, 0).stat().st_mtime_ns == mtime
    assert len(list_episodes(out)) == 3
    _same(first, read_episode(episode_path(out, 0)))


def test_refuses_to_mix_seeds_in_one_directory(tmp_path):
    out = tmp_path / "d"
    generate(GenerateConfig("train", episodes=1, seed=1, out=str(out)))
    with pytest.raises(ValueError, match="dataset.json: field 'seed'"):
        generate(GenerateConfig("train", episodes=1, seed=2, out=str(out)))
    assert json.loads((out / "dataset.json").read_text())["seed"] == 1


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"split": "val"}, "split must be one of"),
        ({"episodes": 0}, "episodes must be in \\[1, "),
        ({"workers": 0}, "workers must be >= 1"),
        ({"backend": "dask"}, "backend must be one of"),
    ],
)
def test_bad_config_names_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GenerateConfig(**kwargs)


def test_splits_follow_the_paper():
    from rdmemory.data.generate import episode_config

    rng = np.random.default_rng(0)
    train = [episode_config("train", i, rng) for i in range(40)]
    assert all(c.distractors == 0 and c.n_segments <= 5 for c in train)
    objs = [episode_config("test-objects", i, rng).n_segments for i in range(8)]
    assert sorted(set(objs)) == [4, 5, 6, 7]
    dis = [episode_config("test-distractors", i, rng).distractors for i in range(6)]
    assert sorted(set(dis)) == [1, 2, 3]


def test_carry_episodes_move_the_object_inside_the_pitcher():
    from rdmemory.data.generate import episode_config

    rng = np.random.default_rng(0)
    cfg = episode_config("train-carry", 0, rng)
    assert cfg.scenario == "carry" and cfg.distractors == 0 and cfg.n_segments <= 5
    test = [episode_config("test-carry", i, rng) for i in range(4)]
    assert {c.scenario for c in test} == {"carry"} and {c.n_segments for c in test} == {4, 5}
    ep = simulate_episode("train-carry", 5, 2)  # an episode whose object lands in the pitcher and stays hidden
    skills = [a.skill for a in ep.actions]
    assert skills[0] == "pick_and_place" and skills[-1] == "pick_and_dump"
    assert 2 <= len(skills) - 1 <= 4 and set(skills[1:-1]) == {"pick_and_place"}
    pitcher, obj = ep.segment_names.index("pitcher_0"), ep.actions[0].segment
    assert {a.segment for a in ep.actions[1:]} == {pitcher}
    # While the pitcher is carried, the object in it is hidden and moves with it.
    carried = [t for t in range(1, len(skills) - 1) if ep.occluded[t, obj] and ep.occluded[t + 1, obj]]
    assert carried
    assert all(np.linalg.norm(ep.poses[t + 1, obj, :2] - ep.poses[t, obj, :2]) > 0.05 for t in carried)


def test_near_episodes_have_a_container_and_an_object_to_place():
    from rdmemory.data.generate import episode_config

    rng = np.random.default_rng(0)
    cfgs = [episode_config("train-near", i, rng) for i in range(30)]
    assert {c.scenario for c in cfgs} == {"near"} and {c.n_segments for c in cfgs} == {4, 5, 6}
    assert {c.distractors for c in cfgs} == {0}


def test_contained_episodes_set_an_object_down_on_one_hidden_in_the_pitcher():
    from rdmemory.data.generate import episode_config
    from rdmemory.vocabulary import relation_index

    rng = np.random.default_rng(0)
    cfgs = [episode_config("train-contained", i, rng) for i in range(30)]
    assert {c.scenario for c in cfgs} == {"contained"} and {c.n_segments for c in cfgs} == {4, 5, 6}
    ep = simulate_episode("train-contained", 31, 0)  # an episode whose second object lands on the hidden one
    pitcher, hidden = ep.segment_names.index("pitcher_0"), ep.actions[0].segment
    placed = next(a.segment for a in ep.actions[1:] if a.segment != pitcher)
    contact, inside = relation_index("contact"), relation_index("inside")
    # What the other splits almost never hold (benchmarks/contained_contact.py): the placed object touches the
    # hidden one, both inside the pitcher.
    after = [t for t in range(len(ep.relations)) if ep.relations[t, placed, hidden, contact]]
    assert after and all(ep.occluded[t, hidden] and ep.relations[t, hidden, pitcher, inside]
                         and ep.relations[t, placed, pitcher, inside] for t in after)


def test_pushed_episodes_push_the_pitcher_while_it_hides_an_object_and_the_object_moves_with_it():
    from rdmemory.data.generate import episode_config
    from rdmemory.vocabulary import relation_index

    rng = np.random.default_rng(0)
    cfgs = [episode_config("train-pushed", i, rng) for i in range(30)]
    assert {c.scenario for c in cfgs} == {"pushed"} and {c.n_segments for c in cfgs} == {3, 4, 5}
    ep = simulate_episode("train-pushed", 37, 1)
    pitcher, hidden = ep.segment_names.index("pitcher_0"), ep.actions[0].segment
    inside, contact = relation_index("inside"), relation_index("contact")
    pushes = [t for t, a in enumerate(ep.actions) if a.skill == "push"]
    assert pushes and all(ep.actions[t].segment == pitcher for t in pushes)
    assert ep.relations[pushes[0], hidden, pitcher, inside]  # it holds the object when the first push starts
    # What the other splits almost never show (benchmarks/container_moves.py): after each push the object is still
    # in the pitcher, hidden, and not on the table, though the pitcher moved.
    moved = np.linalg.norm(ep.poses[pushes[-1] + 1, pitcher, :2] - ep.poses[pushes[0], pitcher, :2])
    assert moved > 0.05
    for t in pushes:
        assert ep.relations[t + 1, hidden, pitcher, inside] and ep.occluded[t + 1, hidden]
        assert not ep.relations[t + 1, hidden, 0, contact]


def test_edge_episodes_push_objects_into_the_band_and_off_the_table_and_label_what_fell():
    from rdmemory.data.generate import episode_config
    from rdmemory.vocabulary import relation_index

    rng = np.random.default_rng(0)
    cfgs = [episode_config("train-edge", i, rng) for i in range(30)]
    assert {c.scenario for c in cfgs} == {"edge"} and {c.n_segments for c in cfgs} == {3, 4, 5}
    ep = simulate_episode("train-edge", 41, 0)
    assert ep.actions and all(a.skill == "push" for a in ep.actions)
    centres = ep.boxes.mean(axis=2)  # (F, N, 3)
    fell = [(t, a.segment) for t, a in enumerate(ep.actions) if centres[t + 1, a.segment, 2] < -0.1]
    assert fell  # what no other split shows
    boundary, contact = relation_index("boundary"), relation_index("contact")
    for t, seg in fell:
        assert centres[t, seg, 2] > 0.0  # on the table before that push
        assert not ep.relations[t + 1, seg, 0, boundary] and not ep.relations[t + 1, seg, 0, contact]


def test_a_dataset_made_by_other_generator_code_is_not_resumed(tmp_path, monkeypatch):
    import json

    from rdmemory.data import generate as gen

    out = tmp_path / "d"
    cfg = gen.GenerateConfig(split="train", episodes=1, workers=1, seed=0, out=str(out))
    gen.prepare_output(cfg)
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["generator"] == gen.generator_fingerprint()
    monkeypatch.setattr(gen, "generator_fingerprint", lambda: "0" * 16)  # as if the scenarios had changed
    gen.prepare_output(cfg)  # no episode written yet: the manifest is just renewed
    assert json.loads((out / "dataset.json").read_text())["generator"] == "0" * 16
    (out / "ep_000000.h5").write_bytes(b"an episode of the old code")
    monkeypatch.setattr(gen, "generator_fingerprint", lambda: "1" * 16)
    with pytest.raises(ValueError, match="other simulator or scenario code"):
        gen.prepare_output(cfg)
    assert (out / "ep_000000.h5").read_bytes() == b"an episode of the old code"  # nothing lost


def test_the_fingerprint_reads_code_not_comments_or_docstrings():
    from rdmemory.data.generate import code_text

    source = 'def f(x):\n    """Half of x."""\n    return x / 2  # exact\n\nLIMIT = 0.3  # m\n'
    reworded = 'def f(x):\n    """Half of x, in the same unit."""\n    # x is finite\n    return x / 2\n\nLIMIT = 0.3\n'
    assert code_text(source) == code_text(reworded)
    assert code_text(source) != code_text(source.replace("0.3", "0.25"))
    assert code_text(source) != code_text(source.replace("x / 2", "x / 3"))
    only_a_docstring = 'def g():\n    """Nothing yet."""\n'
    assert code_text(only_a_docstring) != code_text('def g():\n    return 1\n')
