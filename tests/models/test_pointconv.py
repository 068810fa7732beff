import numpy as np
import pytest
import torch

from rdmemory.models.pointconv import PointConvConfig, PointConvEncoder, farthest_point_sample


def test_fps_prefix_is_fps_of_the_subset():
    pts = np.random.default_rng(0).normal(size=(500, 3))
    order = farthest_point_sample(pts, 128)
    sub = pts[order]
    # Sampling 64 from the FPS-ordered 128 picks exactly its first 64: layers slice instead of sampling.
    np.testing.assert_array_equal(farthest_point_sample(sub, 64), np.arange(64))
    assert len(set(order.tolist())) == 128


def test_fps_spreads_points():
    pts = np.concatenate([np.zeros((100, 3)), np.ones((1, 3))])  # a far outlier must be picked second
    assert farthest_point_sample(pts, 2).tolist() == [0, 100]


def test_fps_pads_small_clouds_by_repeating():
    out = farthest_point_sample(np.random.default_rng(1).normal(size=(5, 3)), 12)
    assert out.shape == (12,) and set(out.tolist()) == set(range(5))


@pytest.mark.parametrize("pts, msg", [(np.zeros((0, 3)), "empty"), (np.full((4, 3), np.nan), "NaN"),
                                      (np.zeros((4, 2)), "shape")])
def test_fps_rejects_bad_clouds(pts, msg):
    with pytest.raises(ValueError, match=msg):
        farthest_point_sample(pts, 8)


def test_encoder_shapes_and_position_sensitivity():
    torch.manual_seed(0)
    enc = PointConvEncoder(PointConvConfig(centres=(32, 16), channels=(16, 16, 32)))
    x = torch.rand(2, 3, 128, 3)
    y = enc(x)
    assert y.shape == (2, 3, 32)
    # Moving a segment changes its feature: absolute position reaches the encoder's output.
    y2 = enc(x + torch.tensor([0.3, 0.0, 0.0]))
    assert (y - y2).abs().max() > 1e-3


def test_config_rejects_inconsistent_sizes():
    with pytest.raises(ValueError, match="centres"):
        PointConvConfig(centres=(256, 64))
