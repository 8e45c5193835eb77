"""echidna-sim: physics and checking of Echidna tilting-spine positioners, and the command line.

The allocation itself lives in the ``allocator`` package; this package adds what needs physics
(later: MuJoCo positioning, FCL collision checks, optics losses) and the ``echidna-sim`` command.
"""

__all__ = ["main"]


def main(argv=None):
    from .cli import main as _main

    return _main(argv)
