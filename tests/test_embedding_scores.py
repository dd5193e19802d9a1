"""Embedding scores: PSNR inside the mask and the correspondence error in mm (moremouse.metrics.embedding)."""

import math

import pytest
import torch

from moremouse.metrics.embedding import correspondence_error, masked_psnr, nearest_vertices, unproject_depth

pytestmark = pytest.mark.usefixtures("one_thread")


def test_masked_psnr_scores_only_masked_pixels():
    target = torch.zeros(2, 8, 8, 3)
    pred = target.clone()
    pred[:, :4] = 1.0  # wrong everywhere in the top half
    mask = torch.zeros(2, 8, 8, 1)
    mask[0, 4:] = 1  # image 0: only the correct bottom half counts
    mask[1, :] = 1   # image 1: all pixels, half of them wrong by 1 -> mse 0.5
    out = masked_psnr(pred, target, mask)
    assert out[0] == math.inf
    assert out[1].item() == pytest.approx(10 * math.log10(2.0), rel=1e-5)
    assert math.isnan(masked_psnr(pred, target, torch.zeros(2, 8, 8, 1))[0].item())
    # float64 images are scored in float64 (a 1e-9 error is not rounded away to +inf)
    half = target.double() + 0.5
    fine = masked_psnr(half + 1e-9, half, mask)
    assert fine.dtype == torch.float64 and fine[1].item() == pytest.approx(180.0, rel=1e-6)


def test_nearest_vertices():
    vc = torch.tensor([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    q = torch.tensor([[0.9, 0.1, 0], [0.1, 0.8, 0.0], [0.0, 0.1, 0.1]])
    assert nearest_vertices(q, vc, chunk=2).tolist() == [1, 2, 0]


@pytest.fixture(scope="module")
def scene():
    """A posed procedural mouse in the scene frame with its positions as 'embedding' colours."""
    from moremouse.cameras.rigs import orthogonal_eval_rig
    from moremouse.data.sources import MeshBodySource
    from moremouse.evaluation.embedding_scores import EmbeddingScorer
    from moremouse.registry import build

    body = build("body", "procedural")
    rest = body.rest_vertices
    colors = (rest - rest.min(0).values) / (rest.max(0).values - rest.min(0).values)
    src = MeshBodySource(body, body.rest_params(1), build("renderer", "mesh"), center="centroid",
                         embedding_colors=colors)
    cams = orthogonal_eval_rig(resolution=64, views=("front", "left"))
    return src, EmbeddingScorer(src), cams


def test_unprojected_depth_matches_the_rasterized_surface(scene):
    src, scorer, cams = scene
    out = src.render_scene(0, cams)
    pts_depth = unproject_depth(out["depth"], cams)
    pts_raster = scorer.surface_points(0, cams)
    m = out["mask"][..., 0] > 0.99
    assert m.sum() > 100
    err_mm = (pts_depth[m] - pts_raster[m]).norm(dim=-1) * 180
    assert float(err_mm.median()) < 0.5


def test_correspondence_error_is_small_for_the_true_embedding_and_large_for_a_flat_one(scene):
    src, scorer, cams = scene
    out = src.render_scene(0, cams)
    true = scorer.score(0, cams, out["embedding"], out["embedding"], out["mask"])
    flat = out["embedding"].clone()
    m = out["mask"] > 0.5
    flat[m.expand_as(flat)] = 0.5  # one uniform colour on the mouse
    bad = scorer.score(0, cams, flat, out["embedding"], out["mask"])
    assert (true["corr_mm"] < 3.0).all(), true["corr_mm"]  # floor: antialiased edges, nearest-vertex snap
    assert (bad["corr_mm"] > 8 * true["corr_mm"]).all(), (bad["corr_mm"], true["corr_mm"])
    assert (true["emb_psnr"] == math.inf).all() and (bad["emb_psnr"] < 20).all()


def test_correspondence_error_in_mm_for_a_known_offset():
    # two vertices 1 unit apart; every pixel predicts vertex 1's colour but sees vertex 0's point
    vc = torch.tensor([[0.0, 0, 0], [1.0, 1, 1]])
    vp = torch.tensor([[0.0, 0, 0], [1.0, 0, 0]])
    pred = torch.ones(1, 4, 4, 3)
    pts = torch.zeros(1, 4, 4, 3)
    err = correspondence_error(pred, torch.ones(1, 4, 4, 1), pts, vc, vp, mm_per_unit=180.0)
    assert err.item() == pytest.approx(180.0)
