"""What one request and one client may cost the server: a per-client rate limit, a per-request search
budget (cells settled and wall time) and the thread pool that runs searches under that budget.

- Rate: a token bucket per client (:class:`RateLimiter`), keyed by the client's valid token or else
  its address, refilled at ``rate`` requests per second up to a burst of ``2 x rate`` (at least 1);
  over it, 429 ``RateLimited`` with ``Retry-After`` (whole seconds). With ``--workers N`` each worker
  holds its own buckets at ``rate / N`` (connections are spread evenly), so a client gets about
  ``rate`` in all. ``/api/health`` and the page's static files are not counted.
- Cells: a request's searches may settle at most every walkable cell each, so a request is refused
  up front, 422 ``TooExpensive``, when ``walkable cells x searches`` (:func:`searches_of`) is over
  ``max_search_cells``; the message says what to narrow (fewer objectives, no ``max_detour``).
- Wall time: a search runs in :func:`run_bounded`'s thread pool; one still running after
  ``timeout_s`` is answered 422 ``TooExpensive`` (the search finishes in the background, and the pool
  is bounded, so abandoned searches cannot pile up without limit).
"""

from __future__ import annotations

import asyncio
import contextvars
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from ...errors import TooExpensive
from ...routing.workspace import search_threads

DEFAULT_RATE = 20.0  # requests per second per client (--rate-limit); 0 turns the limit off
DEFAULT_MAX_SEARCH_CELLS = 20_000_000  # walkable cells x searches, per request (--max-search-cells)
DEFAULT_TIMEOUT_S = 30.0  # wall time of one request's searches (--request-timeout)
DETOUR_SEARCHES = 23  # most searches of a max_detour route (shortest, own, 7 doublings, 14 bisections)


@dataclass(frozen=True)
class Limits:
    """The server's cost limits (0 or None: that limit is off)."""

    rate: float = 0.0
    max_search_cells: int | None = None
    timeout_s: float | None = None


class RateLimiter:
    """Token buckets per client key: ``take(key)`` is None when the request may go on, else the
    seconds until one request is allowed again."""

    def __init__(self, rate: float, burst: float | None = None, *, clock=time.monotonic):
        self.rate = float(rate)
        self.burst = float(burst) if burst is not None else max(1.0, 2.0 * self.rate)
        self._clock = clock
        self._buckets: dict[str, tuple[float, float]] = {}  # key -> (tokens, time)

    def take(self, key: str) -> float | None:
        now = self._clock()
        tokens, t = self._buckets.get(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - t) * self.rate)
        if tokens < 1.0:
            self._buckets[key] = (tokens, now)
            return (1.0 - tokens) / self.rate
        if len(self._buckets) > 50_000:  # forget clients whose bucket is full again
            self._buckets = {k: v for k, v in self._buckets.items()
                             if v[0] + (now - v[1]) * self.rate < self.burst}
        self._buckets[key] = (tokens - 1.0, now)
        return None


def retry_after(seconds: float) -> str:
    """The ``Retry-After`` value (whole seconds, at least 1) for a wait of ``seconds``."""
    return str(max(1, math.ceil(seconds)))


def searches_of(objectives, max_detour) -> int:
    """The most searches a route request runs: one per objective (``widest`` two: bottleneck, then
    shortest among those), ``DETOUR_SEARCHES`` for an objective under ``max_detour``."""
    n = 0
    for name in objectives:
        if max_detour is not None and name != "shortest":
            n += DETOUR_SEARCHES
        else:
            n += 2 if name == "widest" else 1
    return n


def check_budget(limits: Limits, twin, objectives, max_detour=None) -> None:
    """Refuse (TooExpensive) a request whose searches may settle more cells than the budget."""
    if not limits.max_search_cells:
        return
    searches = searches_of(objectives, max_detour)
    walkable = int(twin.walkable.sum())
    cost = walkable * searches
    if cost <= limits.max_search_cells:
        return
    hints = []
    if max_detour is not None:
        hints.append("drop max_detour (it runs up to %d searches per objective)" % DETOUR_SEARCHES)
    if len(objectives) > 1:
        hints.append("ask for fewer objectives ('objectives': [...]) or use POST /api/route")
    hints.append("or serve a smaller twin window")
    raise TooExpensive(
        f"this request may settle up to {cost:,} cells ({searches} searches over {walkable:,} walkable cells), "
        f"over this server's budget of {limits.max_search_cells:,} cells per request; narrow it: " + "; ".join(hints),
        cells=cost, budget_cells=limits.max_search_cells)


class SearchPool:
    """The threads that run searches for requests under the wall-time budget (:func:`run_bounded`)."""

    def __init__(self, threads: int | None = None):
        self.threads = threads or max(2, 2 * search_threads())
        self._pool: ThreadPoolExecutor | None = None

    def executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="ctmap-search")
        return self._pool


async def run_bounded(pool: SearchPool, limits: Limits, fn):
    """``fn()`` in the search pool (with the request's context, so it reads the request's twin
    snapshot); TooExpensive when it runs past ``limits.timeout_s``."""
    ctx = contextvars.copy_context()
    fut = asyncio.get_running_loop().run_in_executor(pool.executor(), ctx.run, fn)
    if not limits.timeout_s:
        return await fut
    try:
        return await asyncio.wait_for(fut, limits.timeout_s)
    except asyncio.TimeoutError:
        raise TooExpensive(
            f"the request did not finish within this server's budget of {limits.timeout_s:g} s of wall time; "
            "narrow it (fewer objectives, no max_detour, closer points) or retry when the server is less busy",
            budget_s=limits.timeout_s) from None
