"""The numba options for every kernel of the allocator, set in one place."""

import numba

JIT_OPTIONS = {"nogil": True, "cache": True, "fastmath": False}


def njit(func):
    """Compile ``func`` with the allocator's common numba options."""
    return numba.njit(**JIT_OPTIONS)(func)
