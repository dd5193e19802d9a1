"""The paper-scale configuration builds with a random-init DINOv2 and runs a reduced forward."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from moremouse.cameras import sphere_rig
from moremouse.models import MoReMouseNet

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs" / "model"


def expected_decoder_params(P=64, C=512, layers=12, inner=16 * 64, ctx=768, out=80, up=2, mlp=4):
    self_attn = 3 * C * inner + inner * C + C
    cross_attn = C * inner + 2 * ctx * inner + inner * C + C
    ff = C * mlp * C + mlp * C + mlp * C * C + C
    block = self_attn + cross_attn + ff + 3 * 2 * C
    return 3 * P * P * C + layers * block + 2 * C + C * out * up * up + out


@pytest.mark.slow
def test_paper_config_shapes_and_reduced_forward():
    torch.manual_seed(0)
    cfg = OmegaConf.load(CONFIGS / "paper.yaml")
    cfg.encoder.pretrained = None
    net = MoReMouseNet.from_config(cfg)
    counts = net.num_parameters()
    assert counts["decoder"] == expected_decoder_params()
    assert 86_000_000 < counts["encoder"] < 87_000_000  # dinov2-base (ViT-B/14)
    assert net.decoder.tokens.shape == (1, 3 * 64 * 64, 512) and len(net.decoder.blocks) == 12
    trunk = [m for m in net.field.trunk if isinstance(m, torch.nn.Linear)]
    assert len(trunk) == 10 and trunk[0].in_features == 3 * 80 and all(m.out_features == 64 for m in trunk)
    assert net.renderer.num_samples == 128 and net.renderer.radius == 0.87 and net.renderer.density_bias == -1.0

    # One transformer layer keeps CPU time low; every tensor shape stays the paper's.
    net.decoder.blocks = net.decoder.blocks[:1]
    net.eval()
    cams = sphere_rig(1, resolution=378)
    ys, xs = torch.meshgrid(torch.arange(185, 193) + 0.5, torch.arange(185, 193) + 0.5, indexing="ij")
    pix = torch.stack([xs, ys], -1).view(1, 64, 2)  # an 8x8 patch at the image centre
    with torch.no_grad():
        tokens = net.encoder(torch.rand(1, 378, 378, 3))
        assert tokens.shape == (1, 1 + 27 * 27, 768)
        tri = net.decoder(tokens)
        assert tri.shape == (1, 3, 80, 128, 128)
        out = net.render(tri, cams, pixels=pix)
    assert out["rgb"].shape == (1, 1, 64, 3) and out["embedding"].shape == (1, 1, 64, 3)
    assert torch.isfinite(out["depth"]).all() and (out["opacity"] > 0).all()


def test_no_embedding_variant_composes():
    with initialize_config_module("moremouse.configs", version_base=None):
        cfg = compose(config_name="model/no_embedding", overrides=["model.encoder.pretrained=null"])
    assert cfg.model.field.embedding_channels == 0 and cfg.model.decoder.plane_size == 64
    assert cfg.model.encoder.pretrained is None
