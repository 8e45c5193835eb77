"""Fibre-to-target allocation for fibre positioners by simulated annealing (Saunders et al.).

Pure numpy/scipy/numba: importing it never imports mujoco, fcl or matplotlib.
"""

from .anneal import AnnealResult, AnnealSettings, anneal
from .candidates import Candidates, build_candidates
from .catalog import Catalog, poisson_catalog, read_catalog
from .conflicts import Conflicts, build_conflicts
from .envelopes import EnvelopeModel, candidate_regions
from .errors import InputError
from .lattice import Homes, build_homes
from .merit import MeritModel
from .pipeline import AllocationConfig, AllocationRun, run_allocation
from .positioner import Positioner, load_positioner, preset_names

__all__ = [
    "AllocationConfig",
    "AllocationRun",
    "AnnealResult",
    "AnnealSettings",
    "Candidates",
    "Catalog",
    "Conflicts",
    "EnvelopeModel",
    "Homes",
    "InputError",
    "MeritModel",
    "Positioner",
    "anneal",
    "build_candidates",
    "build_conflicts",
    "build_homes",
    "candidate_regions",
    "load_positioner",
    "poisson_catalog",
    "preset_names",
    "read_catalog",
    "run_allocation",
]
