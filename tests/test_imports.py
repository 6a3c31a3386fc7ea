"""The package's imports point one way: no module imports (at any depth, function-level imports
included) a module that imports it back. The same holds for the benchmark drivers in
``benchmarks/``, and no benchmark imports a test module (shared helpers live in ``pilefit.testing``
or ``benchmarks/common.py``)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "pilefit"
BENCH = ROOT / "benchmarks"


def _module_name(path, top=PKG.parent):
    rel = path.relative_to(top).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path, name, files):
    """Absolute names of the modules a file imports (function-level imports included)."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                root = base[:len(base) - node.level + 1]
                mod = ".".join(root + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [f"{mod}.{a.name}" if f"{mod}.{a.name}" in files else mod for a in node.names]
    return out


def import_graph(pkg=PKG, scripts=False):
    """{module: set of modules of ``pkg`` it imports}, from the source (no import is executed).

    ``from . import x`` counts as an import of the submodule ``x`` when it is one, else of the
    package; importing ``a.b.c`` also runs ``a`` and ``a.b`` (their ``__init__``), which are edges too.
    ``scripts``: the files are also run as scripts from their folder, so a plain ``import x`` of a
    sibling file ``x.py`` is an edge to ``pkg.x`` as well.
    """
    files = {_module_name(p, pkg.parent): p for p in pkg.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        deps = set()
        for t in _imports(path, name, files):
            if scripts and f"{pkg.name}.{t}" in files:
                t = f"{pkg.name}.{t}"
            parts = t.split(".")
            for i in range(1, len(parts) + 1):  # the packages on the way run too
                m = ".".join(parts[:i])
                if m in files and m != name and not name.startswith(m + "."):
                    deps.add(m)
        graph[name] = deps
    return graph


def find_cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_graph_sees_relative_and_function_level_imports():
    g = import_graph()
    assert "pilefit.model" in g["pilefit.post.canonical"] and "pilefit.post.canonical" in g["pilefit.post"]
    assert "pilefit.post" in g["pilefit.textures"]


def test_no_import_cycles_in_the_package():
    cycles = find_cycles(import_graph())
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_graph_sees_script_style_and_package_imports(tmp_path):
    d = tmp_path / "bm"
    d.mkdir()
    (d / "__init__.py").write_text("")
    (d / "a.py").write_text("import b\n")  # run as a script from bm/
    (d / "b.py").write_text("def f():\n    from bm import c\n")
    (d / "c.py").write_text("from bm.a import x\n")
    g = import_graph(d, scripts=True)
    assert g["bm.a"] == {"bm.b"} and g["bm.b"] == {"bm.c"} and g["bm.c"] == {"bm.a"}  # own package: no edge
    assert find_cycles(g) == [["bm.a", "bm.b", "bm.c"]]


def test_no_import_cycles_in_the_benchmarks():
    g = import_graph(BENCH, scripts=True)
    assert "benchmarks.common" in g["benchmarks.point"] and "benchmarks.scaling" in g["benchmarks.sweep"]
    cycles = find_cycles(g)
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_benchmark_imports_a_test_module():
    """Neither an import of a test module (``tests``, ``conftest``, ``test_*``) nor a ``sys.path``
    entry into ``tests/``; at most one ``sys.path`` line per file (the documented one that makes
    the ``benchmarks`` package importable when a driver runs as a script)."""
    test_names = {"tests", "conftest"} | {p.stem for p in (ROOT / "tests").glob("*.py")}
    files = {_module_name(p, ROOT): p for p in BENCH.rglob("*.py")}
    bad = []
    for name, path in sorted(files.items()):
        for t in _imports(path, name, files):
            top = t.split(".")[0]
            if top in test_names or top.startswith("test_"):
                bad.append(f"{path.name} imports {t}")
        lines = path.read_text().splitlines()
        path_lines = [i for i, line in enumerate(lines, 1) if "sys.path" in line.split("#")[0]]
        if len(path_lines) > 1:
            bad.append(f"{path.name}: {len(path_lines)} sys.path lines (lines {path_lines})")
        bad += [f"{path.name}:{i}: sys.path into tests/" for i in path_lines if "tests" in lines[i - 1].split("#")[0]]
    assert bad == [], "; ".join(bad)


def test_parsing_the_workflow_loads_no_compiled_code(tmp_path):
    """Snakemake parses the workflow in every invocation (dry runs, ``--report``, and every
    cluster job): checking the config (:func:`pilefit.workflow_config.load_config` on the tiny
    config, a synthetic dataset), building its tile grid and sizing a tile job must not import
    numba or SciPy (the synthesis job, which needs them, sizes itself when it runs)."""
    code = (
        "import sys, yaml; from pathlib import Path\n"
        "from pilefit.workflow_config import load_config\n"
        "pc = load_config(yaml.safe_load(Path(sys.argv[1]).read_text()), sys.argv[2])\n"
        "pc.tile_grid('synthetic'); pc.tile_mem_mb('synthetic', (0, 0, 8, 8))\n"
        "print(' '.join(m for m in ('numba', 'scipy', 'pilefit.kernels', 'pilefit.fit.core') if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code, str(ROOT / "tests" / "data" / "tiny.yaml"),
                        str(ROOT / "workflow" / "schemas" / "config.schema.yaml")],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "", f"imported at parse time: {r.stdout.strip()}"
