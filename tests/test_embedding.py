"""Geodesic embedding: geodesic accuracy, components, MDS/stress refinement, colours, cache."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest
import torch
import trimesh

from moremouse.embedding import cached_embedding, compute_embedding, embedding_to_colors, geodesic_matrix
from moremouse.embedding.geodesic import great_circle_distances
from moremouse.embedding.mds import classical_mds, guttman_step, pair_stats, threads_for
from moremouse.embedding.mesh import as_mesh_arrays, split_components
from moremouse.registry import build


@pytest.fixture(autouse=True)
def _one_thread_for_small_meshes():
    with threads_for(0):  # as compute_embedding does for small meshes
        yield


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=3, radius=2.0)  # 642 vertices


@pytest.fixture(scope="module")
def capsule():
    m = trimesh.creation.capsule(height=3.0, radius=0.5, count=[12, 12])
    return np.asarray(m.vertices), np.asarray(m.faces)


@pytest.fixture(scope="module")
def capsule_geodesics(capsule):
    return geodesic_matrix(*capsule)


def _rel_err(G, ref):
    off = ~np.eye(len(G), dtype=bool)
    return float(np.mean(np.abs(G - ref)[off] / ref[off]))


def test_heat_geodesics_match_great_circles(sphere):
    G = geodesic_matrix(sphere.vertices, sphere.faces, method="heat")
    ref = great_circle_distances(np.asarray(sphere.vertices), 2.0, np.arange(len(G)))
    assert G.dtype == np.float32 and G.shape == (642, 642)
    assert np.allclose(G, G.T) and np.all(np.diag(G) == 0)
    heat_err = _rel_err(G, ref)
    assert heat_err < 0.025  # measured 1.7 % (Dijkstra: 6.5 %)
    dij_err = _rel_err(geodesic_matrix(sphere.vertices, sphere.faces, method="dijkstra"), ref)
    assert heat_err < dij_err


def test_components_are_bridged():
    a = trimesh.creation.icosphere(subdivisions=1)
    b = trimesh.creation.icosphere(subdivisions=0, radius=0.5)
    b.vertices = b.vertices + [3.0, 0.0, 0.0]
    V = np.vstack([a.vertices, b.vertices, [[0.0, 0.0, 5.0]]])  # + one vertex used by no face
    F = np.vstack([a.faces, b.faces + len(a.vertices)])
    comps = split_components(*as_mesh_arrays(V, F))
    assert [len(c.vertices) for c in comps] == [42, 12, 1]
    gap = np.linalg.norm(a.vertices[:, None] - b.vertices[None], axis=-1).min()
    assert comps[1].bridge_length == pytest.approx(gap, abs=1e-9)  # closest vertex pair
    G = geodesic_matrix(V, F)
    assert np.isfinite(G).all() and np.allclose(G, G.T)
    hub, small = comps[0], comps[1]
    i, j = small.vertices[0], hub.vertices[5]
    b_full = small.vertices[small.bridge_local]
    # d(i, j) = d_small(i, b) + |b - a| + d_hub(a, j)
    expect = G[i, b_full] + small.bridge_length + G[small.bridge_hub, j]
    assert G[i, j] == pytest.approx(expect, rel=1e-5)
    euclid = np.linalg.norm(V[:, None] - V[None], axis=-1)
    Gd = geodesic_matrix(V, F, method="dijkstra")  # edge paths + bridges: never shorter than a chord
    assert np.isfinite(Gd).all() and np.all(Gd >= euclid - 1e-5)


def test_bad_mesh_input():
    with pytest.raises(ValueError, match="face indices"):
        geodesic_matrix(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="unknown geodesic method"):
        geodesic_matrix(np.eye(3), np.array([[0, 1, 2]]), method="exact")


def test_classical_mds_recovers_euclidean_points():
    X = np.random.default_rng(0).standard_normal((200, 3))
    G = np.linalg.norm(X[:, None] - X[None], axis=-1).astype(np.float32)
    st = pair_stats(classical_mds(G, dim=3), G)
    assert st.normalized_stress < 1e-4 and st.correlation > 0.99999


def test_guttman_stress_matches_pair_stats(capsule_geodesics):
    G = capsule_geodesics
    X = torch.as_tensor(classical_mds(G), dtype=torch.float32)
    _, raw = guttman_step(X, G, block=100)
    assert raw == pytest.approx(pair_stats(X, G, block=64).raw_stress, rel=1e-4)


def test_smacof_refinement_decreases_stress(capsule, capsule_geodesics):
    G = capsule_geodesics
    E0 = classical_mds(G)
    obj = build("embedding_loss", "stress", iterations=15, tol=0.0)
    E, hist = obj.refine(E0, G)
    assert len(hist) == 16
    assert all(b <= a + 1e-6 for a, b in zip(hist, hist[1:]))  # SMACOF is monotone
    final = pair_stats(E, G)
    assert final.normalized_stress == pytest.approx(hist[-1], rel=1e-3)
    assert final.normalized_stress < 0.8 * pair_stats(E0, G).normalized_stress
    assert final.normalized_stress < 0.08 and final.correlation > 0.99


def test_sampled_stress_refinement(capsule_geodesics):
    G = capsule_geodesics
    E0 = classical_mds(G)
    obj = build("embedding_loss", "sampled_stress", iterations=150, pairs=4096, lr=0.01, eval_every=150)
    E, hist = obj.refine(E0, G)
    assert len(hist) == 2 and hist[1] < hist[0]
    i, j = torch.tensor([0, 1]), torch.tensor([1, 1])
    Et = torch.tensor(E, dtype=torch.float32, requires_grad=True)
    obj.loss(Et, G, i, j).backward()  # differentiable, finite gradient even for i == j
    assert torch.isfinite(Et.grad).all()


def test_colors_hsv_value_one(capsule, capsule_geodesics):
    E = classical_mds(capsule_geodesics)
    rgb = embedding_to_colors(E, hue_range=(0.1, 0.7), saturation_range=(0.2, 1.0))
    assert rgb.shape == (len(E), 3) and rgb.dtype == np.float32
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0
    hsv = np.array([colorsys.rgb_to_hsv(*c) for c in rgb.astype(np.float64)])
    assert np.allclose(hsv[:, 2], 1.0, atol=1e-6)
    assert hsv[:, 0].min() >= 0.1 - 1e-4 and hsv[:, 0].max() <= 0.7 + 1e-4
    assert hsv[:, 1].min() == pytest.approx(0.2, abs=1e-4) and hsv[:, 1].max() == pytest.approx(1.0, abs=1e-4)
    # hue follows the capsule's long axis (the first principal component of E)
    assert abs(np.corrcoef(hsv[:, 0], capsule[0][:, 2])[0, 1]) > 0.95
    with pytest.raises(ValueError, match="hue_range"):
        embedding_to_colors(E, hue_range=(0.0, 2.0))


def test_compute_embedding_and_cache(capsule, tmp_path, monkeypatch):
    V, F = capsule
    opts = dict(loss={"name": "stress", "iterations": 5})
    res = cached_embedding(V, F, "capsule-test", root=tmp_path, **opts)
    assert res.embedding.shape == (len(V), 3) and res.colors.shape == (len(V), 3)
    assert res.method == "heat+stress" and 0 < res.stress < 0.15 and res.correlation > 0.98
    assert set(res.timings) == {"geodesics", "mds", "refine", "stats"}
    assert len(list(tmp_path.glob("*.npz"))) == 1

    import moremouse.embedding.api as api

    def fail(*a, **k):
        raise AssertionError("recomputed despite a cache entry")

    monkeypatch.setattr(api, "compute_embedding", fail)
    hit = cached_embedding(V, F, "capsule-test", root=tmp_path, **opts)
    np.testing.assert_array_equal(hit.embedding, res.embedding)
    np.testing.assert_array_equal(hit.colors, res.colors)
    assert hit.stress == res.stress and hit.history == res.history
    with pytest.raises(AssertionError, match="recomputed"):  # other options -> other key
        cached_embedding(V, F, "capsule-test", root=tmp_path, loss={"name": "stress", "iterations": 6})


def test_vertex_embedding_colors_of_body(tmp_path, monkeypatch):
    from moremouse.embedding import vertex_embedding_colors

    monkeypatch.setenv("MOREMOUSE_CACHE", str(tmp_path))
    m = trimesh.creation.icosphere(subdivisions=2)

    from conftest import static_body

    body = static_body(m.vertices, m.faces)
    c = vertex_embedding_colors(body, loss={"name": "stress", "iterations": 3})
    assert isinstance(c, torch.Tensor) and c.shape == (162, 3) and c.dtype == torch.float32
    assert 0.0 <= float(c.min()) and float(c.max()) <= 1.0
    assert len(list((tmp_path / "embeddings").glob(f"{body.mesh_key()}_*.npz"))) == 1
    assert torch.equal(vertex_embedding_colors(body, loss={"name": "stress", "iterations": 3}), c)


@pytest.mark.assets("mammal_mouse/mouse_txt")
def test_mammal_reduced_mesh(assets_root):
    d = assets_root / "mammal_mouse" / "mouse_txt"
    V = np.loadtxt(d / "vertices.txt")[np.loadtxt(d / "reduced_ids_1800.txt", dtype=np.int64)] * 100.0  # mm
    F = np.loadtxt(d / "reduced_face_1800.txt", dtype=np.int64)
    res = compute_embedding(V, F, loss={"name": "stress", "iterations": 10})
    assert res.num_components > 1  # the decimated mesh falls apart into many pieces
    assert np.isfinite(res.embedding).all()
    assert res.stress < 0.2 and res.correlation > 0.95
    assert res.history[-1] < res.history[0]
