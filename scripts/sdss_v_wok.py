"""Write designs/sdss-v-wok.ecsv, the homes table of SDSS-V's nominal flat wok, from the
``kaiju/etc/wokCoords.csv`` and ``kaiju/etc/positionerTable.csv`` of the sdss-kaiju package
(BSD-3-Clause).

    pip download sdss-kaiju --no-deps --only-binary :all: -d DIR   # then unzip the wheel
    python scripts/sdss_v_wok.py DIR/kaiju/etc DIR/sdss_kaiju-1.4.0b5.dist-info/LICENSE.md \
        --version 1.4.0b5

Rows of wokID "flatNominal": holeID -> SPINE, holeType (ApogeeBoss, Boss, Fiducial) ->
SPINE_TYPE, xWok/yWok/zWok (mm) -> X_MM/Y_MM/Z_MM; DISABLED marks a robot hole that
positionerTable.csv gives no robot (the centre hole, kept for the on-axis camera).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table

OUT = Path(__file__).resolve().parent.parent / "designs" / "sdss-v-wok.ecsv"
COPYRIGHT = "Copyright (c) 2017, SDSS"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("etc", help="the kaiju/etc folder of the sdss-kaiju package")
    ap.add_argument("licence", help="the package's LICENSE.md (copied into the table's header)")
    ap.add_argument("--version", required=True, help="the sdss-kaiju version it came from")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    etc = Path(args.etc)
    src = Table.read(etc / "wokCoords.csv", format="ascii.csv")
    src = src[src["wokID"] == "flatNominal"]
    robots = Table.read(etc / "positionerTable.csv", format="ascii.csv")
    robots = set(np.asarray(robots["holeID"][robots["wokID"] == "flatNominal"]).astype(str))
    out = Table()
    out["SPINE"] = np.asarray(src["holeID"]).astype(str)
    out["SPINE_TYPE"] = np.asarray(src["holeType"]).astype(str)
    for a, b in (("X_MM", "xWok"), ("Y_MM", "yWok"), ("Z_MM", "zWok")):
        out[a] = np.asarray(src[b], float) * u.mm
    out["DISABLED"] = [k != "Fiducial" and h not in robots for h, k in
                       zip(out["SPINE"], out["SPINE_TYPE"], strict=True)]  # fmt: skip
    out.meta["description"] = "SDSS-V robotic focal plane (FPS), nominal flat wok (flatNominal)"
    out.meta["source"] = (f"sdss-kaiju {args.version}, files kaiju/etc/wokCoords.csv (holes) "
                          "and kaiju/etc/positionerTable.csv (DISABLED: no robot)")  # fmt: skip
    out.meta["licence"] = "BSD-3-Clause"
    out.meta["copyright"] = COPYRIGHT
    out.meta["converted_by"] = "scripts/sdss_v_wok.py (columns renamed, values unchanged)"
    out.meta["licence_text"] = Path(args.licence).read_text().strip()
    if COPYRIGHT not in out.meta["licence_text"]:
        raise SystemExit(f"{args.licence}: not the licence expected ({COPYRIGHT!r} missing)")
    out.write(args.out, format="ascii.ecsv", overwrite=True)
    kinds, counts = np.unique(out["SPINE_TYPE"], return_counts=True)
    shown = ", ".join(f"{n} {k}" for k, n in zip(kinds, counts, strict=True))
    print(f"{args.out}: {len(out)} rows, {shown}, {int(np.sum(out['DISABLED']))} disabled")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
