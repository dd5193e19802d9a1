import subprocess
import sys

import pytest

from moremouse.registry import KINDS, REGISTRY, Registry, RegistryError, build_from_cfg


def test_register_find_build():
    reg = Registry()
    reg._loaded = True  # isolated registry: no built-ins

    import torch.nn as nn

    @reg.register("loss", "dummy_l1")
    class L1(nn.Module):
        def __init__(self, weight=1.0):
            super().__init__()
            self.weight = weight

        def forward(self, pred, target):
            return 0.0

    assert reg.find("loss", "dummy_l1") is L1
    assert reg.build("loss", "dummy_l1", weight=2.0).weight == 2.0
    assert reg.entries("loss")["loss"]["dummy_l1"].origin == "module:test_registry"


def test_duplicate_key_is_error():
    reg = Registry()
    reg._loaded = True
    reg.add("rig", "x", object)
    with pytest.raises(RegistryError, match="duplicate rig key 'x'"):
        reg.add("rig", "x", int)


def test_unknown_key_lists_known():
    with pytest.raises(RegistryError) as ei:
        REGISTRY.find("rig", "no_such_rig")
    msg = str(ei.value)
    assert "sphere" in msg and "eval4" in msg


def test_unknown_kind():
    with pytest.raises(RegistryError, match="unknown component kind"):
        REGISTRY.find("nope", "x")


def test_build_from_cfg_refuses_target():
    with pytest.raises(RegistryError, match="_target_"):
        build_from_cfg("rig", {"_target_": "os.system", "name": "sphere"})
    cams = build_from_cfg("rig", {"name": "sphere", "num_views": 4, "resolution": 32})
    assert len(cams) == 4


def test_broken_plugin_is_reported_and_rest_works(monkeypatch):
    from importlib import metadata

    class EP:
        name = "broken"
        value = "nonexistent_pkg_xyz:register"
        dist = None

        def load(self):
            raise ImportError("No module named 'nonexistent_pkg_xyz'")

    class GoodEP:
        name = "good"
        value = "good_pkg:register"
        dist = None

        def load(self):
            return lambda registry: registry.add("rig", "good_rig", lambda: "ok")

    class EPs(list):
        def select(self, group):
            return self if group == "moremouse.plugins" else []

    monkeypatch.setattr(metadata, "entry_points", lambda: EPs([EP(), GoodEP()]))
    reg = Registry()
    reg.load()
    assert [f.name for f in reg.plugin_failures] == ["broken"]
    assert "nonexistent_pkg_xyz" in reg.plugin_failures[0].error
    assert reg.find("rig", "good_rig")() == "ok"
    assert reg.entries("rig")["rig"]["good_rig"].origin == "plugin:good_pkg"


@pytest.mark.slow
def test_every_kind_listed_by_cli():
    """Every kind is listed with exactly its registered components (none empty), each with its
    origin; a heading alone would also pass for a kind that lists nothing."""
    out = subprocess.run([sys.executable, "-m", "moremouse.cli.list_components"], capture_output=True, text=True,
                         check=True).stdout
    listed, kind = {}, None
    for line in out.splitlines():
        assert not line.startswith("plugin "), line  # a plug-in failed to load
        if not line.startswith(" "):
            kind = line.rstrip(":")
            assert line.endswith(":") and kind not in listed, line
            listed[kind] = {}
        elif line.strip() != "(none)":
            name, origin = line.split()[:2]
            listed[kind][name] = origin.strip("[]")
    assert sorted(listed) == sorted(KINDS)
    for kind in KINDS:
        assert listed[kind], f"kind {kind!r} lists no component"
        assert sorted(listed[kind]) == REGISTRY.keys(kind), kind
        assert all(o == "builtin" or o.startswith("plugin:") for o in listed[kind].values()), listed[kind]
    # one kind on its own: one "name<TAB>origin" line per component, in order
    one = subprocess.run([sys.executable, "-m", "moremouse.cli.list_components", "loss"], capture_output=True,
                         text=True, check=True).stdout.splitlines()
    assert one == [f"{k}\t{listed['loss'][k]}" for k in sorted(listed["loss"])] and len(one) >= 5


def test_load_leaves_heavy_dependencies_unimported():
    code = ("import sys; from moremouse.registry import REGISTRY; REGISTRY.load(); "
            "print(' '.join(m for m in ('lightning', 'torchmetrics', 'torchvision', 'transformers', 'lpips', "
            "'gsplat', 'skimage', 'potpourri3d', 'scipy', 'trimesh') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""


def test_deferred_builtins_register_their_keys():
    from moremouse.registry import DEFERRED_BUILTINS

    for kind, name in DEFERRED_BUILTINS:
        obj = REGISTRY.find(kind, name)
        assert REGISTRY.entries(kind)[kind][name].obj is obj
        assert REGISTRY.entries(kind)[kind][name].origin == "builtin"
    with pytest.raises(RegistryError) as ei:
        REGISTRY.find("system", "no_such_system")
    assert "moremouse" in str(ei.value)
