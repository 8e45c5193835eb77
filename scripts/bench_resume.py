"""What verification costs: a finished ``run`` resumed with every stage up to date.

A resumed run checks each stage's output digests and reads every output back through its
reader (``echidna_sim.artifacts``) before it skips the stage.  This runs one configuration once
(timed), then resumes it ``--repeats`` times (every stage skipped) and prints the median resume
time, the bytes verified and the verification rate, for each field size.

    python scripts/bench_resume.py                        # 0.5, 1.5 and 3 deg (about 4 minutes)
    python scripts/bench_resume.py --fields 3 --repeats 5
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

from echidna_sim.cli import main as cli

CONFIG = """
[positioner]
geometry = "desi-echidna"
field_deg = {field}
passes = 3

[allocate]
seed = 1
trials_per_sp = 1e3

[position]
patch_spines = 3
"""


def _run(config: Path, out: Path) -> tuple[float, str]:
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        rc = cli(["run", str(config), "--out", str(out), "--no-progress"])
    if rc not in (0, 1):
        raise SystemExit(f"run exited {rc}")
    return time.perf_counter() - t0, buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=float, nargs="+", default=[0.5, 1.5, 3.0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"{'field deg':>10}{'first run s':>13}{'resume s (median)':>19}{'MB verified':>13}"
          f"{'MB/s':>8}")  # fmt: skip
    for field in args.fields:
        with tempfile.TemporaryDirectory() as work:
            config = Path(work) / "run.toml"
            config.write_text(CONFIG.format(field=field))
            out = Path(work) / "out"
            first, _ = _run(config, out)
            times = []
            for _ in range(args.repeats):
                seconds, text = _run(config, out)
                if text.count("up to date, skipped") != 7:
                    raise SystemExit(f"a resume rebuilt a stage:\n{text}")
                times.append(seconds)
            size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 1e6
            med = statistics.median(times)
            print(f"{field:>10g}{first:>13.1f}{med:>19.2f}{size:>13.1f}{size / med:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
