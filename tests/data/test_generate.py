import json

import numpy as np
import pytest

from rdmemory.data.generate import GenerateConfig, generate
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
        ({"episodes": 0}, "episodes must be >= 1"),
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
