"""preprocess_input: mask centroid to the image centre, scale normalised, invertible transform."""

import pytest
import torch

from moremouse.cameras import sphere_rig
from moremouse.data import invert_points, preprocess_input, transform_intrinsics
from moremouse.data.preprocess import mask_centroid_extent


def _blob(h=64, w=80, cx=20.0, cy=45.0, rx=8.0, ry=5.0):
    ys, xs = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    m = (((xs - cx) / rx) ** 2 + ((ys - cy) / ry) ** 2 <= 1).float()[..., None]
    img = torch.ones(h, w, 3)
    img = img * (1 - m) + m * torch.tensor([0.2, 0.4, 0.6])
    return img, m


def test_centroid_moves_to_centre_and_extent_is_normalised():
    img, m = _blob()
    out, om, A = preprocess_input(img, m, fraction=0.6)
    assert out.shape == img.shape and om.shape == m.shape and A.shape == (3, 3)
    c, ext = mask_centroid_extent(om[None])
    assert torch.allclose(c[0], torch.tensor([40.0, 32.0]), atol=0.6)
    assert abs(ext.item() - 0.6 * 64) <= 2.0
    # the object colour survives, the outside is the background
    fg = om[..., 0] > 0.99
    assert torch.allclose(out[fg].mean(0), torch.tensor([0.2, 0.4, 0.6]), atol=0.02)
    assert torch.allclose(out[0, 0], torch.ones(3))


def test_output_size_background_and_batch():
    img, m = _blob()
    img2, m2 = _blob(cx=60.0, cy=15.0, rx=12.0, ry=9.0)
    out, om, A = preprocess_input(torch.stack([img, img2]), torch.stack([m, m2]), fraction=0.5, out_size=(32, 48),
                                  background=0.0, apply_mask=True)
    assert out.shape == (2, 32, 48, 3) and om.shape == (2, 32, 48, 1) and A.shape == (2, 3, 3)
    c, ext = mask_centroid_extent(om)
    assert torch.allclose(c, torch.tensor([[24.0, 16.0]] * 2), atol=0.6)
    assert torch.allclose(ext, torch.full((2,), 16.0), atol=1.5)
    assert out[:, 0, 0].abs().max() == 0  # black background when requested


def test_inverse_transform_and_camera_relation():
    img, m = _blob()
    _, _, A = preprocess_input(img, m, fraction=0.7)
    src = torch.tensor([[3.0, 4.0], [20.0, 45.0], [70.5, 10.25]])
    dst = src @ A[:2, :2].T + A[:2, 2]
    assert torch.allclose(invert_points(dst, A), src, atol=1e-4)
    assert torch.allclose(dst[1], torch.tensor([40.0, 32.0]), atol=0.6)  # the blob centre
    # a camera seeing the source image sees the output with K' = A K
    cams = sphere_rig(3, resolution=80, seed=1)
    X = torch.randn(10, 3) * 0.3
    uv, _ = cams.project(X)
    cams2 = type(cams)(transform_intrinsics(cams.K, A.expand(3, 3, 3)), cams.R, cams.t, 80, 64)
    uv2, _ = cams2.project(X)
    assert torch.allclose(uv2, uv @ A[:2, :2].T + A[:2, 2], atol=1e-3)


def test_bad_input_errors():
    img, m = _blob()
    with pytest.raises(ValueError, match="empty"):
        preprocess_input(img, torch.zeros_like(m))
    with pytest.raises(ValueError, match="does not match"):
        preprocess_input(img, m[:10])
