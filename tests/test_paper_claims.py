"""Issue #11 §7: configuration claims that the paper supports, and the non-paper choices marked."""

from pathlib import Path

import pytest
import torch
import yaml

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "moremouse" / "configs"


def _yaml(name):
    return yaml.safe_load((CONFIGS / name).read_text())


def test_paper_smooth_l1_is_not_half_the_mse():
    """β = 1 on RGB in [0, 1] made the smooth-L1 term exactly 0.5·MSE; the paper's term 'penalizes
    large RGB discrepancies': with the shipped β errors above it count linearly."""
    from moremouse.registry import build

    term = _yaml("loss/paper.yaml")["terms"]["smooth_l1"]
    loss = build("loss", "smooth_l1", beta=term["beta"])
    g = torch.Generator().manual_seed(0)
    t = torch.rand(2, 16, 16, 3, generator=g)
    p = (t + 0.2 * torch.randn(t.shape, generator=g)).clamp(0, 1)  # a typical early-training error
    half_mse = 0.5 * (p - t).pow(2).mean()
    assert not torch.isclose(loss({"rgb": p}, {"rgb": t}), half_mse, rtol=0.05)
    torch_default = build("loss", "smooth_l1", beta=1.0)({"rgb": p}, {"rgb": t})
    assert torch.isclose(torch_default, half_mse)  # why β = 1 was wrong
    big, small = torch.full((1, 1, 1, 3), 0.5), torch.full((1, 1, 1, 3), 0.25)
    zero = torch.zeros(1, 1, 1, 3)
    ratio = loss({"rgb": big}, {"rgb": zero}) / loss({"rgb": small}, {"rgb": zero})
    assert 1.9 < ratio < 2.2  # linear for large errors (MSE: 4)


def test_colour_mapping_is_selectable_and_the_paper_one_differs():
    from moremouse.data.generate import build_source

    cols = {}
    for mapping in ("remapped", "paper"):
        gen = {"num_frames": 3, "source": {"name": "mesh_body", "color_mapping": mapping}, "renderer": {"name": "mesh"}}
        cols[mapping] = build_source(gen, {"name": "procedural"}, {"name": "synthetic"}, "cpu").embedding_colors
    assert not torch.allclose(cols["remapped"], cols["paper"], atol=1e-2)
    # the paper's S = PCA2 over [0, 1] reaches white (saturation 0, value 1); ours keeps saturation >= 0.25
    sat = lambda c: 1 - c.min(1).values / c.max(1).values  # noqa: E731
    assert sat(cols["paper"]).min() < 0.01 and sat(cols["remapped"]).min() > 0.24
    from moremouse.errors import ConfigError

    gen["source"]["color_mapping"] = "rainbow"
    with pytest.raises(ConfigError, match="color_mapping must be one of remapped, paper"):
        build_source(gen, {"name": "procedural"}, {"name": "synthetic"}, "cpu")


def test_paper_data_uses_the_paper_placement():
    assert _yaml("data/paper.yaml")["generation"]["source"]["center"] == "origin"
    assert _yaml("experiment/paper_full.yaml")["defaults"][-1] == {"override /body": "mammal"}


def test_no_config_calls_a_non_paper_choice_the_papers():
    model = (CONFIGS / "model" / "paper.yaml").read_text()
    assert "as in the paper" not in model.split("frame: world")[0].rsplit("# reconstruction frame", 1)[-1]
    full = (CONFIGS / "experiment" / "paper_full.yaml").read_text()
    for choice in ("weight_decay", "betas", "gradient_clip_val", "precision"):
        assert choice in full  # each of the non-paper optimiser / trainer values is marked where it is set
    mammal = (CONFIGS / "body" / "mammal.yaml").read_text()
    assert "13059" in mammal and "13060" in mammal
