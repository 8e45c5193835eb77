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
