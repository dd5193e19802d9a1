"""Issue #11 §5: every registry kind has an interface checked at registration, a plug-in that breaks
one is refused whole with one line, components refuse unknown options, ``renderer=gaussians``
renders the dense-view mesh source, and rigs are chosen by key in ``data.generation``."""

import pytest
import torch
from torch import nn

from moremouse.contracts import CONTRACTS, ContractError
from moremouse.errors import ConfigError
from moremouse.registry import KINDS, REGISTRY, Registry


def test_every_kind_has_a_contract_and_every_builtin_satisfies_it():
    assert set(CONTRACTS) == set(KINDS)
    assert "metric" not in KINDS  # registered but never looked up by key: removed
    from moremouse.contracts import contract_problem

    for kind, table in REGISTRY.entries().items():
        for name, entry in table.items():
            assert contract_problem(kind, entry.obj) is None, (kind, name)


def test_builtin_packages_exist():
    import importlib.util

    from moremouse.registry import BUILTIN_PACKAGES

    assert "moremouse.avatar" not in BUILTIN_PACKAGES
    assert all(importlib.util.find_spec(p) is not None for p in BUILTIN_PACKAGES)


class _WrongRenderer:  # the Gaussian splatter's call shape under the mesh-renderer kind
    def __call__(self, means, quats, scales, opacities, colors, cameras):
        return {}


@pytest.mark.parametrize("kind, obj, words", [
    ("renderer", _WrongRenderer, "must be called as (vertices, faces, cameras"),
    ("baseline", type("NoBase", (), {"predict": lambda self, *a: {}}), "must subclass moremouse.baselines.base"),
    ("loss", type("NotModule", (), {}), "must subclass torch.nn.Module"),
    ("scene_source", type("NoRender", (), {}), "lacks render_scene, num_frames"),
    ("body", lambda: None, "must be a class"),
])
def test_breaking_a_contract_is_refused_at_registration(kind, obj, words):
    reg = Registry()
    reg._loaded = True
    with pytest.raises(ContractError) as ei:
        reg.add(kind, "x", obj)
    assert words in str(ei.value) and "\n" not in str(ei.value)
    assert "x" not in reg._entries[kind]


def test_plugin_with_a_bad_component_is_refused_whole_in_one_line(monkeypatch):
    from importlib import metadata

    class EP:
        name, value, dist = "half_good", "half_good:register", None

        def load(self):
            def hook(registry):
                registry.add("rig", "fine_rig", lambda **kw: None)
                registry.add("renderer", "splat_like", _WrongRenderer)
            return hook

    class EPs(list):
        def select(self, group):
            return self if group == "moremouse.plugins" else []

    monkeypatch.setattr(metadata, "entry_points", lambda: EPs([EP()]))
    reg = Registry()
    reg.load()
    (failure,) = reg.plugin_failures
    assert failure.name == "half_good" and "ContractError" in failure.error and "\n" not in failure.error
    assert "fine_rig" not in reg._entries["rig"] and "splat_like" not in reg._entries["renderer"]
    from moremouse.cli.list_components import format_registry  # listed (process registry: format only)

    assert callable(format_registry)


def test_unknown_component_option_is_one_config_error():
    from moremouse.registry import build, build_from_cfg

    with pytest.raises(ConfigError, match=r"renderer 'mesh': unknown option soft_sigmaa; options: tile_size"):
        build("renderer", "mesh", soft_sigmaa=1.0)
    with pytest.raises(ConfigError, match="rig 'sphere': unknown option"):
        build_from_cfg("rig", {"name": "sphere", "num_view": 4})


def _scene(renderer, res=64):
    from moremouse.cameras import orthogonal_eval_rig
    from moremouse.data.generate import build_source

    gen = {"num_frames": 3, "source": {"name": "mesh_body", "background": "white", "center": "centroid"},
           "renderer": renderer}
    src = build_source(gen, {"name": "procedural"}, {"name": "synthetic"}, "cpu")
    return src.render_scene(1, orthogonal_eval_rig(resolution=res))


@pytest.mark.slow
def test_gaussians_renderer_renders_the_dense_view_mesh_source():
    """``data.generation.renderer.name=gaussians`` (a TypeError before): the mesh as flat Gaussians."""
    from omegaconf import OmegaConf

    from moremouse.configs import __path__ as cfg_path

    shipped = OmegaConf.to_container(OmegaConf.load(f"{cfg_path[0]}/renderer/gaussians.yaml"))
    g, m = _scene(shipped), _scene({"name": "mesh"})
    assert set(g) == set(m) and all(g[k].shape == m[k].shape for k in m)
    a, b = m["mask"][..., 0] > 0.5, g["mask"][..., 0] > 0.5
    assert (a & b).sum() / (a | b).sum() > 0.85
    empty = g["mask"][..., 0] < 1e-4
    assert empty.float().mean() > 0.5 and torch.allclose(g["rgb"][empty], torch.ones(3), atol=1e-3)  # white
    both = a & b
    assert (m["normal"][both] * g["normal"][both]).sum(-1).mean() > 0.9
    assert (g["embedding"] - m["embedding"]).abs().mean() < 0.05
    assert (g["depth"][~b] == 0).all() and (g["depth"][b] > 0).all()


def test_gaussians_renderer_takes_one_mesh_per_camera():
    from moremouse.cameras import orthogonal_eval_rig
    from moremouse.registry import build

    r = build("renderer", "gaussians", backend="torch")
    v = torch.tensor([[0.0, 0, 0], [0.3, 0, 0], [0, 0, 0.3]])
    f = torch.tensor([[0, 1, 2]])
    cams = orthogonal_eval_rig(resolution=24, views=("front", "left"))
    out = r(v.expand(2, 3, 3), f, cams, vertex_colors=torch.rand(2, 3, 3))
    assert out["rgb"].shape == (2, 24, 24, 3) and out["alpha"][0].max() > 0.5


def test_rig_is_chosen_by_key_in_the_generation_config():
    from moremouse.cameras.rigs import look_at  # noqa: F401
    from moremouse.data.plan import SceneSpec, scene_cameras

    gen = {"resolution": 32, "radius": 2.22, "fov_deg": 29.86,
           "train": {"views_per_scene": 4, "rig": {"name": "sphere", "include_poles": False}},
           "eval": {"rig": {"name": "eval4", "views": ["front", "left"]}}}
    tr = scene_cameras(gen, SceneSpec("k", "train", 0, 0, 7))
    assert len(tr) == 4 and tr.width == 32
    assert not torch.allclose(tr.centers[0], torch.tensor([0.0, 0.0, 2.22]))  # include_poles: the rig's option
    ev = scene_cameras(gen, SceneSpec("k", "eval", 0, 0, 0))
    assert ev.names == ["front", "left"]
    gen["train"]["rig"] = {"name": "dannce_like"}  # mm cameras at 1152x1024: refused, naming the key
    with pytest.raises(ConfigError, match=r"data.generation.train.rig: the rig must return Cameras of .* 32x32"):
        scene_cameras(gen, SceneSpec("k", "train", 0, 0, 7))
