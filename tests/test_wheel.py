"""The wheel works on its own: built, installed with its dependencies into a fresh virtual
environment, and run from a folder outside the checkout, with no PYTHONPATH and the checkout's
``.venv`` out of reach; the package and the models it loads lie inside that environment."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(cmd, cwd, env, timeout=600):
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode in (0, 1), f"{cmd}: exit {out.returncode}\n{out.stderr[-2000:]}"
    return out


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    source = tmp_path / "source"  # a clean copy: no build/ of an earlier build in the wheel
    skip = (".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", "demo-out", "*-out")
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(*skip))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q",
                    "-w", str(wheels)], check=True, capture_output=True)  # fmt: skip
    (wheel,) = wheels.glob("echidna_sim-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    install = [str(python), "-m", "pip", "install", "-q", "--no-compile", str(wheel)]
    subprocess.run(install, check=True, capture_output=True, timeout=900)
    drop = ("PYTHONPATH", "VIRTUAL_ENV", "ECHIDNA_SIM_MODELS", "PYTHONHOME")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    checkout_venv = str(ROOT / ".venv")
    env["PATH"] = os.pathsep.join([str(venv / "bin")] + [
        p for p in env.get("PATH", "").split(os.pathsep) if not p.startswith(checkout_venv)
    ])  # fmt: skip
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    cli = str(venv / "bin" / "echidna-sim")

    where = _run([str(python), "-c", (
        "import json, sys, echidna_sim, allocator\n"
        "from echidna_sim.data import models_dir, designs_dir\n"
        "from echidna_sim.design import load_design\n"
        "from echidna_sim.physics.spine_model import spine_spec\n"
        "d = load_design('desi-echidna')\n"
        "spine_spec(d.spine).compile()\n"
        "import numpy as np\n"
        "from allocator import build_homes, load_positioner\n"
        "wok = load_positioner('sdss-v-wok')  # its homes table is package data too\n"
        "assert build_homes(wok, 3.0, 1, np.random.default_rng(0)).n_spines == 501\n"
        "print(json.dumps({'pkg': echidna_sim.__file__, 'alloc': allocator.__file__,\n"
        "  'models': str(models_dir()), 'designs': str(designs_dir()), 'path': sys.path}))"
    )], outside, env)  # fmt: skip
    found = json.loads(where.stdout)
    for key in ("pkg", "alloc", "models", "designs"):
        assert Path(found[key]).resolve().is_relative_to(venv.resolve()), (key, found[key])
    assert not any(p.startswith(str(ROOT)) for p in found["path"]), found["path"]

    presets = _run([cli, "presets"], outside, env)
    assert "desi-echidna" in presets.stdout and "fmos" in presets.stdout
    optics = _run([cli, "optics", "--optics", "desi", "--tilt-deg", "1", "--json"], outside, env)
    assert json.loads(optics.stdout)["optics"]["name"] == "desi"
    run = _run([cli, "run", "tiny", "--out", "tiny-out", "--no-progress", "--json"], outside, env)
    verdict = json.loads(run.stdout)
    assert verdict["collision_checked"] and verdict["target_yield_pct"] > 50
    report = outside / "tiny-out" / "report.html"
    assert report.is_file() and report.stat().st_size > 10_000
    positioning = json.loads((outside / "tiny-out" / "position-patch" / "positioning.json")
                             .read_text())  # fmt: skip
    assert positioning["design"]["name"] == "desi-echidna"
