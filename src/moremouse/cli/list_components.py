"""``moremouse-list``: every registered component per kind, with its origin."""

from __future__ import annotations

import argparse
import sys

from ..registry import REGISTRY


def component_status(obj) -> str:
    """A component's own availability line (``available`` / ``missing: <what>``) when it has a
    ``status()`` classmethod (e.g. plug-ins wrapping upstream code), else ""."""
    fn = getattr(obj, "status", None)
    if not callable(fn):
        return ""
    try:
        return str(fn()).splitlines()[0]
    except Exception as exc:  # a status check must not break the listing
        return f"status unknown ({type(exc).__name__}: {exc})".splitlines()[0]


def format_registry() -> str:
    lines = []
    for kind, table in REGISTRY.entries().items():
        lines.append(f"{kind}:")
        if not table:
            lines.append("  (none)")
        for name in sorted(table):
            e = table[name]
            doc = (getattr(e.obj, "__doc__", None) or "").strip().splitlines()
            summary = doc[0] if doc else ""
            status = component_status(e.obj)
            lines.append(f"  {name:<18} [{e.origin}] {summary}{f' [{status}]' if status else ''}".rstrip())
    for f in REGISTRY.plugin_failures:
        lines.append(f"plugin {f.name!r} failed to load: {f.error}")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="moremouse-list", description=__doc__)
    p.add_argument("kind", nargs="?", help="only this component kind")
    a = p.parse_args(argv)
    if a.kind:
        try:
            table = REGISTRY.entries(a.kind)[a.kind]
        except KeyError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)
        for name in sorted(table):
            status = component_status(table[name].obj)
            print(f"{name}\t{table[name].origin}" + (f"\t{status}" if status else ""))
        return
    print(format_registry())


if __name__ == "__main__":
    main()
