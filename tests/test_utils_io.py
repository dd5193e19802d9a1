"""Shared helpers: the OBJ reader (vertex order and UV indexing kept) and the image helpers."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from moremouse.errors import ConfigError
from moremouse.utils.images import background_color, save_png, tile_grid, to_uint8
from moremouse.utils.obj import read_obj_mesh

# two triangles sharing an edge; the shared vertices have two UVs each (a UV seam)
OBJ = """v 0 0 0
v 1 0 0
v 0 1 0
v 1 1 0
vt 0 0
vt 1 0
vt 0 1
vt 1 1
vt 0.5 0.5
vt 0.25 0.75
f 1/1 2/2 3/3
f 2/5 4/4 3/6
"""


def test_obj_keeps_vertices_and_separate_uv_indices(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text(OBJ)
    m = read_obj_mesh(p)
    assert m["vertices"].shape == (4, 3) and m["vertices"].dtype == np.float32
    np.testing.assert_array_equal(m["faces"], [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(m["uv_faces"], [[0, 1, 2], [4, 3, 5]])
    assert m["uvs"].shape == (6, 2)
    assert read_obj_mesh(p, dtype=np.float64)["vertices"].dtype == np.float64


@pytest.mark.parametrize("text, match", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n", "only triangle faces"),
    ("v 0 0 zero\nf 1 1 1\n", r"m.obj:1: malformed line"),
    ("v 0 0 0\nv 1 0 0\nf 1 2 3\n", "indexing 2 vertices"),
    ("# nothing\n", "expected 'v' and 'f' lines"),
])
def test_obj_bad_input_names_the_file(tmp_path, text, match):
    p = tmp_path / "m.obj"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_obj_mesh(p)
    with pytest.raises(FileNotFoundError, match="Google mouse mesh not found"):
        read_obj_mesh(tmp_path / "missing.obj", what="Google mouse mesh")


def test_save_png_gray_and_rgb(tmp_path):
    gray = np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4, 1)
    save_png(tmp_path / "g.png", gray, keep_gray=True, compress_level=1)
    save_png(tmp_path / "rgb.png", gray)
    with Image.open(tmp_path / "g.png") as im:
        assert im.mode == "L"
        np.testing.assert_array_equal(np.asarray(im), to_uint8(gray, rgb=False)[..., 0])
    with Image.open(tmp_path / "rgb.png") as im:
        assert im.mode == "RGB" and np.asarray(im).shape == (3, 4, 3)
    with pytest.raises(ValueError, match="expected"):
        save_png(tmp_path / "bad.png", np.zeros((3, 4, 2)), keep_gray=True)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file left


def test_tile_grid_resizes_to_size():
    a, b = np.ones((8, 10, 3), np.float32), np.zeros((4, 5), np.float32)
    g = tile_grid([[a, b]], pad=1, size=(4, 5), resample="bilinear")
    assert g.shape == (1 + 4 + 1, 1 + 2 * (5 + 1), 3)
    assert (g[1:5, 1:6] == 255).all() and (g[1:5, 7:12] == 0).all() and (g[0] == 255).all()
    with pytest.raises(ValueError, match="resample"):
        tile_grid([[a]], resample="cubic")


def test_background_color_is_one_rule_for_every_user():
    import torch

    from moremouse.models.nerf_renderer import NeRFRenderer

    assert background_color("white") == (1.0, 1.0, 1.0) and background_color("black") == (0.0, 0.0, 0.0)
    assert background_color(0.25) == (0.25, 0.25, 0.25) == background_color([0.25])
    assert background_color([0.86, 0.86, 0.87]) == (0.86, 0.86, 0.87)  # exact values, not float32-rounded
    assert background_color(torch.tensor([0.0, 0.5, 1.0])) == (0.0, 0.5, 1.0)
    assert background_color(np.array([1, 0, 0])) == (1.0, 0.0, 0.0)
    for bad in ("pink", [0.1, 0.2], [0.1, 0.2, 0.3, 0.4], [0.0, 1.5, 0.0], -0.1, float("nan"), None):
        with pytest.raises(ConfigError, match="background") as info:
            background_color(bad)
        assert isinstance(info.value, ValueError) and "\n" not in str(info.value)
    # the network's renderer follows the same rule (grey levels and the [0, 1] range included)
    assert NeRFRenderer(background=0.5).background == (0.5, 0.5, 0.5)
    with pytest.raises(ConfigError, match="background"):
        NeRFRenderer(background=[2.0, 0.0, 0.0])


def test_one_decoder_for_data_images_and_photos(tmp_path):
    """decode_image reads data images as stored and photos with their EXIF orientation; the
    reconstruct inputs' photo reader is built on it (same pixels, uint8, alpha split off)."""
    from PIL import ImageOps

    from moremouse.errors import InputError
    from moremouse.reconstruct.inputs import read_photo
    from moremouse.utils.images import decode_image, read_image

    rng = np.random.default_rng(0)
    px = rng.integers(0, 256, (4, 6, 3), dtype=np.uint8)
    im = Image.fromarray(px)
    exif = im.getexif()
    exif[0x0112] = 6  # "rotate 90° clockwise to display"
    im.save(tmp_path / "turned.png", exif=exif)
    stored, mode = decode_image(tmp_path / "turned.png")
    assert mode == "RGB" and np.array_equal(to_uint8(stored), px)
    shown = np.asarray(ImageOps.exif_transpose(Image.open(tmp_path / "turned.png")))
    assert shown.shape == (6, 4, 3)
    assert np.array_equal(to_uint8(decode_image(tmp_path / "turned.png", orient=True)[0]), shown)
    rgb, alpha, notes = read_photo(tmp_path / "turned.png")
    assert rgb.dtype == np.uint8 and np.array_equal(rgb, shown) and alpha is None and notes == {"mode": "RGB"}
    # RGBA: the photo reader splits the alpha off; a fully opaque alpha is no mask
    a = np.zeros((4, 6), np.uint8)
    a[1:3, 2:5] = 255
    Image.fromarray(np.dstack([px, a])).save(tmp_path / "rgba.png")
    rgb, alpha, _ = read_photo(tmp_path / "rgba.png")
    assert np.array_equal(rgb, px) and np.array_equal(alpha, a / 255.0)
    assert np.array_equal(read_image(tmp_path / "rgba.png", channels=None)[..., 3], a / np.float32(255))
    # one error wording for every reader
    (tmp_path / "bad.png").write_bytes(b"\x89PNG broken")
    for read in (lambda p: read_image(p, "texture image"), read_photo):
        with pytest.raises(InputError, match=r"cannot read (texture )?image .*bad.png: unknown or damaged"):
            read(tmp_path / "bad.png")
