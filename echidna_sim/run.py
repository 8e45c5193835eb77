"""``echidna-sim run``: catalogue -> allocate -> position -> check -> losses -> report.

Stages (each a folder under the output, resumable, see ``stages``):

    allocation       the annealing allocation of every pass (``allocator.run_allocation``)
    position-patch   MuJoCo golf positioning of the ``patch_spines`` spines nearest the centre
    position-field   the fast move model on every spine of the pass
    check-patch      FCL collision check of the patch against the allocator's envelopes
    check-field      the same over the whole field
    losses           tilt, FRD and defocus losses (real tips of the field run, else the patch's)
    report           ``report.html``, one self-contained file

``run_pipeline`` returns the verdict (``verdict``): yield, collision safety and light lost.
"""

from __future__ import annotations

import json
from pathlib import Path

from .stages import StageRunner, digest, file_digest, write_text_atomic

__all__ = ["run_pipeline", "planned_stages", "verdict", "format_verdict"]


def planned_stages(cfg: dict) -> list[str]:
    p = cfg["position"]
    names = ["allocation"]
    if p["patch_spines"]:
        names.append("position-patch")
    if p["field"]:
        names.append("position-field")
    if p["patch_spines"]:
        names.append("check-patch")
    if p["field"]:
        names.append("check-field")
    return names + ["losses", "report"]


def _allocation_config(cfg: dict):
    from allocator import AllocationConfig, AnnealSettings, MeritModel

    pos, a = cfg["positioner"], cfg["allocate"]
    return AllocationConfig(
        geometry=pos["geometry"],
        catalog=cfg["catalog"]["source"],
        field_deg=pos["field_deg"],
        passes=pos["passes"],
        seed=a["seed"],
        anneal=AnnealSettings(trials_per_sp=a["trials_per_sp"], reassign=a["reassign"]),
        merit=MeritModel(tilt_weight=a["tilt_weight"], tilt_reading=a["tilt_reading"]),
        exact=a["exact"],
        exact_time_limit_s=a["exact_time_limit_s"],
        exclusion_reading=a["exclusion_reading"],
        error_fraction=pos["error_fraction"],
        dither=pos["dither"],
        type_layout=pos["type_layout"],
    )


def _write_allocation(cfg: dict, progress: bool):
    def write(folder: Path) -> None:
        from allocator import run_allocation
        from allocator.outputs import write_allocation

        write_allocation(run_allocation(_allocation_config(cfg), progress=progress), folder)

    return write


def _write_position(cfg: dict, allocation: Path, backend: str, progress: bool):
    def write(folder: Path) -> None:
        from .golf import GolfSettings
        from .position import PositionConfig, run_position, write_position

        p = cfg["position"]
        golf = GolfSettings(
            scheme=p["scheme"],
            error_fraction=p["error_fraction"],
            tolerance_um=p["tolerance_um"],
            max_iterations=p["max_iterations"],
            metrology_noise_um=p["metrology_noise_um"],
            dropout=p["dropout"],
            golf_moves=p["golf_moves"],
        )
        pc = PositionConfig(
            allocation=str(allocation),
            pass_number=p["pass"],
            seed=p["seed"],
            backend=backend,
            spines=p["patch_spines"] if backend == "mujoco" else None,
            golf=golf,
        )
        options = {"spread_scale": p["spread_scale"]} if backend == "fast" else None
        write_position(run_position(pc, progress=progress, fast_options=options), folder)

    return write


def _write_check(cfg: dict, allocation: Path, positioning: Path):
    def write(folder: Path) -> None:
        from .check import CheckConfig, run_check, write_check

        c = cfg["check"]
        cc = CheckConfig(
            positioning=str(positioning),
            allocation=str(allocation),
            path_slack_um=c["path_slack_um"],
            resolution_um=c["resolution_um"],
        )
        write_check(run_check(cc), folder)

    return write


def _write_losses(cfg: dict, allocation: Path, positioning: Path):
    def write(folder: Path) -> None:
        from .losses import LossesConfig, run_losses, write_losses

        lc = cfg["losses"]
        write_losses(
            run_losses(
                LossesConfig(
                    allocation=str(allocation),
                    optics=lc["optics"],
                    positioning=str(positioning),
                    focus=lc["focus"],
                    noise=lc["noise"],
                )
            ),
            folder,
        )

    return write


def _files(paths: dict) -> dict:
    """Content digests of those of ``paths`` that are files (a catalogue, a positioner or optics
    TOML): editing the file re-runs the stage, whatever its name."""
    return {k: file_digest(v) for k, v in paths.items() if Path(v).is_file()}


def _position_parameters(cfg: dict, backend: str) -> dict:
    """The ``[position]`` keys a backend's stage uses: toggling the other stage, or a key only
    the other backend reads, does not re-run this one."""
    p = dict(cfg["position"])
    p.pop("field")
    if backend == "mujoco":
        p.pop("spread_scale")
    else:
        p.pop("patch_spines")
    return p


def run_pipeline(
    cfg: dict,
    out: str | Path,
    progress: bool = True,
    config_text: str = "",
    report: bool = True,
    log=print,
) -> dict:
    """Run (or resume) every stage of ``cfg`` under ``out``; returns the verdict."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = planned_stages(cfg) if report else planned_stages(cfg)[:-1]
    bar = tqdm(total=len(names), desc="echidna-sim run", unit="stage", disable=not progress)

    def done(rec):
        bar.update(1)
        state = "up to date, skipped" if rec.skipped else f"done in {rec.seconds:.1f} s"
        if log is not None:
            (bar.write if progress else log)(f"stage {rec.name}: {state}")

    runner = StageRunner(out, done)
    write_text_atomic(
        out / "run.json",
        json.dumps({"config": cfg, "stages": names}, indent=2, default=str) + "\n",
    )
    alloc_inputs = _files({"catalogue": cfg["catalog"]["source"],
                           "geometry": cfg["positioner"]["geometry"]})  # fmt: skip
    alloc_params = {k: cfg[k] for k in ("catalog", "positioner", "allocate")}
    try:
        a = runner.run("allocation", alloc_params, alloc_inputs, _write_allocation(cfg, progress))
        positioned = {}
        for backend, name in (("mujoco", "position-patch"), ("fast", "position-field")):
            if name in names:
                positioned[name] = runner.run(
                    name,
                    _position_parameters(cfg, backend),
                    {"allocation": a.hash},
                    _write_position(cfg, a.folder, backend, progress),
                )
        for pname, cname in (("position-patch", "check-patch"), ("position-field", "check-field")):
            if cname in names:
                runner.run(
                    cname,
                    cfg["check"],
                    {"allocation": a.hash, "positioning": positioned[pname].hash},
                    _write_check(cfg, a.folder, positioned[pname].folder),
                )
        tips = positioned.get("position-field") or positioned["position-patch"]
        runner.run(
            "losses",
            cfg["losses"],
            {"allocation": a.hash, "positioning": tips.hash}
            | _files({"optics": cfg["losses"]["optics"]}),
            _write_losses(cfg, a.folder, tips.folder),
        )
        if report:
            from .report import write_report

            inputs = {n: r.hash for n, r in runner.records.items()}
            runner.run(
                "report",
                {"report": cfg["report"], "config_text": digest(config_text)},
                inputs,
                lambda folder: write_report(out, folder, cfg, config_text),
            )
    finally:
        bar.close()
    return verdict(out, cfg)


def _json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def verdict(out: Path, cfg: dict) -> dict:
    """The one answer a user wants: yield, collision safety, light lost (from the stage files)."""
    out = Path(out)
    s = _json(out / "allocation" / "summary.json")
    y = s["yields"]["total"]
    v = {
        "geometry": cfg["positioner"]["geometry"],
        "catalogue": cfg["catalog"]["source"],
        "target_yield_pct": y["target_yield_pct"],
        "upper_bound_pct": s["bounds"]["upper_bound_target_yield_pct"],
        "exact_optimum_pct": s["bounds"].get("exact", {}).get("target_yield_pct"),
        "fibre_yield_pct": {
            k: t["fibre_yield_pct"] for k, t in s["yields"]["by_spine_type"].items()
        },
        "positioning": {},
        "checks": {},
    }
    planned = planned_stages(cfg)
    for name in [n for n in ("position-patch", "position-field") if n in planned]:
        pj = _json(out / name / "positioning.json")
        if pj is not None:
            t = pj["totals"]
            v["positioning"][name] = {
                "backend": pj["parameters"]["backend"],
                "allocated": t["allocated"],
                "within_tolerance": t["within_tolerance"],
                "tolerance_um": pj["parameters"]["golf"]["tolerance_um"],
                "final_error_um_median": t["final_error_um"].get("median"),
                "iterations_max": t["iterations_max"],
                "instrument_seconds": t["instrument_seconds"],
            }
    for name in [n for n in ("check-patch", "check-field") if n in planned]:
        c = _json(out / name / "check.json")
        if c is not None:
            v["checks"][name] = {
                "spines": c["counts"]["spines"],
                "pair_moves": c["counts"]["pair_moves"],
                "collisions": c["counts"]["collisions"],
                "missed_by_envelopes": c["confusion"]["collided_allowed_missed"],
                "min_clearance_mm": c["min_clearance_mm"]["all_pairs"].get("min"),
            }
    loss = _json(out / "losses" / "losses.json")
    if loss is not None and loss["summary"]["overall"].get("fibres"):
        o = loss["summary"]["overall"]
        v["losses"] = {
            "fibres": o["fibres"],
            "tilt_rms": o["tilt_rms"],
            "tilt_deg_mean": o["tilt_deg_mean"],
            "sn_loss_pct": 100.0 * o["mean_sn_loss"],
            "speed_loss_pct": 100.0 * o["mean_speed_loss"],
        }
    v["collision_free"] = all(c["collisions"] == 0 for c in v["checks"].values())
    report = out / "report.html"
    v["report"] = str(report) if report.is_file() else None
    return v


def _pct(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def format_verdict(v: dict) -> str:
    fib = ", ".join(f"{k} {_pct(p)}%" for k, p in v["fibre_yield_pct"].items())
    lines = [
        f"yield: {_pct(v['target_yield_pct'])}% of the wanted observations (upper bound "
        f"{_pct(v['upper_bound_pct'])}%"
        + (
            f", exact optimum {v['exact_optimum_pct']:.2f}%"
            if v["exact_optimum_pct"] is not None
            else ""
        )
        + f"); fibre yield {fib}",
    ]
    for name, p in v["positioning"].items():
        med = p["final_error_um_median"]
        lines.append(
            f"{name} ({p['backend']}): {p['within_tolerance']} of {p['allocated']} within "
            f"{p['tolerance_um']:g} um"
            + (f", median final error {med:.1f} um" if med is not None else "")
            + f", at most {p['iterations_max']} iterations, {p['instrument_seconds']:.1f} s to "
            "configure"
        )
    for name, c in v["checks"].items():
        clearance = c["min_clearance_mm"]
        lines.append(
            f"{name}: {c['collisions']} collisions in {c['pair_moves']} pair-moves of "
            f"{c['spines']} spines, {c['missed_by_envelopes']} of them allowed by the envelopes"
            + (f", minimum clearance {clearance:.3f} mm" if clearance is not None else "")
        )
    if "losses" in v:
        ls = v["losses"]
        lines.append(
            f"light lost to tilt: S/N {ls['sn_loss_pct']:.2f}%, survey speed "
            f"{ls['speed_loss_pct']:.2f}% (rms tilt {ls['tilt_rms']:.3f} of the patrol radius, "
            f"mean {ls['tilt_deg_mean']:.2f} deg, {ls['fibres']} fibres)"
        )
    lines.append(
        "verdict: "
        + ("no collisions" if v["collision_free"] else "COLLISIONS FOUND")
        + (f"; report {v['report']}" if v.get("report") else "")
    )
    return "\n".join(lines)
