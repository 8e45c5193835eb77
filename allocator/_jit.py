"""The numba options for every kernel of the allocator, set in one place."""

import numba

JIT_OPTIONS = {"nogil": True, "cache": True, "fastmath": False}


def njit(func):
    """Compile ``func`` with the allocator's common numba options."""
    return numba.njit(**JIT_OPTIONS)(func)


def njit_parallel(func):
    """``njit`` with numba's parallel loops (``prange``); for kernels whose iterations are
    independent, so the result does not depend on the number of threads."""
    return numba.njit(parallel=True, **JIT_OPTIONS)(func)
