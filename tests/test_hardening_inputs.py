"""Bad checkpoints give one clear line naming the file; a checkpoint loads without the DINOv2 files;
the evaluation method keeps a handed-in network on its device (issue #11 §3, issue #10 §4)."""

import copy

import pytest
import torch

from moremouse.baselines.moremouse_method import MoReMouseMethod, dinov2_config_from_state, load_network
from moremouse.errors import MoReMouseError
from moremouse.utils.checkpoint import CheckpointError, load_state_dict_checked, load_torch_file

pytestmark = pytest.mark.usefixtures("one_thread")

MODEL = {"encoder": {"name": "vit_tiny", "image_size": 32, "patch_size": 8, "dim": 32, "depth": 1, "heads": 2},
         "decoder": {"name": "transformer", "plane_size": 4, "channels": 32, "num_layers": 1, "num_heads": 2,
                     "head_dim": 16, "out_channels": 8, "upsample": 2},
         "field": {"name": "multihead_mlp", "radius": 0.87, "width": 16, "trunk_layers": 1, "head_layers": 1,
                   "embedding_channels": 3, "heads": ["density", "features"]},
         "renderer": {"name": "nerf", "radius": 0.87, "num_samples": 4, "background": "white"},
         "render_resolution": 8}
SMALL_DINO = dict(hidden_size=64, num_hidden_layers=2, num_attention_heads=1, patch_size=8, image_size=32)


def save_checkpoint(path, model_cfg, saved_cfg=None):
    """A Lightning-like checkpoint of a random-init MoReMouseNet built from ``model_cfg`` whose
    hyper-parameters say ``saved_cfg`` (default: the same config)."""
    from moremouse.models import MoReMouseNet

    torch.manual_seed(0)
    net = MoReMouseNet.from_config(model_cfg)
    torch.save({"state_dict": {f"net.{k}": v for k, v in net.state_dict().items()},
                "hyper_parameters": {"model": saved_cfg or model_cfg}, "global_step": 3}, path)
    return net


@pytest.fixture(scope="module")
def good_ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "last.ckpt"
    save_checkpoint(path, MODEL)
    return path


def _one_line(exc, path):
    msg = str(exc)
    assert "\n" not in msg and str(path) in msg and "weights_only=False" not in msg, msg
    assert isinstance(exc, MoReMouseError)
    return msg


@pytest.mark.parametrize("damage", ["empty", "truncated", "junk", "object"])
def test_bad_checkpoint_is_one_line_naming_the_file(tmp_path, good_ckpt, damage):
    bad = tmp_path / f"{damage}.ckpt"
    data = good_ckpt.read_bytes()
    if damage == "object":  # needs a Python class to unpickle: refused, never run
        torch.save({"state_dict": {}, "x": torch.nn.Linear(1, 1)}, bad)
    else:
        bad.write_bytes({"empty": b"", "truncated": data[: len(data) // 2], "junk": b"not a checkpoint" * 8}[damage])
    with pytest.raises(CheckpointError) as ei:
        load_network(str(bad))
    msg = _one_line(ei.value, bad)
    if damage == "object":
        assert "refusing" in msg and "torch.nn.modules.linear.Linear" in msg


def test_missing_checkpoint_is_input_not_found(tmp_path):
    with pytest.raises(FileNotFoundError) as ei:
        load_torch_file(tmp_path / "nope.ckpt")
    _one_line(ei.value, tmp_path / "nope.ckpt")


def test_architecture_mismatch_names_the_first_keys(tmp_path):
    other = copy.deepcopy(MODEL)
    other["encoder"]["dim"] = 48  # the config now asks for a wider encoder than the weights hold
    path = tmp_path / "mismatch.ckpt"
    save_checkpoint(path, MODEL, saved_cfg=other)
    with pytest.raises(CheckpointError) as ei:
        load_network(str(path))
    msg = _one_line(ei.value, path)
    assert "shape mismatches" in msg and "encoder.cls: checkpoint [1, 1, 32] vs model [1, 1, 48]" in msg


def test_checkpoint_config_that_does_not_build_is_one_line(tmp_path):
    path = tmp_path / "future.ckpt"
    save_checkpoint(path, MODEL, saved_cfg={**MODEL, "future_option": 1})
    with pytest.raises(CheckpointError, match="its model config does not build here .*future_option") as ei:
        load_network(str(path))
    _one_line(ei.value, path)


def test_state_dict_missing_and_unexpected_keys():
    net = torch.nn.Linear(2, 2)
    with pytest.raises(CheckpointError, match=r"1 missing keys \(bias\); 1 unexpected keys \(extra\)"):
        load_state_dict_checked(net, {"weight": torch.zeros(2, 2), "extra": torch.zeros(1)}, "x.ckpt")


def test_good_checkpoint_loads(good_ckpt):
    net = load_network(str(good_ckpt))
    assert not net.training and net.encoder.out_dim == 32


@pytest.mark.parametrize("swiglu", [False, True])
def test_dinov2_checkpoint_loads_without_the_dinov2_files(tmp_path, swiglu):
    """Trained from a DINOv2 folder that this machine lacks: the checkpoint alone rebuilds the net."""
    arch = dict(SMALL_DINO, use_swiglu_ffn=swiglu, mlp_ratio=3)
    trained = copy.deepcopy(MODEL)
    trained["encoder"] = {"name": "dinov2", "pretrained": None, "image_size": 32, "config": arch}
    saved = copy.deepcopy(trained)
    saved["encoder"] = {"name": "dinov2", "pretrained": str(tmp_path / "no_such_dinov2"), "image_size": 32}
    path = tmp_path / "dino.ckpt"
    ref = save_checkpoint(path, trained, saved_cfg=saved)
    net = load_network(str(path))
    for k, v in ref.state_dict().items():
        assert torch.equal(net.state_dict()[k], v), k
    cfg = net.encoder.model.config
    assert (cfg.hidden_size, cfg.num_hidden_layers, cfg.patch_size, cfg.use_swiglu_ffn) == (64, 2, 8, swiglu)
    x = torch.rand(1, 32, 32, 3)
    assert torch.allclose(net.encoder(x), ref.eval().encoder(x), atol=1e-6)


def test_dinov2_base_architecture_is_read_off_the_weights():
    from transformers import Dinov2Config, Dinov2Model

    from moremouse.models.encoders import DINOV2_BASE

    base = dict(DINOV2_BASE, num_hidden_layers=1)  # full width, one layer: fast
    state = {f"encoder.model.{k}": v for k, v in Dinov2Model(Dinov2Config(**base)).state_dict().items()}
    got = dinov2_config_from_state(state)
    assert {k: got[k] for k in ("hidden_size", "num_attention_heads", "mlp_ratio", "patch_size", "image_size")} == \
        {k: base[k] for k in ("hidden_size", "num_attention_heads", "mlp_ratio", "patch_size", "image_size")}


class _Tiny(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(2))


def test_method_keeps_the_networks_device():
    net = _Tiny().to("meta")  # stands in for a network trained on an accelerator
    method = MoReMouseMethod(net=net)
    assert method.device == torch.device("meta") and net.w.device.type == "meta"
    moved = MoReMouseMethod(net=_Tiny(), device="meta")  # an explicit device still moves it
    assert moved.device == torch.device("meta") and moved.net.w.device.type == "meta"


def test_method_from_checkpoint_defaults_to_cpu(good_ckpt):
    assert MoReMouseMethod(ckpt_path=str(good_ckpt)).device == torch.device("cpu")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_method_keeps_a_cuda_network_on_cuda(good_ckpt):
    net = load_network(str(good_ckpt)).cuda()
    method = MoReMouseMethod(net=net)
    assert next(method.net.parameters()).is_cuda and method.device.type == "cuda"
    from moremouse.registry import build_from_cfg

    cams = build_from_cfg("rig", {"name": "sphere", "num_views": 2, "resolution": 8})
    out = method.predict(torch.rand(32, 32, 3), torch.ones(32, 32, 1), cams)
    assert out["rgb"].shape == (2, 8, 8, 3) and out["rgb"].device.type == "cpu"


# -- errors that name the file (§3) ----------------------------------------------------------------
BINARY = b"\x89PNG\xff\xfe\x00\x01binary\x80\x81"


def _readers():
    from moremouse.body.google import _read_bones
    from moremouse.body.mammal_io import load_keypoint_mapper, load_txt
    from moremouse.cameras import Cameras
    from moremouse.cameras.readers import read_cameras, read_dannce_json
    from moremouse.capture.layout import read_json
    from moremouse.embedding.mesh import load_mesh_file
    from moremouse.utils.files import read_yaml
    from moremouse.utils.obj import read_obj_mesh

    return {"cameras.json": lambda p: read_cameras(str(p)), "dannce.json": lambda p: read_dannce_json(str(p)),
            "calib.toml": lambda p: read_cameras(str(p)), "cams.json": lambda p: Cameras.load(str(p)),
            "capture.json": lambda p: read_json(p, "capture metadata"), "mesh.ply": load_mesh_file,
            "mesh.obj": load_mesh_file, "fit.obj": read_obj_mesh, "config.yaml": read_yaml,
            "vertices.txt": lambda p: load_txt(p, (None, 3)), "mapper.json": lambda p: load_keypoint_mapper(p, 4, 4),
            "bones.csv": _read_bones, "calib.mat": lambda p: read_cameras(str(p))}


@pytest.mark.parametrize("name", sorted(_readers()))
def test_binary_input_names_the_file(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(BINARY)
    with pytest.raises(MoReMouseError) as ei:
        _readers()[name](p)
    msg = _one_line(ei.value, p)
    assert "codec can't decode" not in msg, msg


@pytest.mark.parametrize("name, text, match", [
    ("calib.toml", "[cam_0\nsize = [1, 2]\n", "not valid TOML"),
    ("cameras.json", '{"cameras": [', "not valid JSON .* line 1"),
    ("config.yaml", "a: [1,\n", "not valid YAML .* line 2"),
    ("mesh.ply", "garbage\n", "not a readable mesh file .*Not a ply file"),
])
def test_parse_errors_name_the_file(tmp_path, name, text, match):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(MoReMouseError, match=match) as ei:
        _readers()[name](p)
    _one_line(ei.value, p)


def test_empty_image_names_the_path(tmp_path):
    import numpy as np

    from moremouse.utils.images import save_png

    with pytest.raises(MoReMouseError, match=r"e\.png: cannot write an empty image \(shape \(0, 4, 3\)\)"):
        save_png(tmp_path / "e.png", np.zeros((0, 4, 3)))


def _shard(tmp_path):
    import numpy as np

    from moremouse.data.shards import ShardReader, write_shard

    split = tmp_path / "train"
    split.mkdir()
    views = {"rgb": np.full((2, 4, 4, 3), 0.5, np.float32), "mask": np.ones((2, 4, 4, 1), np.float32)}
    doc = write_shard(split, 0, [{"key": "s000007", "meta": {"frame": 7}, "views": views}])
    return split, doc, ShardReader


def test_corrupt_shard_member_names_shard_scene_and_member(tmp_path):
    split, doc, ShardReader = _shard(tmp_path)
    offset, size = doc["scenes"][0]["members"]["001.rgb.png"]
    tar = split / "shard-000000.tar"
    with open(tar, "r+b") as fh:  # damage the PNG's bytes in place (the tar size is unchanged)
        fh.seek(offset + 16)
        fh.write(b"\x00" * (size - 16))
    reader = ShardReader(split)
    assert reader.views(0, [0], ["rgb"])["rgb"].shape == (1, 4, 4, 3)  # the other views still read
    with pytest.raises(MoReMouseError) as ei:
        reader.views(0, [1], ["rgb"])
    msg = _one_line(ei.value, tar)
    assert "scene s000007" in msg and "member s000007.001.rgb.png" in msg and "moremouse-render" in msg


def test_corrupt_scene_metadata_names_the_member(tmp_path):
    split, doc, ShardReader = _shard(tmp_path)
    offset, size = doc["scenes"][0]["members"]["json"]
    with open(split / "shard-000000.tar", "r+b") as fh:
        fh.seek(offset)
        fh.write(b"\xff" * size)
    with pytest.raises(MoReMouseError, match=r"scene s000007, member s000007\.json: corrupt scene metadata"):
        ShardReader(split).meta(0)


# -- the OBJ reader keeps every vertex (§2) --------------------------------------------------------
UNREFERENCED_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n" \
                   "f 1/1 2/2 3/3\nf 1/4 3/3 5/2\n"


def test_mesh_file_keeps_unreferenced_vertices_in_file_order(tmp_path):
    import numpy as np

    from moremouse.embedding.mesh import load_mesh_file

    p = tmp_path / "m.obj"
    p.write_text(UNREFERENCED_OBJ)
    v, f = load_mesh_file(p)
    np.testing.assert_array_equal(v, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [0, 0, 1]])
    np.testing.assert_array_equal(f, [[0, 1, 2], [0, 2, 4]])


def test_obj_polygons_fan_triangulated_for_meshes_refused_otherwise(tmp_path):
    import numpy as np

    from moremouse.embedding.mesh import load_mesh_file
    from moremouse.utils.obj import read_obj_mesh

    p = tmp_path / "quad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf -4 -3 -1\n")
    v, f = load_mesh_file(p)
    assert v.shape == (4, 3)
    np.testing.assert_array_equal(f, [[0, 1, 2], [0, 2, 3], [0, 1, 3]])
    with pytest.raises(MoReMouseError, match="quad.obj:5: only triangle faces"):
        read_obj_mesh(p)


def test_ply_that_loses_vertices_is_refused_with_the_counts(tmp_path, monkeypatch):
    import numpy as np
    import trimesh

    from moremouse.embedding import mesh as mesh_mod

    p = tmp_path / "m.ply"
    trimesh.Trimesh(np.eye(3) + [[0, 0, 0], [0, 0, 0], [0, 0, 1]], [[0, 1, 2]], process=False).export(p)
    v, _ = mesh_mod.load_mesh_file(p)
    assert len(v) == 3
    monkeypatch.setattr(mesh_mod, "_declared_vertices", lambda path: 4)  # a reader that dropped one
    with pytest.raises(MoReMouseError, match="declares 4 vertices but the reader kept 3"):
        mesh_mod.load_mesh_file(p)


# -- 16-bit textures at full depth (§2) ------------------------------------------------------------
def test_16bit_gray_png_is_not_saturated(tmp_path):
    import numpy as np
    from PIL import Image

    from moremouse.body.mammal import load_texture
    from moremouse.capture.layout import read_png

    a = np.full((4, 5), 20000, np.uint16)
    a[0, 0] = 65535
    Image.fromarray(a).save(tmp_path / "t.png")
    tex = load_texture(tmp_path / "t.png")
    assert tex.shape == (4, 5, 3) and tex.dtype == np.float32
    assert tex[1, 1, 0] == pytest.approx(20000 / 65535, abs=1e-6) and tex[0, 0, 0] == 1.0
    assert read_png(tmp_path / "t.png", gray=True)[1, 1] == round(20000 / 65535 * 255)


def test_16bit_colour_png_keeps_16_bits(tmp_path):
    cv2 = pytest.importorskip("cv2")
    import numpy as np

    from moremouse.body.mammal import load_texture

    a = np.zeros((3, 4, 3), np.uint16)
    a[..., 0] = 1000  # red: 1000/65535; an 8-bit read would give 3/255 = 0.01176
    a[..., 1] = 1001  # green differs from red only below 8 bits
    a[..., 2] = 65535
    cv2.imwrite(str(tmp_path / "c.png"), a[..., ::-1])  # OpenCV writes BGR
    tex = load_texture(tmp_path / "c.png")
    assert tex[0, 0].tolist() == pytest.approx([1000 / 65535, 1001 / 65535, 1.0], abs=1e-7)


def test_8bit_image_reads_exactly(tmp_path):
    import numpy as np
    from PIL import Image

    from moremouse.utils.images import read_image, read_image_uint8

    a = (np.arange(48, dtype=np.uint8).reshape(4, 4, 3) * 5)
    Image.fromarray(a).save(tmp_path / "a.png")
    np.testing.assert_array_equal(read_image_uint8(tmp_path / "a.png"), a)
    np.testing.assert_allclose(read_image(tmp_path / "a.png"), a / 255.0, atol=1e-7)
    assert read_image(tmp_path / "a.png", channels=1).shape == (4, 4, 1)


@pytest.mark.slow
@pytest.mark.parametrize("cli", ["moremouse.cli.eval_real", "moremouse.cli.evaluate"])
def test_cli_prints_one_line_for_a_truncated_checkpoint(tmp_path, good_ckpt, cli):
    import os
    import subprocess
    import sys

    bad = tmp_path / "last.ckpt"
    bad.write_bytes(good_ckpt.read_bytes()[:1000])
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", cli, f"hydra.run.dir={tmp_path / 'h'}", f"ckpt={bad}",
                        f"out={tmp_path / 'ev'}"], capture_output=True, text=True, env=env, timeout=600)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr[-3000:]
    assert lines[0].startswith(f"error: {bad}: not a readable checkpoint, truncated or corrupt"), lines
