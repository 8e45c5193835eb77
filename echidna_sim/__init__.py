"""echidna-sim: physics and checking of Echidna tilting-spine positioners, and the command line.

The allocation itself lives in the ``allocator`` package; this package adds what needs physics:
the MuJoCo spine model and stick-slip drive (``spine_model``, ``field``, ``stepsize``), golf
positioning with metrology (``golf``, ``calibration``), the fast move model (``fast_model``), the
optics losses of tilting (``frd``, ``aperture``, ``optics``, ``losses``) and the ``echidna-sim``
command.  Names are imported on first use, so ``import echidna_sim`` stays
light (MuJoCo loads only when a physics name is used).  ``allocate``, ``position``, ``check``
and ``losses`` are the Python API for notebooks (``echidna_sim.api``).
"""

from importlib import import_module

__all__ = [
    "main",
    "allocate",
    "position",
    "check",
    "losses",
    "Design",
    "load_design",
    "SimulationError",
    "SpinePreset",
    "load_spine_preset",
    "spine_shape",
    "FieldSim",
    "sample_spine_params",
    "measure_step",
    "GolfSettings",
    "run_golf",
    "FastBackend",
    "run_patch",
    "OpticsPreset",
    "load_optics_preset",
    "OpticsModel",
    "frd_throughput",
    "aperture_throughput",
    "run_losses",
]

_WHERE = {
    "allocate": "api",
    "position": "api",
    "check": "api",
    "losses": "api",
    "Design": "design",
    "load_design": "design",
    "SimulationError": "errors",
    "SpinePreset": "physics.spine_model",
    "load_spine_preset": "design",
    "spine_shape": "physics.spine_model",
    "FieldSim": "physics.field",
    "sample_spine_params": "physics.nonideal",
    "measure_step": "physics.stepsize",
    "GolfSettings": "physics.golf",
    "run_golf": "physics.golf",
    "FastBackend": "physics.fast_model",
    "run_patch": "physics.patch",
    "OpticsPreset": "optics.preset",
    "load_optics_preset": "design",
    "OpticsModel": "optics.model",
    "frd_throughput": "optics.frd",
    "aperture_throughput": "optics.aperture",
    "run_losses": "optics.losses",
}


def main(argv=None):
    from echidna_sim.cli import main as _main

    return _main(argv)


def __getattr__(name):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module 'echidna_sim' has no attribute {name!r}")
