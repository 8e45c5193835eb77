"""How the allocator spreads work over cores: threads for numba kernels that release the GIL.

Work is always cut into pieces that do not depend on the number of workers, and the results are
gathered in the pieces' order, so any number of workers gives the same bytes.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from .params import check_fields, param

__all__ = ["Workers", "available_cores", "map_threads", "resolve_workers"]


@dataclass(frozen=True)
class Workers:
    """How many threads an allocation may use; never part of what determines its result."""

    workers: int | None = param(None, "threads for the conflicts and the window polish "
                                "(default: every core); the result is the same for any number",
                                ge=1, le=1024)  # fmt: skip

    def __post_init__(self):
        check_fields(self)


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not Linux
        return max(os.cpu_count() or 1, 1)


def resolve_workers(workers: int | None) -> int:
    """``workers`` as a count: None or 0 means every available core."""
    return available_cores() if not workers else int(workers)


def map_threads(func: Callable, items: Iterable, workers: int) -> list:
    """``[func(x) for x in items]``, on ``workers`` threads when more than one."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [func(x) for x in items]
    with ThreadPoolExecutor(max_workers=min(workers, len(items))) as pool:
        return list(pool.map(func, items))
