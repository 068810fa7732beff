import numpy as np
import pytest
import torch

from rdmemory.models.pointconv import PointConvConfig, PointConvEncoder, farthest_point_sample, square_distances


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


def test_square_distances_are_cdists_squared():
    a, b = torch.randn(2, 40, 3), torch.randn(2, 70, 3)
    torch.testing.assert_close(square_distances(a, b), torch.cdist(a, b).square(), atol=1e-5, rtol=1e-5)
    assert (square_distances(a, a) >= 0).all()  # the expansion's rounding never goes below zero


def test_encoder_learns_the_same_whether_or_not_the_points_carry_a_gradient():
    """The grouping and density skip autograd for points without a gradient; with one, they keep it."""
    torch.manual_seed(0)
    enc = PointConvEncoder()
    pts = torch.from_numpy(np.stack([c[farthest_point_sample(c, 128)] for c in np.random.default_rng(0).normal(
        size=(3, 200, 3)) * 0.05])).float()
    out = enc(pts)
    out.square().sum().backward()
    grads = [p.grad.clone() for p in enc.parameters()]
    enc.zero_grad()
    moving = pts.clone().requires_grad_(True)
    out2 = enc(moving)
    out2.square().sum().backward()
    torch.testing.assert_close(out2, out)
    for g, p in zip(grads, enc.parameters(), strict=True):
        torch.testing.assert_close(p.grad, g)
    assert moving.grad is not None and moving.grad.abs().sum() > 0  # a gradient reaches the points through all of it
