"""The data shipped with the package, found through ``importlib.resources`` (never beside the
source tree): the ``models/`` folder, installed as the package ``echidna_sim.models``, and the
instrument designs, installed as ``allocator.designs``."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from allocator import InputError
from allocator.positioner import DESIGNS

__all__ = ["models_dir", "designs_dir", "run_config_path"]

MODELS = "echidna_sim.models"


def _folder(package: str) -> Path:
    """The folder of a data package; the package must be installed as plain files."""
    return Path(str(resources.files(package)))


def models_dir() -> Path:
    """The ``models/`` folder: ``$ECHIDNA_SIM_MODELS`` if set, else the installed one."""
    env = os.environ.get("ECHIDNA_SIM_MODELS")
    path = Path(env) if env else _folder(MODELS)
    if not (path / "echidna_spine" / "spine.xml").is_file():
        raise InputError(f"models folder {path} has no echidna_spine/spine.xml")
    return path


def designs_dir() -> Path:
    """The folder of the shipped designs (``designs/`` in the repository)."""
    return _folder(DESIGNS)


def run_config_path(name: str) -> Path:
    """A shipped run configuration (``models/run/<name>.toml``), e.g. ``demo``."""
    path = models_dir() / "run" / f"{name}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in (models_dir() / "run").glob("*.toml"))
        raise InputError(f"unknown run configuration {name!r}; known: {', '.join(known)}")
    return path
