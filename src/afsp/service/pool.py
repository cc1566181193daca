"""The service's compute pool: decisions, plans and refinements run here, never on the event loop.

A fixed number of worker threads (``--compute-workers``) and a wall-time budget per request
(``--compute-budget``). The event loop only awaits the result, so ``/v1/health`` and every other request keep
being answered while the workers are busy. A request whose answer is not ready within its budget gets
:class:`OverBudget` (503 ``over_budget``): a job still waiting for a worker is cancelled and never runs; one
already running cannot be interrupted (Python threads cannot be), so it keeps its worker until it ends — which
is why the pool has a fixed size and why :mod:`afsp.service.models` bounds every size a request may ask for.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


class OverBudget(Exception):
    """A request's work did not finish within the compute budget."""

    def __init__(self, budget_s: float) -> None:
        super().__init__(f"over_budget: the request's work did not finish within the compute budget of "
                         f"{budget_s:g} s; retry later or send a smaller scene")
        self.budget_s = budget_s


class ComputePool:
    """Worker threads with a per-request wall-time budget (module docstring)."""

    def __init__(self, workers: int, budget_s: float) -> None:
        self.workers, self.budget_s = workers, budget_s
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="afsp-compute")

    async def run(self, func: Callable[..., T], *args: Any) -> T:
        future = self._executor.submit(func, *args)
        try:
            # shield: a timeout must not cancel the asyncio wrapper before ``future.cancel`` below decides.
            return await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(future)), self.budget_s)
        except TimeoutError:
            future.cancel()
            raise OverBudget(self.budget_s) from None

    def close(self) -> None:
        # Running jobs are left to end on their own: waiting for them would let one slow request hold shutdown.
        self._executor.shutdown(wait=False, cancel_futures=True)
