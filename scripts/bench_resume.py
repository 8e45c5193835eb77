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
import statistics
import sys
import tempfile
import time
from pathlib import Path

from echidna_sim.pipeline.plan import preflight
from echidna_sim.pipeline.run import run_pipeline
from echidna_sim.pipeline.run_config import load_run_config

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
    """One ``run`` of ``config`` into ``out``, as the command does it: seconds, stage lines."""
    lines: list[str] = []
    t0 = time.perf_counter()
    cfg = load_run_config(config)
    run_pipeline(cfg, out, progress=False, config_text=config.read_text(), log=lines.append,
                 plan=preflight(cfg))  # fmt: skip
    return time.perf_counter() - t0, "\n".join(lines)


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
