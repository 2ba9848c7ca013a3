"""The module structure of the hilsplc package, checked on its source.

* the runtime never imports the offline tools of ``hilsplc.analysis``: not when it is
  imported (a fresh interpreter imports every runtime module and the plugins), and not in
  its source (no module outside ``hilsplc/analysis/`` imports it, except ``hilsplc/cli.py``
  inside ``make_parser``, which adds the light ``hilsplc.analysis.commands``);
* no module of the package is over 500 lines;
* no module imports a private name (``_x``) of another package.
"""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import ROOT

PACKAGE = ROOT / "hilsplc"
ANALYSIS = "hilsplc.analysis"
LAZY_ANALYSIS = {"hilsplc.cli": {"make_parser"}}
"""Modules that may import hilsplc.analysis, and the functions they may do it in."""
MAX_LINES = 500


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules(root: Path = PACKAGE) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def runtime_modules() -> list[Path]:
    return [p for p in modules() if not module_name(p).startswith(ANALYSIS)]


def resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module of a ``from X import ...`` in module ``importer``."""
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    if not is_package:
        base.pop()
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(path: Path) -> Iterator[tuple[str, str | None, list[str], ast.AST]]:
    """Every import in ``path``: (module imported, enclosing function or None, names, node).

    ``from X import a`` yields X and also X.a (``a`` may be a submodule)."""
    name, tree = module_name(path), ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"

    def walk(node: ast.AST, func: str | None) -> Iterator[tuple[str, str | None, list[str], ast.AST]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield alias.name, func, [], child
            elif isinstance(child, ast.ImportFrom):
                mod = resolve(name, is_package, child)
                names = [a.name for a in child.names]
                yield mod, func, names, child
                for n in names:
                    yield f"{mod}.{n}", func, [], child
            inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) and func is None else func
            yield from walk(child, inner)

    yield from walk(tree, None)


def _is_analysis(mod: str) -> bool:
    return mod == ANALYSIS or mod.startswith(ANALYSIS + ".")


# --- the runtime does not import hilsplc.analysis ------------------------------------------------

def test_importing_the_runtime_loads_no_analysis_module():
    names = [module_name(p) for p in runtime_modules() if p.name != "__main__.py"]  # that one runs main()
    assert "hilsplc.cli" in names and "hilsplc.sim.testbed" in names and "hilsplc.blocks.guards" in names
    code = (
        "import importlib, json, sys\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        "from hilsplc.plugins import load_registry\n"
        "load_registry()\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m == {ANALYSIS!r} or m.startswith({ANALYSIS!r} + '.'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == [], "the runtime imported the offline analysis"


def test_no_module_outside_analysis_imports_it_at_module_level():
    found = []
    for path in runtime_modules():
        name = module_name(path)
        allowed = LAZY_ANALYSIS.get(name, set())
        for mod, func, _, node in imports(path):
            if _is_analysis(mod) and func not in allowed:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {mod}"
                             f"{'' if func is None else ' in ' + func + '()'}")
    assert not found, "hilsplc.analysis imported by the runtime:\n" + "\n".join(sorted(set(found)))


def test_cli_imports_analysis_only_inside_its_commands():
    cli = PACKAGE / "cli.py"
    where = {func for mod, func, _, _ in imports(cli) if _is_analysis(mod)}
    assert where == LAZY_ANALYSIS["hilsplc.cli"]  # and so never at module level (func None)


# --- small modules --------------------------------------------------------------------------

@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_is_over_500_lines(path: Path):
    rel = str(path.relative_to(ROOT))
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{rel} has {n} lines (at most {MAX_LINES}): split it by concern"


# --- no private names across packages -------------------------------------------------------

def package_of(module: str) -> str:
    """The package a module belongs to: itself for a package, its parent otherwise."""
    path = ROOT.joinpath(*module.split("."))
    return module if path.is_dir() else module.rpartition(".")[0]


def private_imports(path: Path) -> list[str]:
    importer = package_of(module_name(path)) if path.name != "__init__.py" else module_name(path)
    found = []
    for mod, _, names, node in imports(path):
        if not mod.startswith("hilsplc"):
            continue
        for n in names:
            private = n.startswith("_") and not (n.startswith("__") and n.endswith("__"))
            if private and package_of(mod) != importer:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {n} from {mod}")
    # attribute access: a private attribute of a hilsplc module imported from another package
    tree = ast.parse(path.read_text())
    aliases = {}
    for mod, _, names, node in imports(path):
        if isinstance(node, ast.Import):
            for a in node.names:
                aliases[(a.asname or a.name).split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif names:
            for a in node.names:
                sub = f"{mod}.{a.name}"
                sub_path = ROOT.joinpath(*sub.split("."))
                if sub_path.with_suffix(".py").exists() or sub_path.is_dir():
                    aliases[a.asname or a.name] = sub
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr.startswith("_")
                and not node.attr.startswith("__") and node.value.id in aliases):
            target = aliases[node.value.id]
            if target.startswith("hilsplc") and package_of(target) != importer and target != importer:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr} of {target}")
    return found


@pytest.mark.slow
def test_no_module_imports_a_private_name_of_another_package():
    found = [f for p in modules() for f in private_imports(p)]
    assert not found, "private names used across packages:\n" + "\n".join(found)
