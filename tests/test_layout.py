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
