"""The module structure of the hilsplc package, checked on its source.

* the runtime never imports the offline tools of ``hilsplc.analysis``: not when it is
  imported (a fresh interpreter imports every runtime module and the plugins), and not in
  its source (no module outside ``hilsplc/analysis/`` imports it, except ``hilsplc/cli/command.py``
  inside ``make_parser``, which adds the light ``hilsplc.cli.analysis_commands``, and that module
  inside its command functions);
* no import cycle among the package's modules, counting the imports inside functions and the
  ``TYPE_CHECKING`` ones (the facade ``hilsplc/__init__.py`` aside);
* the layers depend downwards only: ``contract`` < ``station`` < ``record`` < ``scan`` (see LAYERS);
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
LAZY_ANALYSIS: dict[str, set[str] | None] = {"hilsplc.cli.command": {"make_parser"},
                                             "hilsplc.cli.analysis_commands": None,
                                             "hilsplc.cli.calibrate_command": {"cmd_calibrate"},
                                             "hilsplc.cli.whatif_command": {"cmd_whatif"}}
"""Modules that may import hilsplc.analysis, and the functions they may do it in (None: inside any
function, never at module level)."""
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
        "from hilsplc.station.registry import load_registry\n"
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
            if _is_analysis(mod) and (func is None or (allowed is not None and func not in allowed)):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {mod}"
                             f"{'' if func is None else ' in ' + func + '()'}")
    assert not found, "hilsplc.analysis imported by the runtime:\n" + "\n".join(sorted(set(found)))


def test_cli_imports_analysis_only_inside_its_commands():
    cli = PACKAGE / "cli" / "command.py"
    where = {func for mod, func, _, _ in imports(cli) if _is_analysis(mod) or mod.startswith("hilsplc.cli.analysis")}
    assert where == LAZY_ANALYSIS["hilsplc.cli.command"]  # and so never at module level (func None)


# --- no import cycles; layers depend downwards ------------------------------------------------

def import_graph() -> dict[str, set[str]]:
    """hilsplc module -> the hilsplc modules it imports (anywhere in its source), the root facade aside."""
    known = {module_name(p) for p in modules()}
    graph: dict[str, set[str]] = {}
    for path in modules():
        name = module_name(path)
        if name == "hilsplc":
            continue
        edges = graph.setdefault(name, set())
        for mod, _, _, _ in imports(path):
            if mod in known and mod != name and mod != "hilsplc" and not name.startswith(mod + "."):
                edges.add(mod)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycles_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_the_modules():
    found = cycles(import_graph())
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)


LAYERS = ["hilsplc.contract", "hilsplc.station", "hilsplc.record", "hilsplc.scan"]
"""The runtime's layers, lowest first: a module of one imports none of a later one (the executive
writes the record it is given; the record knows the process image and the station's record section)."""


def _layer(module: str) -> int | None:
    for i, layer in enumerate(LAYERS):
        if module == layer or module.startswith(layer + "."):
            return i
    return None


def test_layers_depend_downwards_only():
    found = []
    for path in modules():
        name = module_name(path)
        mine = _layer(name)
        if mine is None:
            continue
        for mod, _, _, node in imports(path):
            theirs = _layer(mod)
            if theirs is not None and theirs > mine:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name} ({LAYERS[mine]}) imports {mod}")
    assert not found, "imports against the layers:\n" + "\n".join(sorted(set(found)))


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


# --- the plugins use only the public API -------------------------------------------------------

PUBLIC = {"hilsplc", "hilsplc.testing", "hilsplc.ports", "hilsplc.sim.soil", "hilsplc.sim.testbed"}
"""What a plugin may import of hilsplc: the package's public names (``from hilsplc import ...``), the
testing helpers, and the simulated testbed's physics (which the rig emulator serves)."""
PUBLIC_IN_TESTS = PUBLIC | {"hilsplc.analysis.runs", "hilsplc.analysis.compare"}
"""A plugin's tests may also read records back with the analysis tools."""


def plugin_imports() -> list[tuple[Path, str, int]]:
    found = []
    for path in sorted((ROOT / "plugins").rglob("*.py")):
        if "__pycache__" in path.parts or ".venv" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                sub = [f"{node.module}.{a.name}" for a in node.names]  # from hilsplc.sim import testbed
                mods = [s for s in sub if s in PUBLIC_IN_TESTS] or [node.module]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            else:
                continue
            found += [(path, m, node.lineno) for m in mods if m == "hilsplc" or m.startswith("hilsplc.")]
    return found


def test_the_plugins_use_only_the_public_api():
    bad = [f"{p.relative_to(ROOT)}:{line}: {m}" for p, m, line in plugin_imports()
           if m not in (PUBLIC_IN_TESTS if "tests" in p.parts else PUBLIC)]
    assert plugin_imports() and not bad, "plugins importing hilsplc's internals:\n" + "\n".join(bad)
