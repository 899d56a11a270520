"""Re-planning after a live update: which active routes provably keep their optimum, and the rest
searched again, in parallel threads.

Owns :func:`replan` and its change analysis (what changed between two versions' maps, and when an
old route is still optimal without a search). The maps of the version before come from
:class:`ctmap.twin.live.LiveTwin` (``previous``); routing itself is :mod:`ctmap.routing`'s.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..errors import CTMapError, InvalidEvent
from .model import Twin


def _route_request(r) -> dict:
    """Normalise an active route: a Route, or {"start": [x, y], "end": [x, y], "objective", options...}."""
    if hasattr(r, "cells") and hasattr(r, "objective"):
        return {"start": tuple(r.path_m[0]), "end": tuple(r.path_m[-1]), "objective": r.objective,
                "options": {k: v for k, v in r.options.items() if k in ("threshold_dbm", "lam", "max_detour")},
                "old_cells": np.asarray(r.cells), "id": getattr(r, "id", None), "version": r.twin_version}
    if isinstance(r, dict) and "start" in r and "end" in r:
        opts = {k: r[k] for k in ("threshold_dbm", "lam", "max_detour", "snap") if k in r}
        opts.update(r.get("options", {}))
        old = r.get("cells") if r.get("cells") is not None else r.get("route")
        if hasattr(old, "cells"):
            old = old.cells
        return {"start": tuple(r["start"]), "end": tuple(r["end"]), "objective": r.get("objective", "inverse-signal"),
                "options": opts, "old_cells": None if old is None else np.asarray(old), "id": r.get("id"),
                "version": r.get("twin_version", getattr(r.get("route"), "twin_version", None))}
    raise InvalidEvent("an active route must be a Route or {start: [x, y], end: [x, y], objective, ...}")


#: Objectives whose optimum provably survives an update that only *weakens* cells off the route
#: (every cost minimiser with per-cell costs that cannot fall); ``paper`` is a tree-growing rule, not a
#: cost minimiser, so it is always re-planned.
SKIPPABLE = ("shortest", "inverse-signal", "widest", "coverage", "balanced")


class _Change:
    """What changed between the previous version and the current one (computed once per replan)."""

    def __init__(self, twin: Twin, prev: dict | None):
        self.prev_version = prev["version"] if prev else None
        if prev is None:
            return
        w0, w1 = prev["walkable"], twin.walkable
        s0, s1 = prev["rss_dbm"], twin.rss_dbm
        self.opened = bool((w1 & ~w0).any())  # cells that became walkable: new paths exist
        self.signal_changed = w1 & (s1 != s0)
        self.only_weaker = bool((s1[self.signal_changed] <= s0[self.signal_changed]).all())
        self.smax_same = bool(w1.any() and s1[w1].max() == s0[w0].max()) if w0.any() else False
        self.walkable = w1
        self.s0, self.s1 = s0, s1

    def none_rose_to(self, threshold_dbm: float) -> bool:
        """No walkable cell went from below ``threshold_dbm`` to at or above it."""
        return not bool((self.walkable & (self.s0 < threshold_dbm) & (self.s1 >= threshold_dbm)).any())


def _unaffected(ch: _Change, q: dict) -> str | None:
    """Why the old route is provably still optimal on the new version, or None (then re-plan).

    The old route was optimal on the previous version. If no cell became walkable and every old
    cell is still walkable, it stays optimal whenever no route's cost fell and its own cost is the
    same: every other route can only have become worse (also for the tie-breaks by length of
    ``widest`` and ``coverage``). Per objective that holds when

    - ``inverse-signal``, ``balanced``: signals only fell, none on the route, and the normalising
      strongest signal ``S_max`` is unchanged (their costs depend on ``S - S_max``);
    - ``widest`` (which uses ``S`` in dBm, no normalisation): signals only fell and the route's own
      weakest cell is as strong as before (no path's bottleneck rose, the route's did not fall);
    - ``coverage`` (which sees only which cells lie below the threshold ``T``): no cell rose from
      below ``T`` to ``T`` or above, and no cell of the route changed sides of ``T``.
    """
    old = q["old_cells"]
    if ch.prev_version is None or old is None or not len(old) or q.get("version") != ch.prev_version:
        return None
    if q["objective"] not in SKIPPABLE or q["options"].get("max_detour") is not None or ch.opened:
        return None
    if not ch.walkable[old[:, 1], old[:, 0]].all():
        return None
    if q["objective"] == "shortest":
        return "mask only shrank off the route; lengths do not depend on the signal"
    ox, oy = old[:, 0], old[:, 1]
    if q["objective"] == "widest":
        if ch.only_weaker and ch.s1[oy, ox].min() == ch.s0[oy, ox].min():
            return "signals only fell and the route's weakest cell did not: the old route is still optimal"
        return None
    if q["objective"] == "coverage":
        t = float(q["options"].get("threshold_dbm", -100.0))
        if ch.none_rose_to(t) and np.array_equal(ch.s1[oy, ox] < t, ch.s0[oy, ox] < t):
            return "no cell rose above the threshold and none of the route crossed it: the old route is still optimal"
        return None
    if not ch.only_weaker or not ch.smax_same or ch.signal_changed[oy, ox].any():
        return None
    return "signals only fell, none on the route, S_max unchanged: the old route is still optimal"


#: Rough search effort per objective, largest first: the parallel re-plan starts the longest searches
#: first so that the threads finish together (the order of the results never depends on it).
_EFFORT = {"widest": 0, "coverage": 1, "balanced": 2, "inverse-signal": 3, "paper": 4, "shortest": 5}
_POOL: dict = {}
_POOL_LOCK = threading.Lock()


def _executor(n: int) -> ThreadPoolExecutor:
    """The process's re-plan thread pool of ``n`` workers (made on first use, kept)."""
    with _POOL_LOCK:
        ex = _POOL.get(n)
        if ex is None:
            ex = _POOL[n] = ThreadPoolExecutor(n, thread_name_prefix="ctmap-replan")
        return ex


def replan(twin: Twin, routes: list, *, threads: int | None = None, previous: dict | None = None) -> dict:
    """Re-plan active routes on the twin's current version and report what changed.

    Per route: ``changed`` (cell sequence differs), ``blocked_cells`` (cells of the old route that are
    no longer walkable), length and signal deltas (new minus old, where the old route is scored on the
    *current* maps), the new route's dict, or an ``error`` (e.g. NoRoute) when none exists now.
    A route planned on the version just before the last update is kept without a search when the
    update provably cannot have changed its optimum (:func:`_unaffected`; ``kept`` gives the reason):
    ``previous`` holds that version's maps, ``{"version", "rss_dbm", "walkable"}``
    (:attr:`ctmap.twin.live.LiveTwin.previous`); without it every route is searched again.
    The routing grid is the twin's grid of the current version (built now, after an update, from the
    new maps; a twin changed by hand must be ``invalidate()``-d first, as always).

    Routes are searched in ``threads`` parallel threads (default
    :func:`ctmap.routing.workspace.search_threads`: ``CTMAP_THREADS``, else up to 2), each search in its
    own workspace of the shared grid with the GIL released; every route's search is the same
    deterministic search as in a serial re-plan, and the rows keep the order of ``routes``, so the
    report equals the serial one (``threads=1``) apart from the timings.
    """
    t0 = time.perf_counter()
    grid = twin.grid()
    ch = _Change(twin, previous)
    t_grid = time.perf_counter() - t0
    qs = [_route_request(r) for r in routes]
    whys = [_unaffected(ch, q) for q in qs]
    from ..routing.workspace import search_threads  # lazy: routing compiles numba kernels at import (see model.Twin.grid)
    n = search_threads() if threads is None else max(1, int(threads))
    todo = sum(w is None for w in whys)
    if n <= 1 or todo <= 1:
        rows = [_replan_row(twin, grid, k, q, why) for k, (q, why) in enumerate(zip(qs, whys))]
    else:
        order = sorted(range(len(qs)), key=lambda k: (whys[k] is not None, _EFFORT.get(qs[k]["objective"], 9), k))
        ex = _executor(n)
        futs = {k: ex.submit(_replan_row, twin, grid, k, qs[k], whys[k]) for k in order}
        rows = [futs[k].result() for k in range(len(qs))]  # the first failure in route order is raised
    return {"twin_version": twin.version, "routes": rows, "changed": sum(bool(r.get("changed")) for r in rows),
            "timings_s": {"grid_s": t_grid, "total_s": time.perf_counter() - t0}}


def _replan_row(twin: Twin, grid, k: int, q: dict, why: str | None) -> dict:
    """One route's row of :func:`replan` (kept when ``why`` says so, else searched again)."""
    if why is not None:
        return {"index": k, "id": q["id"], "objective": q["objective"], "start": list(q["start"]),
                "end": list(q["end"]), "changed": False, "blocked_cells": 0, "kept": why,
                "route": _kept_route(grid, q, twin.version).to_dict()}
    row: dict = {"index": k, "id": q["id"], "objective": q["objective"], "start": list(q["start"]),
                 "end": list(q["end"])}
    old = q["old_cells"]
    if old is not None and len(old):
        row["blocked_cells"] = int((~twin.walkable[old[:, 1], old[:, 0]]).sum())
        from ..routing import route_stats  # lazy: routing compiles numba kernels at import (see model.Twin.grid)
        old_now = route_stats(grid, old)
    else:
        old_now = None
    try:
        new = grid.route(q["start"], q["end"], objective=q["objective"], **q["options"])
        new.twin_version = twin.version
    except CTMapError as e:
        row.update({"changed": True, "error": e.to_dict()})
        return row
    row["route"] = new.to_dict()
    if old is not None:
        row["changed"] = not (len(old) == len(new.cells) and np.array_equal(old, new.cells))
    if old_now is not None:
        ns = new.stats
        row["delta"] = {"length_m": ns["length_m"] - old_now["length_m"],
                        "mean_rss_db": _d(ns["mean_rss_dbm"], old_now["mean_rss_dbm"]),
                        "min_rss_db": _d(ns["min_rss_dbm"], old_now["min_rss_dbm"])}
        row["old_route_now"] = {k: old_now[k] for k in ("length_m", "mean_rss_dbm", "min_rss_dbm", "outage_m")}
    return row


def _kept_route(grid, q: dict, version: int):
    """The old route re-stamped on the current grid (same cells, cost and statistics recomputed)."""
    cells = np.asarray(q["old_cells"])
    opts = {k: v for k, v in q["options"].items() if k in ("threshold_dbm", "lam")}
    from ..routing import Route  # lazy: routing compiles numba kernels at import (see model.Twin.grid)
    r = Route(grid, q["objective"], cells, grid.path_cost(cells, q["objective"], **opts), options=opts)
    r.twin_version = version
    return r


def _d(a, b):
    return None if a is None or b is None else float(a) - float(b)
