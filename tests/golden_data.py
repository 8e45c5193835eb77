"""The golden data of the demo configuration (``models/run/demo.toml``): the columns and arrays
of its ``allocation.fits``, both ``trajectories.npz`` and ``losses.fits`` (data, not file bytes,
so that new header cards or keys do not count as a change of results), at the default realism
level (``tests/golden/demo.npz``) and at ``ideal`` (``demo_ideal.npz``: recorded before realism
levels existed, and never re-recorded, so that ``ideal`` stays the simulator of before).

``python tests/golden_data.py --record`` re-records ``tests/golden/demo.npz`` from a fresh run;
do it in a commit of its own that says why the results changed.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = Path(__file__).resolve().parent / "golden" / "demo.npz"
GOLDEN_IDEAL = GOLDEN.with_name("demo_ideal.npz")
CONFIG = ROOT / "models" / "run" / "demo.toml"

ALLOCATION = ("PASS", "SPINE", "TARGETID", "X_MM", "Y_MM", "HOME_X_MM", "HOME_Y_MM", "TILT")
TRAJECTORIES = ("t", "tip_xyz_mm", "spine", "target_xy_mm", "iteration_end_s")
LOSSES = ("PASS", "SPINE", "TARGETID", "TILT", "TILT_DEG", "FRD_THROUGHPUT",
          "DEFOCUS_THROUGHPUT", "SN_LOSS", "SPEED_LOSS")  # fmt: skip


def demo_data(out: Path, realism: str | None = None) -> dict[str, np.ndarray]:
    """Run the demo configuration into ``out`` (at ``realism``: ``[hardware] realism``, else the
    design's level) and collect its golden arrays (read through the validating readers)."""
    from echidna_sim import artifacts
    from echidna_sim.cli import main

    config = CONFIG
    if realism is not None:
        config = out.parent / f"demo-{realism}.toml"
        config.write_text(CONFIG.read_text() + f'\n[hardware]\nrealism = "{realism}"\n')
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["run", str(config), "--out", str(out), "--no-progress"])
    if rc != 0:
        raise RuntimeError(f"the demo run exited {rc}")
    alloc = artifacts.read_allocation(out / "allocation")
    data = {f"allocation/{c}": np.asarray(alloc.allocation[c]) for c in ALLOCATION}
    for stage in ("position-patch", "position-field"):
        pos = artifacts.read_positioning(out / stage)
        data |= {f"{stage}/{k}": np.asarray(pos.arrays[k]) for k in TRAJECTORIES}
    losses = artifacts.read_losses(out / "losses", alloc)
    data |= {f"losses/{c}": np.asarray(losses.table[c]) for c in LOSSES}
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true", help="re-record tests/golden/demo.npz")
    args = ap.parse_args(argv)
    if not args.record:
        ap.error("give --record to re-record the golden data")
    with tempfile.TemporaryDirectory() as work:
        data = demo_data(Path(work) / "demo")
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **data)
    print(f"{GOLDEN}: {len(data)} arrays, {GOLDEN.stat().st_size / 1e6:.2f} MB")
    return 0


def same_as_golden(fresh: dict, path, atol: dict[str, float] | None = None) -> None:
    """Assert that ``fresh`` (``demo_data``) equals the golden data at ``path``: floats to
    1e-12 relative, or within ``atol[key]`` (absolute) for the keys named there."""
    with np.load(path) as z:
        golden = {k: z[k] for k in z.files}
    assert sorted(fresh) == sorted(golden)
    for key, want in golden.items():
        got = fresh[key]
        assert got.shape == want.shape, key
        if np.issubdtype(want.dtype, np.floating):
            if key in (atol or {}):
                np.testing.assert_allclose(got, want, rtol=0, atol=atol[key], equal_nan=True,
                                           err_msg=key)  # fmt: skip
                continue
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=0, equal_nan=True, err_msg=key)
        else:
            np.testing.assert_array_equal(got, want, err_msg=key)


if __name__ == "__main__":
    sys.exit(main())
