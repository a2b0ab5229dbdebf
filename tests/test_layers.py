"""The import graph: one-way layers and no cycle.

``deform_env`` (core) <- ``deform_policies`` (controllers) <- ``deform_baselines`` <-
``deform_train`` (learning) <- ``deform_lab`` (experiments).  A module may import its own layer
and the layers below it, never one above; and no chain of imports leads back to where it began.
The graph is read from the source files (every ``import``, at module level or inside a
function), so a lazy import inside a function counts too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: installed package name -> (folder, layer rank)
PACKAGES = {
    "deform_env": ("deform_env", 0),
    "deform_policies": ("policies", 1),
    "deform_baselines": ("baselines", 2),
    "deform_train": ("train", 3),
    "deform_lab": ("deform_lab", 4),
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, (folder, _) in PACKAGES.items():
        for f in sorted((ROOT / folder).rglob("*.py")):
            rel = f.relative_to(ROOT / folder).with_suffix("")
            parts = [pkg, *rel.parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports (resolved to the longest known module name)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()

    def resolve(target: str) -> str | None:
        parts = target.split(".")
        for k in range(len(parts), 0, -1):
            cand = ".".join(parts[:k])
            if cand in known:
                return cand
        return None

    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" for a in node.names] + [mod]
        for t in targets:
            r = resolve(t)
            if r is not None and r != name:
                found.add(r)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    g = {}
    for name, path in mods.items():
        deps = _imports(name, path, known)
        # "from deform_env.x import y" also names the package deform_env; keep the most specific
        g[name] = {d for d in deps if not any(o != d and o.startswith(d + ".") for o in deps)}
    return g


def _rank(module: str) -> int:
    return PACKAGES[module.split(".")[0]][1]


def test_the_graph_is_read():
    g = _graph()
    assert "deform_env.env" in g and "deform_lab.cli" in g and "deform_policies.deform.policy" in g
    assert "deform_env.rollout" in g["deform_lab.evaluation"]
    assert "deform_policies.common" in g["deform_baselines.orca"]


def test_no_upward_import():
    bad = [f"{m} imports {d}" for m, deps in _graph().items() for d in deps if _rank(d) > _rank(m)]
    assert not bad, "imports that point up the layers:\n" + "\n".join(bad)


def test_no_import_cycle():
    g = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(g.get(m, ())):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_the_checker_sees_a_planted_upward_import(tmp_path, monkeypatch):
    """The checker must be able to fail: plant ``deform_env`` importing ``deform_lab``."""
    mods = _modules()
    planted = tmp_path / "planted.py"
    planted.write_text("from deform_lab.evaluation import evaluate\n")
    deps = _imports("deform_env.planted", planted, set(mods))
    assert any(_rank(d) > 0 for d in deps)


@pytest.mark.parametrize("package", ["deform_env", "deform_policies", "deform_baselines.orca"])
def test_importing_a_layer_loads_nothing_above_it(package):
    rank = _rank(package)
    code = f"import sys, {package}; print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in {list(PACKAGES)!r})))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    above = [m for m in out if _rank(m) > rank]
    assert not above, f"import {package} loaded {above}"
