"""The physics error: a simulation that blew up (NaN, MuJoCo instability warnings).

Never continued silently; the command line reports it in one line with exit code 3.
"""

__all__ = ["SimulationError"]


class SimulationError(RuntimeError):
    """The simulation blew up (NaN, instability); it is never continued silently."""
