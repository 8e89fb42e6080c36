"""The package's layers, checked from the source with ``ast``.

* no import cycles between ctxfilter's modules (every import counts, wherever it is);
* no private name (``_x``) imported from, or read off, another ctxfilter module — a
  shared helper has a public name in a private module;
* function-local imports only for optional heavy dependencies (and in the CLI
  dispatcher, ``__main__``, so ``--help`` needs no extra);
* the core imports without the optional dependencies (gymnasium, pymunk, matplotlib,
  dask) and says which extra to install when a wing needs one.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "ctxfilter"
OPTIONAL = {"gymnasium", "pymunk", "matplotlib", "dask", "distributed"}
# core dependencies that are heavy to import and needed by few calls: loaded on first use so that
# ``import ctxfilter`` stays fast (scipy's special functions, optimisers, hulls; filterpy; numba and
# llvmlite, which ctxfilter._jit imports when the first kernel is called)
LAZY_CORE = {"scipy", "filterpy", "numba", "llvmlite"}
DEPRECATED = {"ctxfilter.learners", "ctxfilter.adapters", "ctxfilter.reproduce", "ctxfilter.reproduce_grasp",
              "ctxfilter.diagnose"}


def _modules():
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


MODULES = _modules()


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _target(name: str) -> str | None:
    """The ctxfilter module a dotted name refers to (the longest known prefix)."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        cand = ".".join(parts[:i])
        if cand in MODULES:
            return cand
    return None


def _imports(mod):
    """Yield (imported module, names, lineno, is_local) for every import in ``mod``."""
    path, is_pkg = MODULES[mod]
    tree = ast.parse(path.read_text(), str(path))
    local = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(fn):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    local.add(id(sub))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno, id(node) in local
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(mod, is_pkg, node)
            names = [a.name for a in node.names]
            # "from . import _kernels": the names are modules
            sub = [f"{src}.{n}" for n in names if f"{src}.{n}" in MODULES]
            if sub:
                for s in sub:
                    yield s, [], node.lineno, id(node) in local
            rest = [n for n in names if f"{src}.{n}" not in MODULES]
            if rest or not sub:
                yield src, rest, node.lineno, id(node) in local


def _graph():
    g = {m: set() for m in MODULES}
    for m in MODULES:
        for name, _, _, _ in _imports(m):
            t = _target(name)
            if t is not None and t != m:
                g[m].add(t)
                # importing a.b.c runs a and a.b first; those edges are real too
                parts = t.split(".")
                for i in range(1, len(parts)):
                    parent = ".".join(parts[:i])
                    if parent in MODULES and parent != m and not m.startswith(parent + "."):
                        g[m].add(parent)
    return g


def test_no_import_cycles():
    g = _graph()
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(g[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_private_names_across_modules():
    bad = []
    for m in MODULES:
        path, is_pkg = MODULES[m]
        aliases = {}
        for name, names, line, _ in _imports(m):
            t = _target(name)
            if t is None or t == m:
                continue
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    bad.append(f"{m}:{line} imports {n} from {t}")
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                src = _resolve(m, is_pkg, node)
                for a in node.names:
                    if f"{src}.{a.name}" in MODULES:
                        aliases[a.asname or a.name] = f"{src}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in MODULES and a.asname:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
                if node.attr.startswith("_") and not node.attr.startswith("__"):
                    bad.append(f"{m}:{node.lineno} reads {node.value.id}.{node.attr} of {aliases[node.value.id]}")
    assert not bad, "\n".join(bad)


def test_local_imports_only_for_optional_dependencies():
    bad = []
    for m in MODULES:
        if m == "ctxfilter.__main__":
            continue
        for name, _, line, is_local in _imports(m):
            if is_local and name.split(".")[0] not in OPTIONAL | LAZY_CORE:
                bad.append(f"{m}:{line} imports {name} inside a function")
    assert not bad, "\n".join(bad)


def test_wings_are_not_imported_by_the_core():
    """Core modules (top level, not deprecated shims) import neither rl, experiments nor envs."""
    g = _graph()
    wings = ("ctxfilter.rl", "ctxfilter.experiments", "ctxfilter.envs")
    core = [m for m in MODULES if m.count(".") == 1 and m not in DEPRECATED and m != "ctxfilter.__main__"
            and not m.startswith(wings)]
    bad = [f"{m} -> {t}" for m in core for t in g[m] if t.startswith(wings)]
    assert not bad, bad


_BLOCK = textwrap.dedent("""
    import sys, importlib.abc
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {blocked!r}:
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
            return None
    sys.meta_path.insert(0, Block())
""")


def _run_blocked(code: str, blocked=OPTIONAL) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(PKG.parent) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-c", _BLOCK.format(blocked=sorted(blocked)) + textwrap.dedent(code)],
                          capture_output=True, text=True, env=env, timeout=600)


def test_core_works_without_optional_dependencies():
    r = _run_blocked("""
        import numpy as np
        import ctxfilter as cf
        import ctxfilter.rl as rl
        from ctxfilter.systems import figure1
        system = figure1()
        trials = cf.sample_behavior(system, None, 3, seed=0, progress=False)
        bank = cf.fit_bank(trials, on_degenerate="skip")
        res = cf.filter_batch(bank, [t.observations for t in trials], [t.policy for t in trials])
        cf.ContextGraph(res, bank).summary()
        q = rl.QLearning(3, 2, seed=0)
        q.update(0, 1, 1.0, 1, 2, False)
        bad = sorted(m for m in sys.modules if m.split(".")[0] in {"gymnasium", "pymunk", "matplotlib", "dask"})
        print("LOADED", bad)
    """)
    assert r.returncode == 0, r.stderr
    assert "LOADED []" in r.stdout


@pytest.mark.parametrize("code, extra", [
    ("import ctxfilter.envs", "envs"),
    ("from ctxfilter.rl import OptionsWrapper", "envs"),
    ("import ctxfilter.experiments", "envs"),
    ("""
        import ctxfilter as cf
        from ctxfilter.systems import figure1
        from ctxfilter.plotting import plot_phase_portraits
        plot_phase_portraits(figure1().bank)
     """, "plot"),
])
def test_a_wing_without_its_extra_names_the_extra(code, extra):
    r = _run_blocked(code)
    assert r.returncode != 0
    assert "MissingDependencyError" in r.stderr, r.stderr
    assert f'pip install "ctxfilter[{extra}]"' in r.stderr, r.stderr
@pytest.mark.parametrize("old, name", [
    ("ctxfilter.learners", "QLearning"), ("ctxfilter.adapters", "OptionsWrapper"),
    ("ctxfilter.reproduce", "reproduce_foraging"), ("ctxfilter.reproduce_grasp", "reproduce_grasp"),
    ("ctxfilter.diagnose", "selector_ceiling"),
])
def test_old_paths_warn_and_still_work(old, name):
    r = subprocess.run([sys.executable, "-W", "error::DeprecationWarning", "-c", f"import {old}"],
                       capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(PKG.parent)})
    assert r.returncode != 0 and "DeprecationWarning" in r.stderr and "deprecated" in r.stderr
    r = subprocess.run([sys.executable, "-W", "ignore::DeprecationWarning", "-c",
                        f"import {old} as m; print(m.{name}.__module__)"],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(PKG.parent)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith(("ctxfilter.rl", "ctxfilter.experiments"))
