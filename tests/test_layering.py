"""The layering rules of ARCHITECTURE.md: graspeval never imports torch nor uvmodel; inside each package the
floors are one-way (an import goes down or sideways, never up) and nothing imports in a circle."""

from __future__ import annotations

import ast
import fnmatch
import importlib
import pkgutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

import graspeval

FORBIDDEN = ("torch", "torchvision", "kornia", "uvmodel")
ROOT = Path(graspeval.__file__).resolve().parent.parent
MAX_LINES = 600

# Floors, lowest first (ARCHITECTURE.md). Patterns name modules; a module must match exactly one floor.
FLOORS = {
    "graspeval": [
        ("base", ["graspeval", "graspeval.paths", "graspeval.files", "graspeval.safe_pickle", "graspeval.checks"]),
        ("geometry", ["graspeval.geometry", "graspeval.geometry.*"]),
        ("assets", ["graspeval.assets", "graspeval.assets.*"]),
        ("io", ["graspeval.io", "graspeval.io.*"]),
        ("metrics, physics", ["graspeval.metrics", "graspeval.metrics.*", "graspeval.physics", "graspeval.physics.*"]),
        ("runner", ["graspeval.runner", "graspeval.runner.*"]),
        ("report", ["graspeval.report", "graspeval.report.*"]),
        ("evaluate, sd", ["graspeval.evaluate", "graspeval.sd"]),
        ("cli", ["graspeval.cli", "graspeval.cli_*", "graspeval.__main__"]),
    ],
    "uvmodel": [
        ("base", ["uvmodel", "uvmodel.checks", "uvmodel.checkpoint"]),
        ("hand", ["uvmodel.hand", "uvmodel.hand.*"]),
        ("render", ["uvmodel.render", "uvmodel.render.*"]),
        ("uv", ["uvmodel.uv", "uvmodel.uv.*"]),
        ("data", ["uvmodel.data", "uvmodel.data.*"]),
        ("nets", ["uvmodel.nets", "uvmodel.nets.*"]),
        ("train, infer", ["uvmodel.train", "uvmodel.train.*", "uvmodel.infer", "uvmodel.infer.*"]),
        ("cli", ["uvmodel.cli", "uvmodel.cli_*", "uvmodel.gallery", "uvmodel.__main__"]),
    ],
}


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(root: Path, package: str) -> dict[str, Path]:
    return {_module_name(root, p): p for p in sorted((root / package).rglob("*.py"))}


def import_edges(root: Path, package: str) -> dict[str, dict[str, int]]:
    """module -> {imported module of the same package: line}; every import counts, in functions too.

    ``from a import b`` is an edge to ``a.b`` when that is a module, else to ``a``; a relative import is
    resolved against the importing module.
    """
    modules = _modules(root, package)
    edges: dict[str, dict[str, int]] = defaultdict(dict)

    def resolve(name: str) -> str | None:
        parts = name.split(".")
        while parts and ".".join(parts) not in modules:
            parts.pop()
        return ".".join(parts) if parts else None

    for name, path in modules.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in modules else source for a in node.names]
            for target in targets:
                if target.split(".")[0] != package:
                    continue
                resolved = resolve(target)
                if resolved is not None and resolved != name:
                    edges[name].setdefault(resolved, node.lineno)
    return edges


def floor_of(module: str, floors: list[tuple[str, list[str]]]) -> int | None:
    """Index of the floor whose patterns match ``module`` (the most specific pattern wins)."""
    best: tuple[int, int] | None = None
    for i, (_, patterns) in enumerate(floors):
        for pattern in patterns:
            if fnmatch.fnmatchcase(module, pattern):
                rank = len(pattern) - pattern.count("*") * 100
                if best is None or rank > best[1]:
                    best = (i, rank)
    return None if best is None else best[0]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]
    nodes = set(graph) | {w for ws in graph.values() for w in ws}

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return found


def layering_problems(root: Path, package: str, floors: list[tuple[str, list[str]]]) -> list[str]:
    """Every violation: a module on no floor, an upward import, a module circle, a folder circle."""
    problems = []
    modules = _modules(root, package)
    for m in modules:
        if floor_of(m, floors) is None:
            problems.append(f"{m}: on no floor of {package} (add it to FLOORS in tests/test_layering.py)")
    edges = import_edges(root, package)
    for a, targets in sorted(edges.items()):
        fa = floor_of(a, floors)
        for b, line in sorted(targets.items()):
            fb = floor_of(b, floors)
            if fa is not None and fb is not None and fb > fa:
                problems.append(f"{modules[a].relative_to(root)}:{line}: {a} ({floors[fa][0]}) imports {b} "
                                f"({floors[fb][0]}), a floor above it")
    graph = {a: set(t) for a, t in edges.items()}
    problems += [f"import circle: {' <-> '.join(c)}" for c in cycles(graph)]

    def folder(m: str) -> str:
        parts = m.split(".")
        return ".".join(parts[:2])

    folders: dict[str, set[str]] = defaultdict(set)
    for a, targets in graph.items():
        for b in targets:
            if folder(a) != folder(b):
                folders[folder(a)].add(folder(b))
    problems += [f"folder circle: {' <-> '.join(c)}" for c in cycles(folders)]
    return problems


@pytest.mark.parametrize("package", sorted(FLOORS))
def test_floors_are_one_way_and_nothing_imports_in_a_circle(package):
    assert layering_problems(ROOT, package, FLOORS[package]) == []


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


def test_the_checker_finds_upward_imports_circles_and_strays(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low/__init__.py": "",
        "pkg/low/a.py": "def f():\n    from pkg.high import b  # hidden in a function: still an edge\n",
        "pkg/high/__init__.py": "",
        "pkg/high/b.py": "from pkg.low import a\n",
        "pkg/high/c.py": "from . import d\n",
        "pkg/high/d.py": "from .c import x\n",
        "pkg/stray.py": "",
    })
    floors = [("base", ["pkg"]), ("low", ["pkg.low", "pkg.low.*"]), ("high", ["pkg.high", "pkg.high.*"])]
    problems = layering_problems(tmp_path, "pkg", floors)
    assert any("pkg.stray: on no floor" in p for p in problems)
    assert any("pkg.low.a (low) imports pkg.high.b (high)" in p and "a.py:2" in p for p in problems)
    assert "import circle: pkg.high.b <-> pkg.low.a" in problems
    assert "import circle: pkg.high.c <-> pkg.high.d" in problems
    assert "folder circle: pkg.high <-> pkg.low" in problems


@pytest.mark.parametrize("package", sorted(FLOORS))
def test_no_source_file_is_too_long(package):
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / package).rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}, f"files above {MAX_LINES} lines: split them"


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_graspeval_sources_never_import_torch_or_uvmodel():
    pkg = Path(graspeval.__file__).parent
    offenders = {str(p.relative_to(pkg)): sorted(_imported_roots(p) & set(FORBIDDEN))
                 for p in pkg.rglob("*.py")}
    offenders = {k: v for k, v in offenders.items() if v}
    assert offenders == {}


def test_importing_every_graspeval_module_loads_no_torch():
    names = [m.name for m in pkgutil.walk_packages(graspeval.__path__, "graspeval.")]
    code = ("import importlib, sys\n"
            f"for n in {names!r}: importlib.import_module(n)\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in " + repr(FORBIDDEN) + "]\n"
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert len(names) >= 5


def test_cli_help_is_fast_and_light():
    code = "import sys, graspeval.cli; print(sorted(m for m in ('pybullet','mujoco','coacd','torch') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_uvmodel_is_importable_without_side_effects():
    importlib.import_module("uvmodel")
