"""Shared helpers: the OBJ reader (vertex order and UV indexing kept) and the image helpers."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from moremouse.utils.images import save_png, tile_grid, to_uint8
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
