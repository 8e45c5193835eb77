"""The ``losses`` command: per fibre tilt, FRD and defocus throughput, S/N and survey-speed loss.

Reads an allocation folder (and optionally a positioning folder of one of its passes, whose final
3-D tip positions then replace the requested ones for those fibres: the real tilt, the real drop
below the focal surface, and the fibre's offset from its target), applies an ``OpticsModel`` and
writes ``losses.fits`` (one row per allocated fibre), ``losses_summary.ecsv`` (per class, per
spine type and overall) and ``losses.json`` (everything, with the n(t) fits and the other noise
regimes).  The spine length and patrol radius come from the allocation, the optics from its design
(or ``--optics``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator.errors import InputError
from allocator.outputs import header_cards, package_versions
from allocator.params import check_fields, param
from echidna_sim.artifacts import (
    AllocationFolder,
    LossesFolder,
    match_positioning,
    read_allocation,
    read_positioning,
)
from echidna_sim.artifacts.losses import check_losses
from echidna_sim.design import optics_for_allocation
from echidna_sim.optics.model import OpticsModel, sn_factor
from echidna_sim.optics.preset import FOCUS_MODES, NOISE_REGIMES
from echidna_sim.optics.reach import check_reach
from echidna_sim.optics.tilt_stats import CUBIC, cubic_fit, tilt_summary

__all__ = ["LossesConfig", "run_losses", "losses_of", "write_losses", "summarise"]


@dataclass(frozen=True)
class LossesConfig:
    allocation: str
    optics: str | None = param(None, "optics preset (desi, 4most), a design's name or a TOML "
                               "file (default: the allocation's design's optics)")  # fmt: skip
    positioning: str | None = None  # a positioning folder: real tips instead of the targets
    focus: str | None = param(None, "focus of each pass (default: the optics')",
                              choices=FOCUS_MODES)  # fmt: skip
    noise: str | None = param(None, "noise regime (default: the optics')", choices=NOISE_REGIMES)

    def __post_init__(self):
        check_fields(self)


def _classes(alloc: AllocationFolder, targetid: np.ndarray) -> np.ndarray:
    """The CLASS of each allocated TARGETID (the reader checked they are all in targets.fits)."""
    t = alloc.targets
    ids = np.asarray(t["TARGETID"], np.int64)
    cls = np.asarray(t["CLASS"]).astype(str)
    if targetid.size == 0:
        return np.zeros(0, dtype=cls.dtype if cls.size else "<U1")
    order = np.argsort(ids)
    return cls[order][np.searchsorted(ids[order], targetid)]


def _positioned(pos, alloc: AllocationFolder, alloc_pass, alloc_spine, alloc_tid,
                length_mm: float):  # fmt: skip
    """Final tips of a positioning matched to allocation rows: (mask, arm, offset, pass)."""
    folder = pos.folder if pos.folder is not None else "(positioning in memory)"
    p = match_positioning(alloc, pos)
    where = f"{folder}/positioning.json"
    spines = pos.report["spines"]
    geometry_mm = pos.report["spine_geometry"].get("length_mm")
    if not isinstance(geometry_mm, int | float) or abs(geometry_mm - length_mm) > 1e-6:
        raise InputError(
            f"{where}: spine length {geometry_mm!r} mm is not the allocation's {length_mm:g} mm"
        )
    arm = pos.tip[-1] - pos.pivot  # [N, 3]
    mask = np.zeros(alloc_pass.size, bool)
    arms = np.full((alloc_pass.size, 3), np.nan)
    offset = np.zeros(alloc_pass.size)
    index = {(int(alloc_pass[i]), int(alloc_spine[i])): i for i in range(alloc_pass.size)}
    for k, s in enumerate(pos.spine):
        if pos.role[k] != "allocated":
            continue
        tid = spines[k].get("targetid")
        i = index.get((p, int(s)))
        if i is None or tid != alloc_tid[i]:
            raise InputError(
                f"positioning {folder}: spine {int(s)} of pass {p} is not allocated to "
                f"target {tid!r} in this allocation"
            )
        mask[i] = True
        arms[i] = arm[k]
        offset[i] = 1e3 * float(np.hypot(*(pos.tip[-1, k, :2] - pos.target[k])))
    return mask, arms, offset, p


def _geometry(folder: Path, positioner: dict) -> tuple[float, float]:
    if positioner.get("kind") not in (None, "spine"):
        raise InputError(f"allocation {folder}: not a tilting-spine design (no tilt losses)")
    return tilt_geometry(positioner, folder / "summary.json")


def tilt_geometry(positioner: dict, where) -> tuple[float, float]:
    """(spine length, patrol radius) of a tilting-spine design, mm, if the optics model covers it
    (patrol under 20% of the length); else a one-line ``InputError`` naming ``where``."""
    try:
        length_mm = float(positioner["spine_length_mm"])
        patrol_mm = float(positioner["patrol_radius_mm"])
    except (KeyError, TypeError, ValueError):
        raise InputError(
            f"{where}: positioner needs spine_length_mm and patrol_radius_mm"
        ) from None
    if not (math.isfinite(length_mm) and math.isfinite(patrol_mm) and 0 < patrol_mm < length_mm):
        raise InputError(f"{where}: needs 0 < patrol_radius_mm < spine_length_mm")
    check_reach(length_mm, patrol_mm, where)
    return length_mm, patrol_mm


def run_losses(cfg: LossesConfig, allocation=None, positioning=None) -> dict:
    """Compute everything; returns {'table': astropy Table, 'report': dict}.  ``allocation``
    and ``positioning`` are ``artifacts`` objects (read from the config's folders when not
    given; a positioning is used when one is given either way)."""
    from astropy.table import Table

    folder = Path(cfg.allocation)
    if allocation is None:
        allocation = read_allocation(folder)
    if positioning is None and cfg.positioning is not None:
        positioning = read_positioning(cfg.positioning)
    summary, alloc = allocation.summary, allocation.allocation
    length_mm, patrol_mm = _geometry(folder, summary["positioner"])
    preset, design, notice = optics_for_allocation(summary, f"{folder}/summary.json", cfg.optics)
    preset = dataclasses.replace(
        preset,
        length_mm=length_mm,
        patrol_radius_mm=patrol_mm,
        mode=cfg.focus or preset.mode,
        regime=cfg.noise or preset.regime,
    )
    model = OpticsModel(preset)
    tilt = np.asarray(alloc["TILT"], float)  # the reader checked it lies in [0, 1]
    ppass = np.asarray(alloc["PASS"], int)
    spine = np.asarray(alloc["SPINE"], int)
    tid = np.asarray(alloc["TARGETID"], np.int64)
    cls = _classes(allocation, tid)
    theta = model.tilt_rad(np.minimum(tilt, 1.0))
    drop = model.drop_um(theta)
    offset = np.zeros(tilt.size)
    source = np.full(tilt.size, "allocation", dtype="<U11")
    pos_pass = None
    if positioning is not None:
        mask, arms, off, pos_pass = _positioned(
            positioning, allocation, ppass, spine, tid, length_mm
        )
        norm = np.linalg.norm(arms[mask], axis=1)
        theta[mask] = np.arccos(np.clip(arms[mask, 2] / norm, -1.0, 1.0))
        drop[mask] = 1e3 * (norm - arms[mask, 2])  # the real drop of the tip below its home
        tilt[mask] = np.hypot(arms[mask, 0], arms[mask, 1]) / patrol_mm
        offset[mask] = off[mask]
        source[mask] = "positioning"
        if np.any(theta > preset.max_tilt_rad * 1.05):
            raise InputError(f"positioning {cfg.positioning}: tips beyond the spine's reach")
    frd_tab = model.frd_table(max(float(theta.max(initial=0.0)), preset.max_tilt_rad))
    frd0 = float(model.frd(0.0))
    ap_tab = model.aperture_table(max(float(drop.max(initial=0.0)), 1.0))
    # every pass is its own exposure, focused for its own fibres
    focus_by_pass = {
        int(p): model.focus_um(drop[ppass == p], aperture_table=ap_tab) for p in np.unique(ppass)
    }
    focus = np.array([focus_by_pass[int(p)] for p in ppass])
    defocus = drop - focus
    ap0 = float(model.aperture(0.0))
    t_frd = frd_tab(theta)
    t_ap = ap_tab(np.abs(defocus))
    off_rows = offset > 0
    if np.any(off_rows):
        t_ap[off_rows] = model.aperture(np.abs(defocus[off_rows]), offset[off_rows])
    eta_frd, eta_ap = t_frd / frd0, t_ap / ap0
    sn = sn_factor(eta_frd, eta_ap, preset.regime)
    table = Table(
        {
            "PASS": ppass.astype(np.int16),
            "SPINE": spine.astype(np.int32),
            "SPINE_TYPE": np.asarray(alloc["SPINE_TYPE"]).astype(str),
            "TARGETID": tid,
            "CLASS": cls,
            "TILT": tilt,
            "TILT_DEG": np.degrees(theta),
            "FOCUS_UM": focus,
            "DEFOCUS_UM": defocus,
            "OFFSET_UM": offset,
            "FRD_THROUGHPUT": t_frd,
            "DEFOCUS_THROUGHPUT": t_ap,
            "RELATIVE_THROUGHPUT": eta_frd * eta_ap,
            "SN_LOSS": 1.0 - sn,
            "SPEED_LOSS": 1.0 - sn * sn,
            "SOURCE": source,
        }
    )
    seed = (summary.get("parameters") or {}).get("seed")
    seed = seed if isinstance(seed, int) and not isinstance(seed, bool) else None
    table.meta.update(header_cards(design["name"], design["digest"], seed, summary.get("sky")))
    regimes = {}
    for regime in NOISE_REGIMES:
        f = sn_factor(eta_frd, eta_ap, regime)
        regimes[regime] = {
            "mean_sn_loss": float(np.mean(1.0 - f)) if f.size else None,
            "mean_speed_loss": float(np.mean(1.0 - f * f)) if f.size else None,
        }
    report = {
        "command": "losses",
        "design": design,
        "notices": [notice] if notice else [],
        "parameters": {
            "allocation": str(folder.resolve()),
            "positioning": (str(Path(cfg.positioning).resolve()) if cfg.positioning else None),
            "positioned_pass": pos_pass,
            "optics": preset.to_dict(),
            "focus_mode": preset.mode,
            "noise_regime": preset.regime,
        },
        "reference": {
            "frd_throughput_untilted": frd0,
            "aperture_throughput_in_focus": ap0,
            "note": "losses are relative to an untilted fibre in focus, centred on its target",
        },
        "focus_um_by_pass": focus_by_pass,
        "max_drop_um": float(model.drop_um(preset.max_tilt_rad)),
        "summary": summarise(table, model, frd_tab, ap_tab, frd0, ap0),
        "noise_regimes": regimes,
        "regime_definitions": {
            "sky": "sky-limited; sky loses the FRD light like the object: S/N ~ eta_frd^0.5 eta_ap",
            "background": "noise independent of the fibre's losses: S/N ~ eta_frd eta_ap",
            "source": "object photon noise: S/N ~ (eta_frd eta_ap)^0.5",
            "speed": "survey-speed factor = (S/N factor)^2 in every regime",
        },
        "cubic": CUBIC,
        "versions": package_versions(),
    }
    return {"table": table, "report": report}


def _group_summary(rows, model, frd_tab, ap_tab, frd0, ap0) -> dict:
    tilt = np.asarray(rows["TILT"], float)
    theta = np.radians(np.asarray(rows["TILT_DEG"], float))
    out = {"fibres": int(len(rows))}
    if len(rows) == 0:
        return out
    s = tilt_summary(tilt)
    out.update({f"tilt_{k}": v for k, v in s.items() if k != "n"})
    deg = tilt_summary(np.degrees(theta))
    out.update({f"tilt_deg_{k}": v for k, v in deg.items() if k != "n"})
    d = np.asarray(rows["DEFOCUS_UM"], float)
    out["rms_defocus_um"] = float(np.sqrt(np.mean(d * d)))
    out["mean_frd_throughput"] = float(np.mean(rows["FRD_THROUGHPUT"]))
    out["mean_defocus_throughput"] = float(np.mean(rows["DEFOCUS_THROUGHPUT"]))
    out["mean_relative_throughput"] = float(np.mean(rows["RELATIVE_THROUGHPUT"]))
    out["mean_sn_loss"] = float(np.mean(rows["SN_LOSS"]))
    out["mean_speed_loss"] = float(np.mean(rows["SPEED_LOSS"]))
    # the paper's claim: the mean loss equals the loss of one fibre at the rms tilt
    th_rms = math.sqrt(float(np.mean(theta * theta)))
    e_frd = float(frd_tab(th_rms)) / frd0
    focus = float(np.mean(rows["FOCUS_UM"]))
    e_ap = float(ap_tab(abs(float(model.drop_um(th_rms)) - focus))) / ap0
    f = float(sn_factor(e_frd, e_ap, model.preset.regime))
    out["sn_loss_at_rms_tilt"] = 1.0 - f
    out["speed_loss_at_rms_tilt"] = 1.0 - f * f
    out["cubic_fit"] = cubic_fit(tilt)
    return out


def summarise(table, model, frd_tab, ap_tab, frd0, ap0) -> dict:
    args = (model, frd_tab, ap_tab, frd0, ap0)
    groups = {"overall": _group_summary(table, *args), "class": {}, "spine_type": {}}
    for key, col in (("class", "CLASS"), ("spine_type", "SPINE_TYPE")):
        for name in sorted(set(np.asarray(table[col]).astype(str))):
            rows = table[np.asarray(table[col]).astype(str) == name]
            groups[key][name] = _group_summary(rows, *args)
    return groups


SUMMARY_COLUMNS = (
    "fibres",
    "tilt_mean",
    "tilt_rms",
    "tilt_median",
    "tilt_deg_rms",
    "rms_defocus_um",
    "mean_frd_throughput",
    "mean_defocus_throughput",
    "mean_sn_loss",
    "mean_speed_loss",
    "sn_loss_at_rms_tilt",
)


def summary_table(report: dict):
    from astropy.table import Table

    s = report["summary"]
    rows = [("ALL", "overall", s["overall"])]
    rows += [(name, "class", g) for name, g in s["class"].items()]
    rows += [(name, "spine_type", g) for name, g in s["spine_type"].items()]
    table = Table()
    table["GROUP"] = [r[0] for r in rows]
    table["KIND"] = [r[1] for r in rows]
    for col in SUMMARY_COLUMNS:
        table[col.upper()] = [
            np.nan if r[2].get(col) is None else float(r[2].get(col, np.nan)) for r in rows
        ]
    table["CUBIC_CHI2_PER_DOF"] = [
        float(r[2].get("cubic_fit", {}).get("chi2_per_dof", np.nan)) for r in rows
    ]
    table["CUBIC_K_FIT"] = [
        np.nan if r[2].get("cubic_fit", {}).get("k_fit") is None else r[2]["cubic_fit"]["k_fit"]
        for r in rows
    ]
    return table


def losses_of(result: dict) -> LossesFolder:
    """The losses of ``run_losses`` in memory, as ``read_losses`` would give them after
    ``write_losses``: the same tables (with their units) and report, the same checks."""
    report = json.loads(json.dumps(result["report"], allow_nan=False, default=_json))
    return check_losses(report, result["table"], summary_table(result["report"]), None)


def write_losses(result: dict, out: str | Path) -> None:
    losses_of(result).save(out)


def _json(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def format_losses(report: dict) -> str:
    p = report["parameters"]
    s = report["summary"]
    lines = [
        f"optics {p['optics']['name']}: f/{p['optics']['focal_ratio']:g} beam, obstruction "
        f"{p['optics']['obstruction']:g}, f/{p['optics']['collimator_focal_ratio']:g} "
        f"collimator, FRD sigma {p['optics']['frd_sigma_deg']:g} deg, "
        f'{p["optics"]["core_diameter_um"]:g} um core, seeing {p["optics"]["fwhm_arcsec"]:g}"',
        f"focus '{p['focus_mode']}' per pass, um below the untilted surface: "
        + ", ".join(f"{k}: {v:.1f}" for k, v in report["focus_um_by_pass"].items())
        + " "
        f"(maximum drop {report['max_drop_um']:.1f} um); noise regime '{p['noise_regime']}'",
        "group            fibres  tilt mean  rms   median  rms deg  defocus rms um  "
        "FRD T   S/N loss %  speed loss %",
    ]
    rows = [("ALL", s["overall"])] + list(s["class"].items())
    if len(s["spine_type"]) > 1:
        rows += [(f"type {k}", v) for k, v in s["spine_type"].items()]
    for name, g in rows:
        if not g.get("fibres"):
            lines.append(f"{name:<16} {0:>6}")
            continue
        lines.append(
            f"{name:<16} {g['fibres']:>6}  {g['tilt_mean']:>9.3f} {g['tilt_rms']:>5.3f} "
            f"{g['tilt_median']:>7.3f} {g['tilt_deg_rms']:>8.3f} {g['rms_defocus_um']:>15.1f}  "
            f"{g['mean_frd_throughput']:.4f} {100 * g['mean_sn_loss']:>11.2f} "
            f"{100 * g['mean_speed_loss']:>13.2f}"
        )
    o = s["overall"]
    if o.get("fibres"):
        fit = o["cubic_fit"]
        if "chi2" in fit and fit["k_fit"] is not None:
            lines.append(
                f"n(t) = 4t(1-t^2): chi2/dof {fit['chi2_per_dof']:.2f} ({fit['dof']} dof), KS D "
                f"{fit['ks_statistic']:.4f} (p {fit['ks_p_value']:.3g}); fitted "
                f"n ~ t(1-t^2)^k: k = {fit['k_fit']:.3f} +- {fit['k_fit_error']:.3f}"
            )
        lines.append(
            f"one fibre at the rms tilt loses {100 * o['sn_loss_at_rms_tilt']:.2f}% S/N "
            f"(mean over fibres {100 * o['mean_sn_loss']:.2f}%)"
        )
    others = ", ".join(
        f"{k} {100 * v['mean_sn_loss']:.2f}% / {100 * v['mean_speed_loss']:.2f}%"
        for k, v in report["noise_regimes"].items()
        if v["mean_sn_loss"] is not None
    )
    lines.append(f"S/N / speed loss by noise regime: {others}")
    return "\n".join(lines)
