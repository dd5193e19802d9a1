"""Import directions between the sub-packages, read from every module's source with ``ast``
(imports inside functions count too):

* metrics never import the training losses or systems (the LPIPS network both use lives in
  ``moremouse.perceptual``);
* evaluation never imports the training systems;
* nothing outside ``moremouse.cli`` imports a CLI module, and no CLI imports another one
  (shared plumbing such as ``cli/_hydra.py`` is a helper, not a CLI).
"""

import ast
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - python 3.10
    import tomli as tomllib

SRC = Path(__file__).resolve().parents[1] / "src"
PYPROJECT = SRC.parent / "pyproject.toml"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set:
    """Absolute names of everything ``path`` imports (``from a import b`` gives a and a.b)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


MODULES = {module_name(p): imported_modules(p) for p in sorted((SRC / "moremouse").rglob("*.py"))}


def cli_modules() -> set:
    """The console-script modules named in pyproject.toml, plus any ``moremouse.cli`` module
    that defines ``main`` (a command of its own)."""
    scripts = tomllib.loads(PYPROJECT.read_text())["project"]["scripts"]
    names = {target.split(":")[0] for target in scripts.values()}
    for p in (SRC / "moremouse" / "cli").glob("*.py"):
        if any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in ast.parse(p.read_text()).body):
            names.add(module_name(p))
    return names


def inside(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def offenders(source_pkg: str, target_pkgs) -> list:
    return sorted(f"{mod} imports {imp}" for mod, imps in MODULES.items() if inside(mod, source_pkg)
                  for imp in imps if any(inside(imp, t) for t in target_pkgs))


def test_parser_sees_relative_and_lazy_imports(tmp_path):
    assert "moremouse.perceptual.lpips_net" in MODULES["moremouse.metrics.image"]
    assert "moremouse.data.targets.resize_targets" in MODULES["moremouse.evaluation.runner"]
    assert "moremouse.models.MoReMouseNet" in MODULES["moremouse.baselines.moremouse_method"]  # inside a function


@pytest.mark.parametrize("source, targets", [
    ("moremouse.metrics", ("moremouse.losses", "moremouse.systems")),
    ("moremouse.evaluation", ("moremouse.systems",)),
    ("moremouse.perceptual", ("moremouse.losses", "moremouse.metrics", "moremouse.systems")),
])
def test_import_direction(source, targets):
    assert offenders(source, targets) == []


def test_nothing_imports_a_cli():
    clis = cli_modules()
    assert {"moremouse.cli.train", "moremouse.cli.evaluate", "moremouse.cli.render"} <= clis
    outside = sorted(f"{mod} imports {imp}" for mod, imps in MODULES.items() if not inside(mod, "moremouse.cli")
                     for imp in imps if inside(imp, "moremouse.cli"))
    assert outside == []
    between = sorted(f"{mod} imports {imp}" for mod, imps in MODULES.items() if mod in clis
                     for imp in imps if any(inside(imp, c) for c in clis - {mod}))
    assert between == []


def test_old_lpips_path_is_the_shared_module():
    from moremouse.losses import lpips_net as old
    from moremouse.perceptual import lpips_net as new

    assert old is new
