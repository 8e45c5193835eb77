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
from dataclasses import dataclass, field
from pathlib import Path

from allocator.errors import InputError

from . import artifacts
from .stages import (
    STAGES,
    StageRunner,
    digest,
    file_digest,
    sweep_temporaries,
    write_text_atomic,
)

__all__ = [
    "STAGES",
    "RunPlan",
    "preflight",
    "run_pipeline",
    "planned_stages",
    "verdict",
    "format_verdict",
]


@dataclass(frozen=True)
class RunPlan:
    """What a configuration will run, decided before any folder is touched: the stages in order,
    the configured stages the design cannot run (stage -> why), and the resource estimate."""

    stages: tuple[str, ...]
    skipped: dict = field(default_factory=dict)
    resources: object = None


def _configured(cfg: dict) -> list[str]:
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


def _design_gaps(cfg: dict) -> dict[str, str]:
    """The configured stages this design cannot run, with the reason (one line each)."""
    from allocator.pipeline import resolve_positioner

    pos = resolve_positioner(_allocation_config(cfg))
    gaps: dict[str, str] = {}
    if not pos.is_spine:
        why = f"design {pos.name!r} is {pos.kind}, not a tilting spine: no spine model"
        gaps = {n: why for n in ("position-patch", "position-field", "check-patch",
                                 "check-field")}  # fmt: skip
        gaps["losses"] = f"design {pos.name!r} is {pos.kind}: no tilt losses"
        return gaps
    from .position import spine_preset_for

    try:
        preset = spine_preset_for(pos.to_dict())
    except InputError as exc:
        why = f"no spine model for design {pos.name!r} ({exc})"
        return {n: why for n in ("position-patch", "position-field", "check-patch",
                                 "check-field", "losses")}  # fmt: skip
    from .losses import tilt_geometry

    try:
        tilt_geometry(pos.to_dict(), f"design {pos.name!r}")
    except InputError as exc:
        gaps["losses"] = f"no tilt losses ({exc})"
    from .fast_model import load_fast_model

    try:
        load_fast_model(preset, preset.nonideal.zenith_deg)
    except InputError as exc:
        gaps["position-field"] = gaps["check-field"] = f"no fast move model ({exc})"
    return gaps


def planned_stages(cfg: dict) -> list[str]:
    """The stages that run: those configured that the design supports."""
    return _supported(_configured(cfg), _design_gaps(cfg))


def _supported(configured: list[str], gaps: dict) -> list[str]:
    names = [n for n in configured if n not in gaps]
    if "losses" in names and not any(n.startswith("position-") for n in names):
        names.remove("losses")  # losses need a positioning's real tips
    return names


def preflight(cfg: dict) -> RunPlan:
    """Everything about ``cfg`` that can be known before a folder is touched: the catalogue's
    content (read and checked), the stages the design supports, the allocation's memory
    estimate (checked against the limit by ``run_pipeline`` when the allocation is to be built:
    resuming a finished allocation needs no memory)."""
    from allocator.catalog import read_catalog
    from allocator.pipeline import MOCK_CATALOGS, estimate_resources, resolve_positioner

    acfg = _allocation_config(cfg)
    n_targets = None
    source = cfg["catalog"]["source"]
    if source != "poisson" and source not in MOCK_CATALOGS:
        where = f"[catalog] source {source}"
        try:
            n_targets = read_catalog(source, resolve_positioner(acfg)).n_targets
        except InputError as exc:
            raise InputError(f"{where}: {exc}" if source not in str(exc) else str(exc)) from None
    estimate = estimate_resources(acfg, n_targets)
    configured = _configured(cfg)
    gaps = _design_gaps(cfg)
    stages = _supported(configured, gaps)
    skipped = {n: gaps.get(n, "no positioning to take the tips from") for n in configured
               if n not in stages}  # fmt: skip
    return RunPlan(tuple(stages), skipped, estimate)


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


def _write_allocation(cfg: dict, progress: bool, max_memory_gb):
    def write(folder: Path) -> None:
        from allocator import run_allocation
        from allocator.outputs import write_allocation

        run = run_allocation(_allocation_config(cfg), progress=progress,
                             max_memory_gb=max_memory_gb)  # fmt: skip
        write_allocation(run, folder)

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


def _allocation_parameters(cfg: dict) -> dict:
    """The allocation's key: the sections that decide it (a memory limit does not)."""
    out = {k: dict(cfg[k]) for k in ("catalog", "positioner", "allocate")}
    out["allocate"].pop("max_memory_gb", None)
    return out


def run_pipeline(
    cfg: dict,
    out: str | Path,
    progress: bool = True,
    config_text: str = "",
    report: bool = True,
    log=print,
    plan: RunPlan | None = None,
    max_memory_gb: float | None = None,
) -> dict:
    """Run (or resume) every stage of ``cfg`` under ``out``; returns the verdict.

    ``plan`` is ``preflight``'s (made when none is given), before ``out`` is touched; then the
    folder is owned through ``run_folder.RunFolder`` (locked, judged, and removed on a failure
    only when this run made it and no stage finished)."""
    from .run_folder import RunFolder

    plan = plan or preflight(cfg)
    with RunFolder(out) as folder:
        return _run_stages(cfg, folder, plan, progress, config_text, report, log, max_memory_gb)


def _run_stages(cfg, out: Path, plan: RunPlan, progress, config_text, report, log, max_memory_gb):
    from tqdm import tqdm

    from allocator.resources import check_memory

    limit = max_memory_gb if max_memory_gb is not None else cfg["allocate"].get("max_memory_gb")
    names = [n for n in plan.stages if report or n != "report"]
    bar = tqdm(total=len(names), desc="echidna-sim run", unit="stage", disable=not progress)

    def say(line: str) -> None:
        if log is not None:
            (bar.write if progress else log)(line)

    def done(rec):
        bar.update(1)
        say(f"stage {rec.name}: " + ("up to date, skipped" if rec.skipped
                                     else f"done in {rec.seconds:.1f} s"))  # fmt: skip

    for name, why in plan.skipped.items():
        if report or name != "report":
            say(f"stage {name}: not run, {why}")
    sweep_temporaries(out, list(STAGES), say)
    runner = StageRunner(out, done, say)
    alloc_inputs = _files({"catalogue": cfg["catalog"]["source"],
                           "geometry": cfg["positioner"]["geometry"]})  # fmt: skip
    alloc_params = _allocation_parameters(cfg)

    def read_alloc(folder):
        return artifacts.read_allocation(folder, full=True)

    if plan.resources is not None and not runner.up_to_date(
        "allocation", alloc_params, alloc_inputs, read_alloc
    ):
        check_memory(plan.resources, limit)  # before anything of the folder is changed
    record = json.dumps({"config": cfg, "stages": names, "skipped": plan.skipped}, indent=2,
                        default=str) + "\n"  # fmt: skip
    write_text_atomic(out / "run.json", record)
    try:
        a = runner.run(
            "allocation", alloc_params, alloc_inputs,
            _write_allocation(cfg, progress, limit), read_alloc,
        )  # fmt: skip
        positioned = {}
        for backend, name in (("mujoco", "position-patch"), ("fast", "position-field")):
            if name in names:
                positioned[name] = runner.run(
                    name,
                    _position_parameters(cfg, backend),
                    {"allocation": a.outputs_digest},
                    _write_position(cfg, a.folder, backend, progress),
                    lambda f: _read_matched_positioning(f, a.artifact),
                )
        for pname, cname in (("position-patch", "check-patch"), ("position-field", "check-field")):
            if cname in names:
                pos = positioned[pname]
                runner.run(
                    cname,
                    cfg["check"],
                    {"allocation": a.outputs_digest, "positioning": pos.outputs_digest},
                    _write_check(cfg, a.folder, pos.folder),
                    lambda f, pos=pos: artifacts.read_check(f, pos.artifact),
                )
        if "losses" in names:
            tips = positioned.get("position-field") or positioned["position-patch"]
            runner.run(
                "losses",
                cfg["losses"],
                {"allocation": a.outputs_digest, "positioning": tips.outputs_digest}
                | _files({"optics": cfg["losses"]["optics"]}),
                _write_losses(cfg, a.folder, tips.folder),
                lambda f: artifacts.read_losses(f, a.artifact),
            )
        if report:
            from .report import write_report

            inputs = {n: r.outputs_digest for n, r in runner.records.items()}
            found = {n: r.artifact for n, r in runner.records.items()}
            rep = runner.run(
                "report",
                {"report": cfg["report"], "config_text": _config_digest(config_text)},
                inputs,
                lambda folder: write_report(out, folder, cfg, config_text, found, names),
                artifacts.read_report,
            )
            _publish_report(out, rep.artifact, say)
    finally:
        bar.close()
    return verdict(out, cfg, {n: r.artifact for n, r in runner.records.items()}, names)


def _config_digest(config_text: str) -> str:
    """The report's key for the configuration it shows as given: its TOML content (not its
    layout or comments), less the memory limit, which is part of no stage's key."""
    import tomllib

    try:
        raw = tomllib.loads(config_text)
    except tomllib.TOMLDecodeError:  # not from a file (an API caller's text): as it is
        return digest(config_text)
    raw.get("allocate", {}).pop("max_memory_gb", None)
    return digest(raw)


def _read_matched_positioning(folder: Path, alloc) -> artifacts.Positioning:
    pos = artifacts.read_positioning(folder)
    artifacts.match_positioning(alloc, pos)
    return pos


def _publish_report(out: Path, text: str, say) -> None:
    """``OUT/report.html``: the report stage's verified copy, rewritten when it differs."""
    top = out / "report.html"
    try:
        same = top.is_file() and top.read_text() == text
    except (OSError, UnicodeDecodeError):
        same = False
    if not same:
        if top.exists():
            say("report.html does not verify (differs from report/report.html); rewritten")
        write_text_atomic(top, text)


def _read_all(out: Path, names: list[str]) -> dict:
    """The artifacts of a finished run folder, each through its reader."""
    found: dict = {"allocation": artifacts.read_allocation(out / "allocation")}
    for name in ("position-patch", "position-field"):
        if name in names:
            found[name] = artifacts.read_positioning(out / name)
    for pname, cname in (("position-patch", "check-patch"), ("position-field", "check-field")):
        if cname in names:
            found[cname] = artifacts.read_check(out / cname, found[pname])
    if "losses" in names:
        found["losses"] = artifacts.read_losses(out / "losses", found["allocation"])
    return found


def verdict(out: Path, cfg: dict, found: dict | None = None, names: list | None = None) -> dict:
    """The one answer a user wants: yield, collision safety, light lost, from the stages'
    verified artifacts (``found``; read through ``artifacts`` when not given)."""
    out = Path(out)
    names = list(names) if names is not None else planned_stages(cfg)
    found = found if found is not None else _read_all(out, names)
    s = found["allocation"].summary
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
    for name in [n for n in ("position-patch", "position-field") if n in names]:
        pj = found[name].report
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
    for name in [n for n in ("check-patch", "check-field") if n in names]:
        c = found[name].report
        v["checks"][name] = {
            "spines": c["counts"]["spines"],
            "pair_moves": c["counts"]["pair_moves"],
            "collisions": c["counts"]["collisions"],
            "missed_by_envelopes": c["confusion"]["collided_allowed_missed"],
            "min_clearance_mm": c["min_clearance_mm"]["all_pairs"].get("min"),
        }
    if "losses" in names and found["losses"].report["summary"]["overall"].get("fibres"):
        o = found["losses"].report["summary"]["overall"]
        v["losses"] = {
            "fibres": o["fibres"],
            "tilt_rms": o["tilt_rms"],
            "tilt_deg_mean": o["tilt_deg_mean"],
            "sn_loss_pct": 100.0 * o["mean_sn_loss"],
            "speed_loss_pct": 100.0 * o["mean_speed_loss"],
        }
    v["collision_checked"] = bool(v["checks"])
    v["collision_free"] = all(c["collisions"] == 0 for c in v["checks"].values())
    report = out / "report.html"
    v["report"] = str(report) if "report" in names and report.is_file() else None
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
    if not v.get("collision_checked", True):
        state = "allocation only, no collision check (the design has no spine model)"
    else:
        state = "no collisions" if v["collision_free"] else "COLLISIONS FOUND"
    lines.append("verdict: " + state + (f"; report {v['report']}" if v.get("report") else ""))
    return "\n".join(lines)
