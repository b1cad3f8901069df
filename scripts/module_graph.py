"""Print kincal's internal import graph as text: one line per module, its kincal imports.

Usage: python scripts/module_graph.py [--private] [--local] [--check]

Each line is ``module -> dep, dep, ...``. Imports inside functions are marked ``(local)``,
and names starting with ``_`` imported from another module are listed with ``--private``.
The layer contracts themselves are checked by import-linter (``.importlinter``); ``--check``
adds what import-linter cannot see and exits 1 on any of it:

* a private name (``_name``) imported from another module (private *modules* of the ground
  floor, ``kincal._files`` and the like, are meant to be imported; their names are public);
* dynamic imports (``importlib.import_module``, ``importlib.util``) anywhere but
  ``kincal/__init__.py`` (the lazy public API): no detours that hide an edge from the contracts
  (``importlib.resources`` and ``importlib.metadata`` are fine);
* a kincal import inside a function outside ``kincal.cli`` (the CLI imports its library lazily
  so that ``kincal --help`` starts fast).
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def resolve(mod: str, node: ast.ImportFrom, is_pkg: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".")
    if not is_pkg:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--private", action="store_true", help="list private names crossing modules")
    ap.add_argument("--local", action="store_true", help="list imports inside functions")
    ap.add_argument("--check", action="store_true", help="exit 1 on a rule broken (see above)")
    args = ap.parse_args()
    n_local = 0
    private: list[str] = []
    broken: list[str] = []
    for path in sorted(SRC.rglob("*.py")):
        mod = module_name(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        deps: dict[str, bool] = {}
        top_level = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
                names: list[str] = []
            elif isinstance(node, ast.ImportFrom):
                targets = [resolve(mod, node, path.name == "__init__.py")]
                names = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                dynamic = t == "importlib.util" or (
                    t == "importlib" and (not names or bool({"import_module", "util"} & set(names)))
                )
                if dynamic:
                    if mod != "kincal":
                        broken.append(f"{mod}: uses importlib (an edge the contracts cannot see)")
                if not t.startswith("kincal"):
                    continue
                local = id(node) not in top_level and not _in_type_checking(tree, node)
                deps[t] = deps.get(t, False) or local
                if local:
                    n_local += 1
                    if not mod.startswith("kincal.cli"):
                        broken.append(f"{mod}: imports {t} inside a function")
                    if args.local:
                        print(f"  local import in {mod}: {t}")
                for name in names:
                    if name.startswith("_") and not name.startswith("__") and t != mod:
                        is_module = (SRC / Path(*f"{t}.{name}".split("."))).with_suffix(
                            ".py"
                        ).exists() or (SRC / Path(*f"{t}.{name}".split("."))).is_dir()
                        if not is_module:
                            private.append(f"{mod} imports {t}.{name}")
                            broken.append(f"{mod}: imports the private name {t}.{name}")
        shown = ", ".join(f"{d}{' (local)' if loc else ''}" for d, loc in sorted(deps.items()))
        if not args.check:
            print(f"{mod} -> {shown}" if shown else mod)
    if args.private:
        print("\nprivate names crossing modules:")
        for p in private:
            print("  " + p)
    print(f"imports inside functions: {n_local}; private names crossing modules: {len(private)}")
    if args.check and broken:
        print("\nbroken rules:")
        for b in broken:
            print("  " + b)
        raise SystemExit(1)


def _in_type_checking(tree: ast.Module, target: ast.AST) -> bool:
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            if any(target is n for n in ast.walk(node)):
                return True
        if isinstance(node, ast.Try | ast.If) and any(target is n for n in node.body):
            return True
    return False


if __name__ == "__main__":
    main()
