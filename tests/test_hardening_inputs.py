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
