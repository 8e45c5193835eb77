"""Package boundaries: the allocator stays light, and the public API is curated."""

import subprocess
import sys

import allocator


def test_allocator_never_imports_physics_or_plotting():
    code = (
        "import sys, allocator, allocator.pipeline, allocator.outputs; "
        "bad = [m for m in ('mujoco', 'fcl', 'matplotlib') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_public_api_is_declared():
    for name in allocator.__all__:
        assert hasattr(allocator, name), name


def test_no_allocator_module_imports_upward():
    """Every import in ``allocator/`` (top-level or inside a function) stays out of
    ``echidna_sim``, mujoco, fcl and matplotlib: the dependencies run scripts -> echidna_sim ->
    allocator."""
    import ast
    from pathlib import Path

    forbidden = ("echidna_sim", "mujoco", "fcl", "matplotlib")
    root = Path(allocator.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            found += [f"{path.name}:{node.lineno} {n}" for n in names
                      if n.split(".")[0] in forbidden]  # fmt: skip
    assert not found, found


def _import_graph():
    """Every internal import of ``allocator`` and ``echidna_sim`` (top-level and inside
    functions), as module -> set of modules, relative imports resolved."""
    import ast
    from pathlib import Path

    root = Path(allocator.__file__).parent.parent
    modules = {}
    for top in ("allocator", "echidna_sim"):
        for path in sorted((root / top).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            modules[".".join(parts)] = (path, is_pkg)
    graph = {}
    for name, (path, is_pkg) in modules.items():
        package = name if is_pkg else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]  # fmt: skip
            else:
                continue
            edges |= {t for t in targets if t in modules and t != name}
        graph[name] = edges
    return graph


def _cycles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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


def test_no_import_cycles():
    graph = _import_graph()
    assert len(graph) > 60  # every module of both packages was walked
    assert _cycles(graph) == []


def test_cycle_finder_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_allocator_imports_nothing_of_echidna_sim():
    graph = _import_graph()
    bad = [(m, t) for m, ts in graph.items() if m.startswith("allocator")
           for t in ts if t.startswith("echidna_sim")]  # fmt: skip
    assert bad == []


def test_modules_and_folders_stay_small():
    """No module over about 400 lines; no folder of ``echidna_sim`` over about 12 modules."""
    from pathlib import Path

    import echidna_sim

    root = Path(echidna_sim.__file__).parent
    long = [(str(p.relative_to(root.parent)), n) for p in root.parent.glob("*/**/*.py")
            if p.parts[-3:-1] != () and (n := len(p.read_text().splitlines())) > 420
            and p.relative_to(root.parent).parts[0] in ("allocator", "echidna_sim")]  # fmt: skip
    assert long == []
    for folder in [root] + [p for p in root.rglob("*") if p.is_dir() and p.name != "__pycache__"]:
        assert len(list(folder.glob("*.py"))) <= 12, folder
