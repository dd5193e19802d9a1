"""The real UV texture on the MAMMAL body (``body.texture_path=real``) for the mesh scene source.

Loading, row order and the refusals run everywhere; rendering with the real texture skips without
the shared assets.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from moremouse.body.texture import MAMMAL_UV_TEXTURES, load_uv_texture
from moremouse.errors import ConfigError, InputNotFoundError
from moremouse.utils.config_checks import check_body_texture

pytestmark = pytest.mark.usefixtures("one_thread")

REAL_REL = MAMMAL_UV_TEXTURES["real"][0]
#: the real UV texture and the MAMMAL model it is laid out for
needs_real_texture = pytest.mark.assets(REAL_REL, "mammal_mouse/mouse_txt")


def test_rows_and_missing_file(tmp_path):
    img = np.zeros((4, 3, 3), np.uint8)
    img[:, :, 0] = np.arange(4)[:, None] * 60  # red grows down the rows
    path = tmp_path / "t.png"
    Image.fromarray(img).save(path)
    up = load_uv_texture(str(path))
    np.testing.assert_allclose(up, img / 255.0, atol=1e-6)
    np.testing.assert_allclose(load_uv_texture(str(path), "v_down"), img[::-1] / 255.0, atol=1e-6)
    with pytest.raises(ConfigError, match="texture_rows"):
        load_uv_texture(str(path), "upside")
    with pytest.raises(InputNotFoundError) as exc:
        load_uv_texture(str(tmp_path / "missing.png"))
    assert "missing.png" in str(exc.value) and "\n" not in str(exc.value)


def test_texture_needs_mammal_uvs(tmp_path):
    with pytest.raises(ConfigError, match="different UVs"):
        check_body_texture({"body": {"name": "procedural", "texture_path": "real"}})
    with pytest.raises(ConfigError, match="different UVs"):
        check_body_texture({"body": {"name": "google", "texture_rows": "v_down"}})
    with pytest.raises(InputNotFoundError, match="texture image not found"):
        check_body_texture({"body": {"name": "mammal", "texture_path": str(tmp_path / "none.png")}})
    check_body_texture({"body": {"name": "mammal", "texture_path": "real"}})  # a named asset texture
    check_body_texture({"body": {"name": "procedural", "resolution": 1.3}})


def test_render_cli_refuses_procedural_with_texture(tmp_path):
    """``moremouse-render body=procedural +body.texture_path=real``: one line before any work."""
    from hydra import compose, initialize_config_module

    from moremouse.cli.render import render_dataset

    with initialize_config_module("moremouse.configs", version_base="1.3"):
        cfg = compose("render", overrides=["body=procedural", "+body.texture_path=real",
                                           f"paths.data_dir={tmp_path / 'data'}", "paths.output_dir=."])
    with pytest.raises(ConfigError, match="MAMMAL's UV layout"):
        render_dataset(cfg)
    assert not (tmp_path / "data").exists()


@pytest.fixture(scope="module")
def real_body(assets_root):
    from moremouse.registry import build

    return build("body", "mammal", drop_mouth_interior=False, texture_path="real")


@needs_real_texture
def test_real_texture_is_the_asset_image_flipped(real_body, assets_root):
    img = np.asarray(Image.open(assets_root / REAL_REL).convert("RGB"), np.float32) / 255.0
    np.testing.assert_allclose(real_body.texture.numpy(), img[::-1], atol=1e-6)


def _lum_corr(rgb, alpha, tiles):
    out = []
    for k in range(len(rgb)):
        m = alpha[k, ..., 0] > 0.99
        out.append(np.corrcoef(rgb[k][m].mean(1), tiles[k][m].mean(1))[0, 1])
    return float(np.mean(out))


@needs_real_texture
def test_real_texture_matches_the_real_frames(real_body, assets_root):
    """The frame-0 fit rendered with the real texture looks like the real tiles inside its mask, and
    much more so than with the rows read the other way (the check that fixed v_down)."""
    from moremouse.capture.real import frame0_cameras, load_frame0_fit, load_frame0_tiles
    from moremouse.registry import build

    views = [2, 3]
    cams = frame0_cameras(assets_root)[views].resized(320, 284)
    tiles = np.stack([np.asarray(Image.fromarray(t).resize((320, 284), Image.BILINEAR), np.float32) / 255.0
                      for t in load_frame0_tiles(assets_root)[views]])
    v = torch.as_tensor(load_frame0_fit(assets_root)["vertices"], dtype=torch.float32)
    r = build("renderer", "mesh", soft_silhouette=False)
    b = real_body
    good = r(v, b.faces, cams, uvs=b.uvs, uv_faces=b.uv_faces, texture=b.texture)
    flipped = r(v, b.faces, cams, uvs=b.uvs, uv_faces=b.uv_faces, texture=b.texture.flip(0))
    c_good = _lum_corr(good["rgb"].numpy(), good["alpha"].numpy(), tiles)
    c_flip = _lum_corr(flipped["rgb"].numpy(), flipped["alpha"].numpy(), tiles)
    print(f"luminance correlation with the real tiles: {c_good:.3f} (v_down) vs {c_flip:.3f} (v_up)")
    assert c_good > 0.6 and c_good > c_flip + 0.2


@needs_real_texture
def test_mesh_source_renders_with_the_real_texture(real_body):
    """The dense-view mesh source draws its pixels from the real texture (not the procedural fur)."""
    from scipy.spatial import cKDTree

    from moremouse.cameras.rigs import orthogonal_eval_rig
    from moremouse.data.sources import MeshBodySource
    from moremouse.registry import build

    renderer = build("renderer", "mesh", soft_silhouette=False)
    cams = orthogonal_eval_rig(resolution=96)[[0, 2]]

    def render(body):
        src = MeshBodySource(body, body.rest_params(1), renderer, center="centroid",
                             embedding_colors=torch.zeros(body.num_vertices, 3))
        return src.render_scene(0, cams)

    real, fur = render(real_body), render(build("body", "mammal", drop_mouth_interior=False))
    m = real["mask"][..., 0] > 0.99
    fg = real["rgb"][m].numpy()
    assert len(fg) > 300 and torch.equal(real["mask"], fur["mask"])
    tex = real_body.texture.reshape(-1, 3).numpy()
    dist, _ = cKDTree(tex).query(fg)  # every foreground pixel is (a blend of) real-texture texels
    assert np.median(dist) < 0.01 and dist.mean() < 0.03
    assert (real["rgb"][m] - fur["rgb"][m]).abs().mean() > 0.02  # and not the procedural fur
