"""The window polish of an allocation on a Dask cluster (``echidna-sim allocate --scheduler``).

``allocator.polish`` groups its windows into batches that cannot see each other; this runner
sends each batch's windows to the scheduler as tasks of ``allocator.polish.solve_window`` and
gathers their results in the batches' order, so the allocation is the same bytes as with local
threads. The problem (candidates, conflicts, observations wanted) is scattered to the workers once;
each batch's state (the current choice and its counts) once per batch.
"""

from __future__ import annotations

__all__ = ["WindowRunner"]


class WindowRunner:
    """A callable for ``allocator.polish(runner=...)`` on the scheduler at ``address``."""

    def __init__(self, address: str):
        from dask.distributed import Client

        from allocator import InputError

        try:
            self.client = Client(address, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot connect to the Dask scheduler at {address} ({exc})") from None
        self._problem = None  # (the problem object, its future)

    def __call__(self, problem, state, fibres, settings):
        from allocator.polish import solve_window

        if self._problem is None or self._problem[0] is not problem:
            # a list of one, so that the tuple travels as one object (scatter splits sequences)
            self._problem = (problem, self.client.scatter([problem], broadcast=True, hash=False)[0])
        state_f = self.client.scatter([state], broadcast=True, hash=False)[0]
        futures = [
            self.client.submit(solve_window, self._problem[1], state_f, f, settings, pure=False)
            for f in fibres
        ]
        return self.client.gather(futures)

    def close(self) -> None:
        self.client.close()
