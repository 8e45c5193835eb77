"""One driver that every command and script calls: geometry -> catalogue -> candidates ->
conflicts -> annealing -> yields and bounds."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .anneal import AnnealResult, AnnealSettings, make_problem
from .bounds_summary import LP_MAX_CANDIDATES, run_bounds
from .candidates import Candidates, build_candidates
from .catalog import Catalog, poisson_catalog, read_catalog
from .conflicts import Conflicts, build_conflicts
from .lattice import Homes, build_homes
from .merit import MeritModel
from .mock_catalogs import desi_mock, fourmost_mock
from .params import DEFAULT_SEED, ParameterError, check_fields, param
from .polish import PolishSettings
from .positioner import DITHERS, EXCLUSION_READINGS, TYPE_LAYOUTS, Positioner, load_positioner
from .priority import PRIORITY_RULES, anneal_strict, priority_levels
from .resources import MAX_FIELD_DEG, ResourceEstimate, check_memory, estimate_allocation
from .search import search
from .sky import Pointing, read_tiles
from .strategy import run_survey
from .workers import resolve_workers
from .yields import yield_table

__all__ = [
    "AllocationConfig",
    "AllocationRun",
    "run_allocation",
    "estimate_resources",
    "MOCK_CATALOGS",
]

# built-in mock catalogues (allocator/mock_catalogs.py) and the passes after which their
# outcomes are revealed (the paper re-allocates DESI's passes 2-5 after pass 1)
MOCK_CATALOGS = {"desi-mock": (1,), "4most-high": (), "4most-low": ()}


@dataclass(frozen=True)
class AllocationConfig:
    """Everything that determines an allocation; same config, same result."""

    geometry: str = param("desi-echidna", "design name or TOML file (echidna-sim presets)")
    catalog: str = param("poisson", "poisson, desi-mock, 4most-high, 4most-low, or a "
                         "FITS/ECSV/CSV catalogue")  # fmt: skip
    field_deg: float | None = param(None, "field size: a square field's side, a circle's diameter "
                                    "(default: the design's)",
                                    unit="deg", gt=0, le=MAX_FIELD_DEG)  # fmt: skip
    passes: int | None = param(None, "passes (default: the design's)", ge=1, le=100)
    seed: int = param(DEFAULT_SEED, "random seed", ge=0, le=2**63 - 1)
    anneal: AnnealSettings = field(default_factory=AnnealSettings)
    merit: MeritModel = field(default_factory=MeritModel)
    polish: PolishSettings = field(default_factory=PolishSettings)
    exact: bool = param(False, "also solve the exact optimum by MILP (small fields) and write "
                        "the gap")  # fmt: skip
    exact_time_limit_s: float = param(300.0, "time limit of the MILP", unit="s", gt=0, le=1e6)
    disabled: tuple[int, ...] = ()
    exclusion_reading: str = param("separation", "the paper's exclusion radius as the minimum "
                                   "separation, or as a keep-out radius",
                                   choices=EXCLUSION_READINGS)  # fmt: skip
    move_error_fraction: float | None = param(None, "the envelopes' maximum move error e, a "
                                              "fraction of the move (default: the design's)",
                                              gt=0, lt=1, aliases=("error_fraction",))  # fmt: skip
    dither: str | None = param(None, "home dither between passes (default: the design's)",
                               choices=DITHERS)  # fmt: skip
    type_layout: str | None = param(None, "how spine types share the lattice (default: the "
                                    "design's)", choices=TYPE_LAYOUTS)  # fmt: skip
    priority: str = param("weight", "PRIORITY as the paper's weight factor, or strict: a higher "
                          "PRIORITY always wins, SUBPRIORITY breaks ties",
                          choices=PRIORITY_RULES)  # fmt: skip
    ra_cen_deg: float | None = param(None, "field centre RA (default: the tiles file's, the "
                                     "catalogue header's, or the targets' mean)", unit="deg",
                                     ge=-360, le=360, flag="--ra-cen")  # fmt: skip
    dec_cen_deg: float | None = param(None, "field centre Dec (given with its RA)", unit="deg",
                                      ge=-90, le=90, flag="--dec-cen")  # fmt: skip
    tiles: str | None = param(
        None,
        "tiles file (TILEID, RA, DEC, PASS, optional PA): one "
        "pointing per pass; sets the passes and replaces the dither",
    )
    lp: bool | None = None  # None: when the field is small enough

    def __post_init__(self):
        check_fields(self)
        if (self.ra_cen_deg is None) != (self.dec_cen_deg is None):
            raise ParameterError("ra_cen_deg", text="{name} and the field centre's Dec go "
                                 "together: give both or neither")  # fmt: skip

    @property
    def centre(self) -> tuple[float, float] | None:
        return None if self.ra_cen_deg is None else (self.ra_cen_deg, self.dec_cen_deg)


@dataclass
class AllocationRun:
    config: AllocationConfig
    positioner: Positioner
    homes: Homes
    catalog: Catalog
    candidates: Candidates
    conflicts: Conflicts
    result: AnnealResult
    yields: dict
    bounds: dict
    timings_s: dict
    strategy: list | None = None  # the survey's stages, for mock catalogues with outcomes
    resources: ResourceEstimate | None = None  # the estimate checked before building
    notes: tuple[str, ...] = ()  # one-line notices for the user, also in summary.json
    priority_levels: list | None = None  # the strict rule's record per PRIORITY level

    @property
    def sky(self) -> dict | None:
        """The sky frame, when the catalogue is on the sky: centre, projection, where the centre
        came from, the tiles (``allocator.sky.Sky.to_dict``); None otherwise."""
        return None if self.catalog.sky is None else self.catalog.sky.to_dict()

    @property
    def chosen(self) -> np.ndarray:
        """Indices of the allocated candidates, in fibre order."""
        return self.result.assigned(self.candidates.n)


def resolve_positioner(cfg: AllocationConfig) -> Positioner:
    pos = load_positioner(cfg.geometry)
    changes = {
        k: v
        for k, v in (
            ("move_error_fraction", cfg.move_error_fraction),
            ("dither", cfg.dither),
            ("type_layout", cfg.type_layout),
        )
        if v is not None
    }
    if cfg.tiles is not None:  # the pointings move the sky instead of the homes
        if cfg.dither not in (None, "none"):
            raise ParameterError("dither", "cannot be used with a tiles file (its pointings "
                                 "are the dither)")  # fmt: skip
        changes["dither"] = "none"
    return dataclasses.replace(pos, **changes) if changes else pos


def resolve_tiles(cfg: AllocationConfig) -> tuple[Pointing, ...] | None:
    """The pointings of ``cfg.tiles``, checked against the catalogue and ``passes``."""
    if cfg.tiles is None:
        return None
    if cfg.catalog == "poisson" or cfg.catalog in MOCK_CATALOGS:
        raise ParameterError("tiles", "needs a catalogue on the sky (RA/DEC), not "
                             f"{cfg.catalog!r}")  # fmt: skip
    tiles = read_tiles(cfg.tiles)
    if cfg.passes is not None and cfg.passes != len(tiles):
        raise ParameterError("passes", f"is {cfg.passes} but the tiles file {cfg.tiles} has "
                             f"{len(tiles)} pointings (one per pass)")  # fmt: skip
    return tiles


def _passes(cfg: AllocationConfig, pos: Positioner, tiles) -> int:
    if tiles is not None:
        return len(tiles)
    return pos.passes if cfg.passes is None else cfg.passes


def _estimate(cfg: AllocationConfig, pos: Positioner, homes: Homes, n_targets: int):
    lp = cfg.lp if cfg.lp is not None else cfg.exact or None
    if lp is None:  # the LP bound is computed on small fields unless asked
        guess = estimate_allocation(
            pos.kind,
            pos.pitch_mm,
            pos.patrol_radius_mm,
            homes.n_spines,
            homes.n_passes,
            n_targets,
            cfg.anneal.trials,
            False,
        )
        lp = guess.candidates <= LP_MAX_CANDIDATES
    return estimate_allocation(
        pos.kind, pos.pitch_mm, pos.patrol_radius_mm, homes.n_spines, homes.n_passes, n_targets,
        cfg.anneal.trials, bool(lp),
    )  # fmt: skip


def estimate_resources(cfg: AllocationConfig, n_targets: int | None = None) -> ResourceEstimate:
    """The memory and trials ``cfg`` will take, without building anything large; ``n_targets``
    (else: a Poisson field's, or the mock's) counts the catalogue."""
    pos = resolve_positioner(cfg)
    field_deg = pos.field_deg if cfg.field_deg is None else cfg.field_deg
    passes = _passes(cfg, pos, resolve_tiles(cfg))
    homes = build_homes(pos, field_deg, passes, np.random.default_rng(0), list(cfg.disabled))
    if n_targets is None:
        if cfg.catalog in MOCK_CATALOGS:
            n_targets = make_mock(cfg.catalog, pos, homes, cfg.seed).catalog.n_targets
        else:  # Poisson: as many targets as enabled fibres
            n_targets = int(np.count_nonzero(~homes.disabled)) * homes.n_passes
    return _estimate(cfg, pos, homes, n_targets)


def run_allocation(
    cfg: AllocationConfig,
    progress: bool = False,
    max_memory_gb: float | None = None,
    catalog_table=None,
    workers: int | None = None,
    window_runner=None,
) -> AllocationRun:
    """Run the whole allocation for ``cfg``.  Before the candidates and conflicts are built, their
    memory is estimated (``allocator.resources``) and checked against ``max_memory_gb`` (default:
    the memory available), with a one-line ``InputError`` above it.  ``catalog_table`` (an
    astropy Table) is the catalogue instead of ``cfg.catalog``, which then only labels it.
    ``workers`` threads (None: every core) share the conflicts and the window polish; the result
    is the same for any number. ``window_runner`` solves the polish's windows elsewhere (a Dask
    cluster: ``echidna_sim.pipeline.dask_windows``), with the same result."""
    workers = resolve_workers(workers)
    timings = {}
    t = time.perf_counter()
    pos = resolve_positioner(cfg)
    field_deg = pos.field_deg if cfg.field_deg is None else cfg.field_deg
    tiles = resolve_tiles(cfg)
    passes = _passes(cfg, pos, tiles)
    rng = np.random.default_rng(cfg.seed)
    homes = build_homes(pos, field_deg, passes, rng, disabled=list(cfg.disabled))
    if catalog_table is None and cfg.catalog in MOCK_CATALOGS:
        if cfg.priority == "strict" or cfg.centre is not None:
            name = "priority" if cfg.priority == "strict" else "ra_cen_deg"
            raise ParameterError(name, f"applies to catalogue files and tables, not {cfg.catalog}")
        return _run_mock(cfg, pos, homes, timings, t, max_memory_gb, workers)
    if catalog_table is None and cfg.catalog == "poisson":
        if cfg.centre is not None:
            raise ParameterError("ra_cen_deg", "applies to catalogues on the sky, not poisson")
        cat = poisson_catalog(homes, rng)
    else:
        source = cfg.catalog if catalog_table is None else catalog_table
        cat = read_catalog(source, pos, centre=cfg.centre, tiles=tiles)
    notes = list(cat.notes)
    if cat.subpriority is not None and cfg.priority == "weight":
        notes.append("SUBPRIORITY is not used by the 'weight' priority rule (the paper's merit); "
                     "the 'strict' rule breaks ties with it")  # fmt: skip
    timings["catalogue"] = time.perf_counter() - t
    estimate = _estimate(cfg, pos, homes, cat.n_targets)
    check_memory(estimate, max_memory_gb)
    t = time.perf_counter()
    cands = build_candidates(pos, homes, cat, cfg.merit, workers)
    timings["candidates"] = time.perf_counter() - t
    t = time.perf_counter()
    conf = build_conflicts(
        pos,
        homes,
        cat,
        cands,
        pos.min_separation_mm(cfg.exclusion_reading),
        pos.move_error_fraction,
        workers,
    )
    timings["conflicts"] = time.perf_counter() - t
    levels = None
    if cfg.priority == "strict":
        settings = cfg.anneal
        if settings.moves == "chains":  # the rule's levels are annealed, then rerouted
            settings = dataclasses.replace(settings, moves="paper")
            notes.append("the strict priority rule anneals each level with the paper's moves "
                         "and its own reroute moves; ejection chains and the window polish "
                         "serve the weight rule")  # fmt: skip
        result, levels = anneal_strict(
            cands, conf, cat, homes.disabled, cfg.merit, settings, cfg.seed, progress
        )
    else:
        prob = make_problem(cands, conf, cat.numobs, homes.disabled, cfg.merit)
        result = search(
            prob, cands, conf, cat.numobs, homes.disabled, prob.reobs, cfg.anneal, cfg.polish,
            cfg.seed, homes.base_xy_mm, pos.pitch_mm, workers, progress, window_runner,
        )  # fmt: skip
    timings["anneal"] = result.seconds
    if result.search is not None:
        timings["search_after_anneal"] = result.search["seconds_after_anneal"]
    yields = _yields(homes, cat, cands, result)
    t = time.perf_counter()
    bounds = run_bounds(cfg, cands, conf, cat, yields, homes, pos.pitch_mm, result)
    timings["bounds"] = time.perf_counter() - t
    return AllocationRun(
        cfg, pos, homes, cat, cands, conf, result, yields, bounds, timings, None, estimate,
        tuple(notes), levels,
    )  # fmt: skip


def make_mock(name: str, pos: Positioner, homes: Homes, seed: int):
    """The built-in mock ``name`` on the field of ``homes`` (one-line errors for a misfit)."""

    mm_per_deg = 3600.0 * pos.plate_scale_mm_per_arcsec
    if name == "desi-mock":
        if len(pos.type_names) != 1:
            raise ParameterError("catalog", "desi-mock needs a design with one spine type")
        return desi_mock(homes.field_mm, mm_per_deg, homes.n_passes, seed)
    if set(pos.type_names) != {"LR", "HR"}:
        raise ParameterError("catalog", f"{name} needs a design with LR and HR spine types")
    return fourmost_mock(homes.field_mm, mm_per_deg, name.split("-")[1], seed, pos.type_names)


def _run_mock(cfg, pos, homes, timings, t, max_memory_gb, workers) -> AllocationRun:
    """A mock catalogue through the survey strategy (``strategy.run_survey``)."""

    mock = make_mock(cfg.catalog, pos, homes, cfg.seed)
    timings["catalogue"] = time.perf_counter() - t
    estimate = _estimate(cfg, pos, homes, mock.catalog.n_targets)
    check_memory(estimate, max_memory_gb)
    reveal = tuple(k for k in MOCK_CATALOGS[cfg.catalog] if k < homes.n_passes)
    t = time.perf_counter()
    survey = run_survey(
        pos, homes, mock, cfg.merit, cfg.anneal, cfg.seed, reveal, cfg.exclusion_reading,
        cfg.polish, workers,
    )  # fmt: skip
    timings["survey"] = time.perf_counter() - t
    # the catalogue as it turned out: NUMOBS is the true number wanted
    cat = dataclasses.replace(mock.catalog, numobs=survey.desired.astype(np.int32))
    sp = max(int(np.count_nonzero(~homes.disabled)) * homes.n_passes, 1)
    result = AnnealResult(
        survey.choice,
        survey.nobs.astype(np.int32),
        survey.trials,
        survey.counts,
        survey.quenched,
        survey.anneal_seconds,
        1.0 / (1000.0 * sp),
        cfg.anneal.final_beta,
    )
    cands, conf = survey.candidates, survey.conflicts
    yields = _yields(homes, cat, cands, result)
    t = time.perf_counter()
    bounds = run_bounds(cfg, cands, conf, cat, yields, homes, pos.pitch_mm, result)
    timings["bounds"] = time.perf_counter() - t
    return AllocationRun(
        cfg, pos, homes, cat, cands, conf, result, yields, bounds, timings, survey.stages, estimate
    )


def _yields(homes: Homes, cat: Catalog, cands: Candidates, result: AnnealResult) -> dict:
    chosen = result.assigned(cands.n)
    reachable = np.zeros(cat.n_targets, bool)
    reachable[cands.target] = True
    enabled = ~homes.disabled
    n_types = len(homes.type_names)
    fibres = np.array(
        [
            np.count_nonzero(enabled & (homes.spine_type == t)) * homes.n_passes
            for t in range(n_types)
        ]
    )
    alloc = np.bincount(homes.spine_type[cands.spine[chosen]], minlength=n_types)
    table = yield_table(
        cat.cls,
        cat.numobs,
        result.nobs,
        reachable,
        cat.target_type,
        homes.type_names,
        fibres,
        alloc,
    )
    values, level = priority_levels(cat.priority)
    if values.size > 1:  # what each PRIORITY got: the strict rule's objective, level by level
        made = np.minimum(result.nobs, cat.numobs)
        table["by_priority"] = {
            _priority_key(v): {
                "targets": int(np.count_nonzero(level == k)),
                "observations_desired": int(cat.numobs[level == k].sum()),
                "observations_made": int(made[level == k].sum()),
                "targets_complete": int(np.count_nonzero((made >= cat.numobs) & (level == k))),
            }
            for k, v in enumerate(values)
        }
    return table


def _priority_key(value: float) -> str:
    """A PRIORITY as summary.json names it: exact ("3400", "2.5"), never rounded."""
    return str(int(value)) if float(value).is_integer() else repr(float(value))
