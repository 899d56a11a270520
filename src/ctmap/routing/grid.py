"""The routing :class:`Grid`: walkable mask + signal layers, and exact route search over them.

A ``Grid`` holds the arrays (``[iy, ix]``, row 0 southmost) and answers route queries with compiled
kernels (:mod:`ctmap.routing.kernels`) that walk the implicit 8-connected grid; no graph is built per
query and the search workspace is reused. Per-grid preprocessing (:meth:`Grid.prepare`) computes
landmark distances (ALT lower bounds) for the signal costs, where a geometric A* bound is useless.

Exactness: every objective returns an optimum of the cost defined in
:mod:`ctmap.routing.objectives` (Dijkstra, or A* with a consistent lower bound; ``widest`` in two
phases: the best bottleneck first, then the shortest route among cells at least that strong).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections import defaultdict
from typing import NamedTuple

import numpy as np

from ..errors import InsideBuilding, InvalidQuery, NoRoute, OutOfBounds
from . import kernels as K
from .geometry import SQRT2, cell_of_point, nearest_walkable
from .objectives import (
    OBJECTIVES,
    balanced_factors,
    check_objective,
    check_options,
    INVERSE_EPS,
    inverse_signal_costs,
    path_cost,
    weakness,
)
from .route import Route

#: Lambdas swept by :meth:`Grid.pareto` (0 is the shortest route).
PARETO_LAMBDAS = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0)
#: Largest lambda tried by the ``max_detour`` search.
MAX_LAMBDA = 4096.0
_EMPTY_LM = np.zeros((1, 0), np.uint32)
_EMPTY1D = np.zeros(1, np.float64)
_NO_TARGETS = np.zeros(0, np.int64)
_DUMMY_I32 = np.zeros(1, np.int32)
#: Most shortest routes a grid remembers (see :meth:`Grid._search`); the cache is cleared when full.
SHORTEST_CACHE_SIZE = 4096


def search_threads() -> int:
    """How many searches may run at once on one grid (and threads :func:`ctmap.twin.updates.replan`
    uses): ``CTMAP_THREADS`` when set (1 = everything serial), else ``min(2, cpu count)``."""
    env = os.environ.get("CTMAP_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise InvalidQuery(f"CTMAP_THREADS must be a whole number >= 1, got {env!r}") from None
    return max(1, min(2, os.cpu_count() or 1))


class _Landmarks(NamedTuple):
    """One prepared ALT landmark set (see :meth:`Grid.prepare` and :func:`kernels._heuristic`).

    ``lm``/``delta``: quantised distances from the landmarks; ``sym``: how the backward term is
    formed; ``lm_to``/``delta_to``: distances to the landmarks (``sym == 0``); ``lam0``: the weight of
    ``balanced`` they were computed at. ``walk`` (padded mask) and ``base`` (padded per-cell cost field:
    entering costs ``A`` for inverse-signal, factors ``1 + lam0 g`` for balanced, None for shortest)
    record the graph the tables were computed on, so that a later grid can prove how far they still
    bound its own costs (:meth:`Grid.inherit_bounds`).
    """

    lm: np.ndarray
    delta: np.ndarray
    sym: int
    lm_to: np.ndarray
    delta_to: np.ndarray
    lam0: float
    walk: np.ndarray | None
    base: np.ndarray | None


_NO_ALT = _Landmarks(_EMPTY_LM, _EMPTY1D, 0, _EMPTY_LM, _EMPTY1D, 0.0, None, None)


def _shrink(ratio: float) -> float:
    """A landmark scale from a cost ratio: 1 when costs did not fall, else the ratio less a relative
    1e-12 (so that rounding in the ratio itself can never make the scaled bound exceed a true cost)."""
    return 1.0 if ratio >= 1.0 else ratio * (1.0 - 1e-12)


class _Workspace:
    """Reusable search state for one grid (see :mod:`ctmap.routing.kernels`)."""

    def __init__(self, n: int):
        self.n = n
        self.dist = np.empty(n, np.float64)
        self.pred = np.zeros(n, np.int8)
        self.stamp = np.zeros(n, np.int32)
        self._tmark = None  # multi-target marks, allocated on first batch query
        self.gen = 0
        cap = int(min(n + 8, 1 << 16))
        self.hk = np.empty(cap, np.float64)
        self._hk2 = None  # second key of lexicographic heaps, allocated on first use
        self.hi = np.empty(cap, np.int64)
        self.counts = None  # coverage: four int32 arrays, allocated on first use
        self._stack = None  # widest flood: one int32 per cell, allocated on first use

    def next_gen(self) -> int:
        """Start a new query: a fresh stamp value (arrays are cleared only on int32 wrap-around)."""
        self.gen += 2
        if self.gen >= 2**31 - 4:
            self.stamp[:] = 0
            if self._tmark is not None:
                self._tmark[:] = 0
            self.gen = 2
        return self.gen

    def tmark(self, targets: np.ndarray) -> np.ndarray:
        """Target marks: a dummy for one target, a full int32 array (kept) for several."""
        if targets.shape[0] == 1:
            return _DUMMY_I32
        return self.stamp2()

    def stamp2(self) -> np.ndarray:
        """A second full int32 stamp array (multi-target marks, the second tree of a bidirectional
        search), allocated on first use; stamped with the same generations as ``stamp``."""
        if self._tmark is None:
            self._tmark = np.zeros(self.n, np.int32)
        return self._tmark

    def grow(self) -> None:
        """Double the heap capacity (called when a kernel reports HEAP_FULL)."""
        cap = 2 * self.hk.shape[0]
        self.hk = np.empty(cap, np.float64)
        self.hi = np.empty(cap, np.int64)
        if self._hk2 is not None:
            self._hk2 = np.empty(cap, np.float64)

    @property
    def hk2(self) -> np.ndarray:
        if self._hk2 is None or self._hk2.shape[0] != self.hk.shape[0]:
            self._hk2 = np.empty(self.hk.shape[0], np.float64)
        return self._hk2

    def stack(self) -> np.ndarray:
        """An int32 stack of one entry per cell (the widest flood), allocated on first use."""
        if self._stack is None:
            self._stack = np.empty(self.n, np.int32)
        return self._stack

    def coverage_counts(self):
        if self.counts is None:
            self.counts = tuple(np.zeros(self.n, np.int32) for _ in range(4))
        return self.counts


class Grid:
    """A routing grid: walkable mask, optional signal layers, cell size in metres.

    Parameters: ``walkable`` bool ``[ny, nx]``; ``rss_dbm`` best-server signal in dBm ``[ny, nx]``
    (needed by every objective except ``shortest``); ``cell_size`` metres; ``serving`` serving-BS index
    per cell (-1 none), ``sinr_db``, and ``floor_dbm`` (the twin's "no coverage" value, the ``S_floor``
    of ``balanced``). ``version`` is the twin version routes are stamped with.
    """

    def __init__(self, walkable, rss_dbm=None, cell_size: float = 1.0, *, serving=None, sinr_db=None,
                 floor_dbm: float | None = None, version: int | None = None):
        walk = np.asarray(walkable)
        if walk.ndim != 2 or walk.shape[0] < 1 or walk.shape[1] < 1:
            raise InvalidQuery(f"walkable must be a 2-D [ny, nx] array, got shape {walk.shape}")
        self.walkable = walk.astype(bool)
        self.ny, self.nx = self.walkable.shape
        if not (isinstance(cell_size, (int, float, np.integer, np.floating)) and math.isfinite(cell_size)
                and cell_size > 0):
            raise InvalidQuery(f"cell_size must be a positive number of metres, got {cell_size!r}")
        self.cell_size = float(cell_size)
        self.rss_dbm = self._layer(rss_dbm, "rss_dbm", np.float32)
        if self.rss_dbm is not None and not np.all(np.isfinite(self.rss_dbm)):
            raise InvalidQuery("rss_dbm must be finite everywhere (give no-coverage cells a floor value)")
        self.serving = self._layer(serving, "serving", np.int16)
        self.sinr_db = self._layer(sinr_db, "sinr_db", np.float32)
        self.floor_dbm = None if floor_dbm is None else float(floor_dbm)
        self.version = version
        self.W = self.nx + 2
        self._walk = self._pad(self.walkable, np.uint8, 0)
        self._lock = threading.RLock()  # landmark tables (prepare / inherit)
        # Search workspaces: each search borrows one (:meth:`_borrow`), so searches on one grid may run
        # in parallel threads; idle ones wait in the pool, at most ``search_threads()`` exist at once.
        self._pool: list[_Workspace] = []
        self._pool_lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(search_threads())
        self._tls = threading.local()
        self._key_locks: dict = {}
        self._cache: dict = {}
        self._alt: dict[str, _Landmarks] = {}  # a table whose ``walk`` is not ours came from an earlier grid
        self._short_routes: dict = {}  # (s, d) -> (cells, info, tables) of the shortest search (see _shortest)

    # ------------------------------------------------------------------ construction
    def _layer(self, arr, name, dtype):
        if arr is None:
            return None
        a = np.asarray(arr)
        if a.shape != self.walkable.shape:
            raise InvalidQuery(f"{name} has shape {a.shape}, expected {self.walkable.shape} like walkable")
        return a.astype(dtype, copy=False)

    def _pad(self, arr: np.ndarray, dtype, fill) -> np.ndarray:
        """Flat copy of ``arr`` with a one-cell border of ``fill`` (the kernels' layout)."""
        out = np.full((self.ny + 2, self.nx + 2), fill, dtype=dtype)
        out[1:-1, 1:-1] = arr
        return out.ravel()

    def _unpad(self, flat: np.ndarray) -> np.ndarray:
        """``[ny, nx]`` view of a padded flat layer."""
        return flat.reshape(self.ny + 2, self.nx + 2)[1:-1, 1:-1]

    @classmethod
    def from_twin(cls, twin) -> "Grid":
        """Grid over a :class:`ctmap.twin.model.Twin`: its mask, best-server RSS, serving BS, SINR."""
        return cls(twin.walkable, twin.rss_dbm, twin.cell_size, serving=twin.serving_bs, sinr_db=twin.sinr_db,
                   floor_dbm=twin.rss_floor_dbm, version=twin.version)

    @classmethod
    def from_movingai(cls, path) -> "Grid":
        """Grid over a Moving AI ``.map`` file (no signal); see :func:`ctmap.routing.movingai.read_map`."""
        from .movingai import read_map

        return cls(read_map(path), None, 1.0)

    @property
    def shape(self) -> tuple[int, int]:
        return self.ny, self.nx

    def __repr__(self) -> str:
        sig = "with signal" if self.rss_dbm is not None else "no signal"
        return f"Grid({self.nx}x{self.ny} cells at {self.cell_size} m, {sig}, {self.walkable.mean():.0%} walkable)"

    # ------------------------------------------------------------------ cost layers
    def require_signal(self, objective: str) -> np.ndarray:
        """The signal layer, or InvalidQuery when ``objective`` needs one and the grid has none."""
        if self.rss_dbm is None:
            raise InvalidQuery(f"objective '{objective}' needs a signal layer; this grid has none (use shortest)")
        return self.rss_dbm

    def _key_lock(self, key) -> threading.RLock:
        """The lock under which the cache entry ``key`` is made (one per key, so that two threads
        never build the same layer twice, and building one layer does not hold up another)."""
        lk = self._key_locks.get(key)
        if lk is None:
            with self._pool_lock:
                lk = self._key_locks.setdefault(key, threading.RLock())
        return lk

    def _cached(self, key, make):
        """``self._cache[key]``, made by ``make()`` on first use (thread-safe, made once)."""
        try:
            return self._cache[key]
        except KeyError:
            pass
        with self._key_lock(key):
            if key not in self._cache:
                self._cache[key] = make()
            return self._cache[key]

    def _cached_one(self, family: str, key, make):
        """Like :meth:`_cached` for a family of entries of which only the latest is kept (one lambda
        of ``balanced``, one threshold of ``coverage``)."""
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        with self._key_lock(family):
            hit = self._cache.get(key)
            if hit is None:
                hit = make()
                for k in [k for k in list(self._cache) if isinstance(k, tuple) and k[0] == family]:
                    self._cache.pop(k, None)
                self._cache[key] = hit
        return hit

    def _A(self) -> np.ndarray:
        """Padded inverse-signal entering costs (computed in place, no full-size temporaries)."""
        def make():
            flat = np.full((self.ny + 2) * (self.nx + 2), 1.0 / INVERSE_EPS, np.float64)
            inverse_signal_costs(self.require_signal("inverse-signal"), self.walkable, out=self._unpad(flat))
            return flat

        return self._cached("A", make)

    def _g(self) -> np.ndarray:
        """Padded signal weakness ``g`` of ``balanced``."""
        def make():
            flat = np.full((self.ny + 2) * (self.nx + 2), 1.0, np.float64)
            weakness(self.require_signal("balanced"), self.walkable, self.floor_dbm, out=self._unpad(flat))
            return flat

        return self._cached("g", make)

    def _S(self) -> np.ndarray:
        """Padded signal in dBm (float64) for the paper / widest kernels."""
        return self._cached("S", lambda: self._pad(self.require_signal("paper"), np.float64, -np.inf))

    def _B(self, lam: float) -> np.ndarray:
        return self._cached_one("B", ("B", float(lam)),
                                lambda: balanced_factors(self._g(), lam, out=np.empty_like(self._g())))

    def _below(self, threshold_dbm: float) -> np.ndarray:
        def make():
            s = self.require_signal("coverage").astype(np.float64)
            return self._pad(s < threshold_dbm, np.uint8, 0)

        return self._cached_one("below", ("below", float(threshold_dbm)), make)

    def layer_inverse(self) -> np.ndarray:
        """``[ny, nx]`` inverse-signal entering cost ``1 / (S_hat + 1e-3)``."""
        return self._unpad(self._A())

    def layer_weakness(self) -> np.ndarray:
        """``[ny, nx]`` weakness ``g`` in [0, 1] of the ``balanced`` objective."""
        return self._unpad(self._g())

    @property
    def main_component(self) -> np.ndarray:
        """Bool ``[ny, nx]``: the largest set of mutually reachable walkable cells (cached)."""
        from ..raster import largest_component

        return self._cached("main_component", lambda: largest_component(self.walkable))

    def _labels(self) -> np.ndarray:
        """4-connected component labels of walkable cells (the move rule's connectivity: a diagonal
        move is only allowed when both side cells are walkable, so it never joins components)."""
        def make():
            from scipy import ndimage

            lab, _ = ndimage.label(self.walkable)
            return lab.astype(np.int32)

        return self._cached("labels", make)

    # ------------------------------------------------------------------ kernel runners
    def _flat(self, cell) -> int:
        return (int(cell[1]) + 1) * self.W + int(cell[0]) + 1

    def _cells(self, flat: np.ndarray) -> np.ndarray:
        return np.stack([flat % self.W - 1, flat // self.W - 1], axis=1).astype(np.int64)

    def _workspace(self) -> _Workspace:
        """The workspace this thread borrowed (every search runs inside :meth:`_borrow`)."""
        ws = getattr(self._tls, "ws", None)
        if ws is None:
            raise RuntimeError("Grid search outside Grid._borrow()")  # a bug in this module
        return ws

    @contextlib.contextmanager
    def _borrow(self):
        """Lend this thread a search workspace for the block (nested blocks share it).

        Idle workspaces wait in ``_pool``; when none is idle a new one is made, up to
        :func:`search_threads` in use at once (further threads wait). A search touches no shared
        state but the read-only layers and its own workspace, and its result does not depend on which
        workspace it ran in (stamps only compare with the query's own generation), so searches in
        parallel threads give exactly the results of the same searches one after another."""
        tls = self._tls
        if getattr(tls, "ws", None) is not None:
            yield tls.ws
            return
        self._slots.acquire()
        try:
            with self._pool_lock:
                ws = self._pool.pop() if self._pool else None
            if ws is None:
                ws = _Workspace(self._walk.shape[0])
            tls.ws = ws
            try:
                yield ws
            finally:
                tls.ws = None
                with self._pool_lock:
                    self._pool.append(ws)
        finally:
            self._slots.release()

    def _scalar(self, mode: int, src: int, targets: np.ndarray, *, A=None, B=None, smin: float = -np.inf,
                heuristic: bool = False, cs: float = 0.0, cd: float = 0.0, alt=None, scale: float = 1.0,
                reverse: bool = False):
        """Run :func:`kernels.dijkstra`; returns ``(workspace, settled)`` with the search state.

        ``alt`` is a prepared :class:`_Landmarks` set whose terms are multiplied by ``scale``."""
        ws = self._workspace()
        alt = _NO_ALT if alt is None else alt
        lm, delta, sym, lm_to, delta_to = alt.lm, alt.delta, alt.sym, alt.lm_to, alt.delta_to
        Ah = alt.base if sym == 2 else _EMPTY1D
        while True:
            gen = ws.next_gen()
            status, settled = K.dijkstra(
                self._walk, _EMPTY1D if smin == -np.inf else self._S(), smin, self.W, mode,
                _EMPTY1D if A is None else A, _EMPTY1D if B is None else B, self.cell_size,
                src, targets, reverse, 1 if heuristic else 0, cs, cd,
                lm.shape[1] if heuristic else 0, lm, delta, sym, Ah, lm_to, delta_to, scale,
                ws.dist, ws.pred, ws.stamp, ws.tmark(targets), gen, ws.hk, ws.hi)
            if status == K.DONE:
                return ws, int(settled)
            ws.grow()

    def _paper(self, src: int, targets: np.ndarray):
        ws = self._workspace()
        while True:
            gen = ws.next_gen()
            status, popped = K.paper_search(self._walk, self.W, self._S(), src, targets, ws.pred, ws.stamp,
                                            ws.tmark(targets), gen, ws.hk, ws.hk2, ws.hi)
            if status == K.DONE:
                return ws, int(popped)
            ws.grow()

    def _coverage(self, below: np.ndarray, src: int, targets: np.ndarray, use_h: bool):
        ws = self._workspace()
        na, nb, la, lb = ws.coverage_counts()
        while True:
            gen = ws.next_gen()
            status, settled = K.coverage_search(self._walk, self.W, below, src, targets, use_h, na, nb, la, lb,
                                                ws.pred, ws.stamp, ws.tmark(targets), gen, ws.hk, ws.hk2, ws.hi)
            if status == K.DONE:
                return ws, int(settled)
            ws.grow()

    def _reached(self, ws: _Workspace, dst: int, closed: bool = True) -> bool:
        return int(ws.stamp[dst]) == ws.gen + (1 if closed else 0)

    # ------------------------------------------------------------------ per-objective searches
    def _signal_bounds(self, objective: str, lam: float):
        """``(mode, A, B, cs, cd, alt, scale)`` of a scalar objective: costs and A* lower bounds.

        Landmark terms are scaled so that they bound this grid's costs (:meth:`_balanced_scale`)."""
        c = self.cell_size
        if objective == "shortest" or (objective == "balanced" and lam == 0):
            return 0, None, None, c, c * SQRT2, self._alt.get("shortest"), 1.0
        if objective == "inverse-signal":
            A = self._A()
            amin = self._cached("Amin", lambda: float(K.masked_min(A, self._walk, 1.0 / 1e-3)))
            alt = self._alt.get("inverse-signal")
            return 1, A, None, amin, amin, alt, self._inverse_scale(alt)
        B = self._B(lam)
        bmin = 1.0 + lam * self._cached("gmin", lambda: float(K.masked_min(self._g(), self._walk, 0.0)))
        alt = self._alt.get("balanced")
        return 2, None, B, c * bmin, c * SQRT2 * bmin, alt, self._balanced_scale(lam, alt)

    def _own(self, alt: _Landmarks) -> bool:
        """Whether landmark tables were computed on this grid (else inherited from an earlier one)."""
        return alt.walk is self._walk

    def _scale_cached(self, key, alt: _Landmarks, make) -> float:
        """A landmark scale cached per ``key`` *and* table (a table replaced by :meth:`prepare` gets its
        own), computed on first use: a live update pays for it only when such a route is searched."""
        hit = self._cache.get(key)
        if hit is not None and hit[0] is alt:
            return hit[1]
        with self._key_lock(key):
            hit = self._cache.get(key)
            if hit is None or hit[0] is not alt:
                hit = (alt, make())
                self._cache[key] = hit
        return hit[1]

    def _inverse_scale(self, alt: _Landmarks | None) -> float:
        """Factor on the ``inverse-signal`` landmark terms (see :meth:`inherit_bounds`): 1 for tables
        of this grid, else ``alpha = min(A / A0)`` over walkable cells, shrunk by a relative 1e-12."""
        if alt is None or self._own(alt):
            return 1.0
        return self._scale_cached("inverse_scale", alt,
                                  lambda: _shrink(float(K.min_ratio(self._A(), alt.base, self._walk))))

    def _balanced_scale(self, lam: float, alt: _Landmarks | None = None) -> float:
        """Factor on the ``balanced`` landmark terms at weight ``lam``.

        The tables bound path costs under per-metre factors ``base = 1 + lam0 g0``. Every move of this
        grid costs ``L B[j]`` with ``B = 1 + lam g``; with ``beta = min_j B[j] / base[j]`` over walkable
        cells each move, hence each path, costs at least ``beta`` times its cost under ``base``, so
        ``beta`` times the old bounds (both ALT terms) is admissible and consistent here. Tables of this
        grid (``g0 = g``) need no pass over the cells: ``beta >= min(1, (1 + lam) / (1 + lam0))``
        since ``g`` lies in [0, 1]. Tables inherited from an earlier grid (another signal map) take the
        exact per-cell minimum, cached per ``lam``."""
        alt = self._alt.get("balanced") if alt is None else alt
        if alt is None:
            return 1.0
        if self._own(alt):
            return min(1.0, (1.0 + lam) / (1.0 + alt.lam0))
        return self._scale_cached(("balanced_scale", float(lam)), alt,
                                  lambda: _shrink(float(K.min_ratio(self._B(lam), alt.base, self._walk))))

    def _check_reachable(self, s, d) -> None:
        if self.nx * self.ny <= 8_000_000:
            lab = self._labels()
            if lab[s[1], s[0]] != lab[d[1], d[0]]:
                raise NoRoute(f"no walkable route joins {tuple(map(int, s))} and {tuple(map(int, d))}: "
                              "they lie in separate walkable areas", start=list(map(int, s)), end=list(map(int, d)))

    def _no_route(self, s, d):
        return NoRoute(f"no walkable route joins {tuple(map(int, s))} and {tuple(map(int, d))}",
                       start=list(map(int, s)), end=list(map(int, d)))

    def _search(self, s, d, objective: str, threshold_dbm: float, lam: float) -> tuple[np.ndarray, dict]:
        """Optimal cells ``s -> d`` for one objective (both cells walkable). Returns (cells, info)."""
        src, dst = self._flat(s), self._flat(d)
        tg = np.array([dst], np.int64)
        if src == dst:
            return np.array([s], np.int64), {"settled": 0}
        self._check_reachable(s, d)
        if objective == "shortest":
            return self._shortest(s, d, src, tg)
        if objective == "paper":
            ws, n = self._paper(src, tg)
            if not self._reached(ws, dst, closed=False):
                raise self._no_route(s, d)
            return self._cells(K.backtrack(ws.pred, self.W, src, dst)), {"settled": n}
        if objective == "widest":
            return self._widest(s, d, src, dst)
        if objective == "coverage":
            ws, n = self._coverage(self._below(threshold_dbm), src, tg, True)
        else:
            mode, A, B, cs, cd, alt, scale = self._signal_bounds(objective, lam)
            ws, n = self._scalar(mode, src, tg, A=A, B=B, heuristic=True, cs=cs, cd=cd, alt=alt, scale=scale)
        if not self._reached(ws, dst):
            raise self._no_route(s, d)
        return self._cells(K.backtrack(ws.pred, self.W, src, dst)), {"settled": n}

    def _shortest(self, s, d, src: int, tg: np.ndarray) -> tuple[np.ndarray, dict]:
        """The shortest route ``s -> d``, remembered per end-cell pair: the statistics of every route
        compare it with this one, and re-planning asks for the same pairs again. The search is
        deterministic, so a remembered answer is the one a new search would give; each entry names
        the ``shortest`` tables it was found with and counts only while those are this grid's tables
        (new tables may break ties between equal routes differently; :meth:`prepare` also resets it)."""
        mode, A, B, cs, cd, alt, scale = self._signal_bounds("shortest", 0.0)
        hit = self._short_routes.get((s, d))
        if hit is None or hit[2] is not alt:  # remembered under other tables: search again
            ws, n = self._scalar(mode, src, tg, A=A, B=B, heuristic=True, cs=cs, cd=cd, alt=alt, scale=scale)
            if not self._reached(ws, int(tg[0])):
                raise self._no_route(s, d)
            hit = (self._cells(K.backtrack(ws.pred, self.W, src, int(tg[0]))), {"settled": n}, alt)
            if len(self._short_routes) >= SHORTEST_CACHE_SIZE:
                self._short_routes.clear()
            self._short_routes[(s, d)] = hit
        return hit[0].copy(), dict(hit[1])

    def _widest(self, s, d, src: int, dst: int):
        """Two-phase exact ``widest``: best bottleneck b*, then the shortest route over cells with
        ``S >= b*``. b* comes from the bottleneck tree when prepared (:func:`kernels.bottleneck`),
        else from a priority flood stopped when ``d`` is discovered (:func:`kernels.bottleneck_flood`).
        That search starts from the bounds ``lo <= b* <= hi`` given by the (remembered) shortest
        route, a feasible path (``lo``: its weakest cell), and by the end cells (``hi = min(S[s],
        S[d])``, on every path): it never enters cells weaker than ``lo``, and is not needed at all
        when ``lo == hi``."""
        tree = self._cache.get("bottleneck_tree")
        n1 = 0
        if tree is not None:
            b = float(K.bottleneck(*tree, self._S(), src, dst))
        else:
            short, _ = self._shortest(s, d, src, np.array([dst], np.int64))
            lo = float(self.rss_dbm[short[:, 1], short[:, 0]].min())
            hi = float(min(self.rss_dbm[s[1], s[0]], self.rss_dbm[d[1], d[0]]))
            b = lo
            if lo < hi:
                b, n1 = self._bottleneck_search(src, dst, lo)
        if b == -np.inf:
            raise self._no_route(s, d)
        return self._shortest_above(s, d, b, {"settled": n1, "bottleneck_dbm": b})

    def _bottleneck_search(self, src: int, dst: int, smin: float = -np.inf) -> tuple[float, int]:
        """``(b*, expanded)`` of :func:`kernels.bottleneck_flood` on this thread's workspace."""
        ws = self._workspace()
        while True:
            gen = ws.next_gen()
            status, b, popped = K.bottleneck_flood(self._walk, self.W, self._S(), smin, src, dst, ws.stamp, gen,
                                                   ws.hk, ws.hi, ws.stack())
            if status == K.DONE:
                return float(b), int(popped)
            ws.grow()

    def _shortest_above(self, s, d, bottleneck: float, info: dict):
        src, dst = self._flat(s), self._flat(d)
        c = self.cell_size
        ws, n2 = self._scalar(0, src, np.array([dst], np.int64), smin=bottleneck, heuristic=True, cs=c, cd=c * SQRT2,
                              alt=self._alt.get("shortest"))
        if not self._reached(ws, dst):  # cannot happen: the Prim path itself is feasible
            raise self._no_route(s, d)
        info = dict(info, settled=info["settled"] + n2)
        return self._cells(K.backtrack(ws.pred, self.W, src, dst)), info

    # ------------------------------------------------------------------ points
    def _resolve(self, point, what: str, snap: bool, snap_radius: float):
        """Cell of a query point (metres); raise OutOfBounds / InsideBuilding, or snap within the cap.

        Returns ``((ix, iy), moved_m)`` where ``moved_m`` is the distance from the point to the centre
        of the snapped cell (0 when the point's own cell is walkable).
        """
        try:
            x, y = (float(v) for v in point)
        except (TypeError, ValueError):
            raise InvalidQuery(f"{what} must be an (x, y) pair of metres, got {point!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InvalidQuery(f"{what} ({x}, {y}) must be finite metres")
        ix, iy = cell_of_point(x, y, self.cell_size)
        inside = 0 <= ix < self.nx and 0 <= iy < self.ny
        if inside and self.walkable[iy, ix]:
            return (ix, iy), 0.0
        cell, dist = nearest_walkable(self.walkable, x, y, self.cell_size)
        if cell is None:
            raise NoRoute("the map has no walkable cell")
        if snap and dist <= snap_radius:
            return cell, dist
        cx, cy = (cell[0] + 0.5) * self.cell_size, (cell[1] + 0.5) * self.cell_size
        where = (f"is outside the map (0..{self.nx * self.cell_size:g} x 0..{self.ny * self.cell_size:g} m)"
                 if not inside else "is inside a building")
        hint = (f", beyond the snap radius of {snap_radius:g} m" if snap
                else "; pass --snap (snap=True) to use it")
        err = OutOfBounds if not inside else InsideBuilding
        raise err(f"{what} ({x:.1f}, {y:.1f}) {where}; nearest walkable cell is ({cell[0]}, {cell[1]}) "
                  f"centred at ({cx:.1f}, {cy:.1f}) m, {dist:.1f} m away{hint}",
                  point_m=[x, y], nearest_cell=list(cell), nearest_m=[cx, cy], distance_m=dist)

    def _check_cell(self, cell, what: str):
        ix, iy = int(cell[0]), int(cell[1])
        if not (0 <= ix < self.nx and 0 <= iy < self.ny):
            raise OutOfBounds(f"{what} cell ({ix}, {iy}) is outside the {self.nx} x {self.ny} grid")
        if not self.walkable[iy, ix]:
            c, dist = nearest_walkable(self.walkable, (ix + 0.5) * self.cell_size, (iy + 0.5) * self.cell_size,
                                       self.cell_size)
            raise InsideBuilding(f"{what} cell ({ix}, {iy}) is not walkable; nearest walkable cell is "
                                 f"{tuple(c)}, {dist:.1f} m away", nearest_cell=list(c), distance_m=dist)
        return ix, iy

    # ------------------------------------------------------------------ public API
    def route(self, start, end, objective: str = "inverse-signal", *, snap: bool = False,
              snap_radius: float = 25.0, threshold_dbm: float = -100.0, lam: float = 1.0,
              max_detour: float | None = None) -> Route:
        """Optimal route from ``start`` to ``end`` ((x, y) metres, local frame) under ``objective``.

        ``snap`` moves a point that is outside the map or inside a building to the nearest walkable
        cell when that is within ``snap_radius`` metres (``Route.snap`` says how far each moved);
        otherwise OutOfBounds / InsideBuilding names that cell. ``threshold_dbm`` is the outage
        threshold of ``coverage`` (and of the statistics), ``lam`` the weight of ``balanced``.
        ``max_detour = x`` keeps the route within ``(1 + x)`` times the shortest length: the
        objective's own route when it fits, else the ``balanced`` route with the largest lambda that
        fits (bisection; length grows monotonically with lambda). NoRoute when unreachable.
        """
        check_objective(objective)
        check_options(lam, threshold_dbm, snap_radius, max_detour)
        if objective != "shortest":
            self.require_signal(objective)
        s, ds = self._resolve(start, "start", snap, snap_radius)
        d, dd = self._resolve(end, "end", snap, snap_radius)
        r = self.route_cells(s, d, objective, threshold_dbm=threshold_dbm, lam=lam, max_detour=max_detour)
        r.snap = {"start_m": ds, "end_m": dd}
        return r

    def route_cells(self, start_cell, end_cell, objective: str = "inverse-signal", *,
                    threshold_dbm: float = -100.0, lam: float = 1.0, max_detour: float | None = None) -> Route:
        """Like :meth:`route` but between two walkable cells ``(ix, iy)`` (no snapping)."""
        check_objective(objective)
        check_options(lam, threshold_dbm, 25.0, max_detour)
        s = self._check_cell(start_cell, "start")
        d = self._check_cell(end_cell, "end")
        opts = {"threshold_dbm": float(threshold_dbm), "lam": float(lam)}
        with self._borrow():
            if max_detour is not None and objective != "shortest":
                return self._within_detour(s, d, objective, float(max_detour), opts)
            cells, info = self._search(s, d, objective, threshold_dbm, lam)
        return Route(self, objective, cells, path_cost(self, cells, objective, **opts), options=opts, info=info)

    def shortest_cells(self, start_cell, end_cell) -> np.ndarray | None:
        """Cells of the shortest route between two cells, or ``None`` when there is none."""
        try:
            s = self._check_cell(start_cell, "start")
            d = self._check_cell(end_cell, "end")
            with self._borrow():
                return self._search(s, d, "shortest", -100.0, 0.0)[0]
        except (NoRoute, OutOfBounds, InsideBuilding):
            return None

    def _within_detour(self, s, d, objective: str, max_detour: float, opts: dict) -> Route:
        c = self.cell_size
        short, _ = self._search(s, d, "shortest", -100.0, 0.0)
        bound = (1.0 + max_detour) * path_cost(self, short, "shortest") + 1e-9 * c
        own, info = self._search(s, d, objective, opts["threshold_dbm"], opts["lam"])
        if path_cost(self, own, "shortest") <= bound:
            info["max_detour"] = max_detour
            return Route(self, objective, own, path_cost(self, own, objective, **opts), options=opts, info=info)
        best_lam, best = 0.0, short
        lo, hi = 0.0, 1.0
        while hi <= MAX_LAMBDA:  # find an infeasible upper end
            cells, _ = self._search(s, d, "balanced", opts["threshold_dbm"], hi)
            if path_cost(self, cells, "shortest") > bound:
                break
            best_lam, best, lo = hi, cells, hi
            hi *= 4.0
        if hi <= MAX_LAMBDA:
            for _ in range(14):
                mid = 0.5 * (lo + hi) if lo == 0.0 else math.sqrt(lo * hi)
                cells, _ = self._search(s, d, "balanced", opts["threshold_dbm"], mid)
                if path_cost(self, cells, "shortest") <= bound:
                    best_lam, best, lo = mid, cells, mid
                else:
                    hi = mid
        opts = dict(opts, lam=best_lam)
        info = {"max_detour": max_detour, "requested_objective": objective, "lam": best_lam}
        return Route(self, "balanced", best, path_cost(self, best, "balanced", **opts), options=opts, info=info)

    def route_many(self, pairs, objective: str = "inverse-signal", *, snap: bool = False,
                   snap_radius: float = 25.0, threshold_dbm: float = -100.0, lam: float = 1.0,
                   max_detour: float | None = None) -> list[Route]:
        """Routes for many ``(start, end)`` pairs (metres), in order.

        Pairs that share a start cell share one search tree (a multi-target Dijkstra that stops when
        all their end cells are settled; for ``paper`` one Prim tree; for ``widest`` one Prim tree
        for the bottlenecks). A bad pair raises its error with the pair's index in the message.
        """
        check_objective(objective)
        check_options(lam, threshold_dbm, snap_radius, max_detour)
        resolved = []
        for i, (a, b) in enumerate(pairs):
            try:
                s, ds = self._resolve(a, "start", snap, snap_radius)
                d, dd = self._resolve(b, "end", snap, snap_radius)
            except (OutOfBounds, InsideBuilding, InvalidQuery) as e:
                raise type(e)(f"pair {i}: {e.message}", **e.details) from None
            resolved.append((s, d, {"start_m": ds, "end_m": dd}))
        by_src = defaultdict(list)
        for i, (s, d, _) in enumerate(resolved):
            by_src[s].append(i)
        out: list[Route | None] = [None] * len(resolved)
        opts = {"threshold_dbm": float(threshold_dbm), "lam": float(lam)}
        for s, idx in by_src.items():
            ends = sorted({resolved[i][1] for i in idx} - {s})
            if len(ends) < 2 or max_detour is not None:
                for i in idx:
                    try:
                        out[i] = self.route_cells(s, resolved[i][1], objective, max_detour=max_detour, **opts)
                    except NoRoute as e:
                        raise NoRoute(f"pair {i}: {e.message}", **e.details) from None
                    out[i].snap = resolved[i][2]
                continue
            with self._borrow():
                trees = self._tree(s, ends, objective, threshold_dbm, lam)
            for i in idx:
                d = resolved[i][1]
                if d not in trees:
                    raise NoRoute(f"pair {i}: {self._no_route(s, d).message}")
                cells, info = trees[d]
                out[i] = Route(self, objective, cells, path_cost(self, cells, objective, **opts), options=opts,
                               info=info, snap=resolved[i][2])
        return out

    def _tree(self, s, ends, objective: str, threshold_dbm: float, lam: float) -> dict:
        """Optimal paths from ``s`` to each cell of ``ends`` from one shared search."""
        src = self._flat(s)
        flat = np.array([self._flat(d) for d in ends], np.int64)
        out = {s: (np.array([s], np.int64), {"settled": 0})}
        if objective == "widest" and "bottleneck_tree" in self._cache:
            for d, f in zip(ends, flat):
                try:
                    out[d] = self._widest(s, d, src, int(f))
                except NoRoute:
                    pass
            return out
        if objective in ("paper", "widest"):
            ws, n = self._paper(src, flat)
            for d, f in zip(ends, flat):
                if self._reached(ws, int(f), closed=False):
                    out[d] = (self._cells(K.backtrack(ws.pred, self.W, src, int(f))), {"settled": n, "shared": True})
            if objective == "widest":
                for d in list(out):
                    if d == s:
                        continue
                    prim = out[d][0]
                    b = float(self.rss_dbm[prim[:, 1], prim[:, 0]].astype(np.float64).min())
                    out[d] = self._shortest_above(s, d, b, {"settled": n, "bottleneck_dbm": b, "shared": True})
            return out
        if objective == "coverage":
            ws, n = self._coverage(self._below(threshold_dbm), src, flat, False)
        else:
            mode, A, B = self._signal_bounds(objective, lam)[:3]
            ws, n = self._scalar(mode, src, flat, A=A, B=B)
        for d, f in zip(ends, flat):
            if self._reached(ws, int(f)):
                out[d] = (self._cells(K.backtrack(ws.pred, self.W, src, int(f))), {"settled": n, "shared": True})
        return out

    def compare(self, start, end, **opts) -> dict[str, Route]:
        """Routes under every objective of :data:`OBJECTIVES` between the same two points."""
        return {name: self.route(start, end, objective=name, **opts) for name in OBJECTIVES}

    def pareto(self, start, end, *, lams=PARETO_LAMBDAS, snap: bool = False, snap_radius: float = 25.0,
               threshold_dbm: float = -100.0) -> list[Route]:
        """Distance-vs-signal Pareto front: ``balanced`` routes over a sweep of lambda.

        Identical paths are kept once (the smallest lambda); routes dominated in (length, signal cost
        ``sum L * g``) by another are dropped. Sorted by length; ``route.info["lam"]`` is the lambda.
        """
        check_options(1.0, threshold_dbm, snap_radius, None)
        self.require_signal("balanced")
        s, ds = self._resolve(start, "start", snap, snap_radius)
        d, dd = self._resolve(end, "end", snap, snap_radius)
        seen, routes = set(), []
        for lam in sorted(float(v) for v in lams):
            if lam < 0 or not math.isfinite(lam):
                raise InvalidQuery(f"pareto lambdas must be finite and >= 0, got {lam}")
            r = self.route_cells(s, d, "balanced", threshold_dbm=threshold_dbm, lam=lam)
            key = r.cells.tobytes()
            if key in seen:
                continue
            seen.add(key)
            r.info["lam"] = lam
            r.info["signal_cost"] = path_cost(self, r.cells, "balanced", lam=1.0) - path_cost(self, r.cells, "shortest")
            r.snap = {"start_m": ds, "end_m": dd}
            routes.append(r)
        pts = [(path_cost(self, r.cells, "shortest"), r.info["signal_cost"]) for r in routes]
        front = [r for r, (ln, sg) in zip(routes, pts)
                 if not any((l2 <= ln and s2 <= sg) and (l2 < ln or s2 < sg) for l2, s2 in pts)]
        return sorted(front, key=lambda r: path_cost(self, r.cells, "shortest"))

    def path_cost(self, cells, objective: str, **opts) -> float:
        """Cost of any path under ``objective`` (see :func:`ctmap.routing.objectives.path_cost`)."""
        return path_cost(self, cells, objective, **opts)

    # ------------------------------------------------------------------ preprocessing
    def prepare(self, objectives=("inverse-signal", "shortest", "balanced", "widest"), n_landmarks: int | None = None,
                seed: int = 0,
                lam: float = 1.0) -> dict:
        """Precompute ALT landmark potentials for ``objectives`` (``inverse-signal``, ``shortest``,
        ``balanced``; the last at weight ``lam``, and it then also serves other lambdas, scaled).

        Landmarks are chosen farthest-first in the objective's own cost metric; each needs one full
        Dijkstra (tens of ms at 420k cells, seconds at 25M) and 4 bytes per cell: the distances are
        stored as uint32 fixed point, scaled by ``1 - eps`` and rounded down, with the step ``delta``
        at most ``eps`` times the least move cost, which keeps the bounds consistent, hence A* exact
        (see :func:`kernels._heuristic`). One array per landmark bounds both directions: ``shortest``
        is symmetric and inverse-signal is an entering cost, ``d(v -> L) = d(L -> v) + A[L] - A[v]``;
        ``balanced`` is neither and keeps a second array from a reverse search (8 bytes per cell).
        ``widest`` builds the bottleneck tree instead (:func:`kernels.bottleneck_tree`), which gives
        each query's best bottleneck without the Prim search.
        The default ``n_landmarks`` is 8, or 4 above 4M cells. Returns ``{objective: seconds}``.
        """
        if n_landmarks is None:
            n_landmarks = 8 if self.nx * self.ny <= 4_000_000 else 4
        out = {}
        for obj in objectives:
            if obj not in ("inverse-signal", "shortest", "balanced", "widest"):
                raise InvalidQuery(f"prepare() supports inverse-signal, shortest, balanced, widest; got {obj!r}")
            check_options(lam=lam)
            t0 = time.perf_counter()
            if obj == "widest":
                with self._borrow(), self._lock:
                    self._cache["bottleneck_tree"] = self._bottleneck_tree()
                out[obj] = time.perf_counter() - t0
                continue
            with self._borrow(), self._lock:  # the new table replaces the old one when complete
                k = int(n_landmarks)
                if obj == "inverse-signal":
                    A = self._A()
                    wmin = self._signal_bounds("inverse-signal", 1.0)[3]
                    self._alt[obj] = _Landmarks(*self._landmarks(1, A, None, wmin, k, seed), 2, _EMPTY_LM, _EMPTY1D,
                                                0.0, self._walk, A)
                elif obj == "shortest":
                    self._short_routes = {}  # new tables may break ties between equal routes differently
                    self._alt[obj] = _Landmarks(*self._landmarks(0, None, None, self.cell_size, k, seed), 1,
                                                _EMPTY_LM, _EMPTY1D, 0.0, self._walk, None)
                else:
                    B = self._B(lam)
                    wmin = self._signal_bounds("balanced", lam)[3]
                    lm, delta, lm_to, delta_to = self._landmarks(2, None, B, wmin, k, seed, with_reverse=True)
                    self._alt[obj] = _Landmarks(lm, delta, 0, lm_to, delta_to, float(lam), self._walk, B)
            out[obj] = time.perf_counter() - t0
        return out

    def inherit(self, old: "Grid") -> tuple[str, ...]:
        """Take over what a live update left valid from ``old``, the grid of the previous version.

        Search scratch space (:meth:`_inherit_workspace`), layers that depend on the walkable mask
        alone when it is unchanged (:meth:`_inherit_mask_layers`) and prepared landmark tables where
        they provably stay admissible (:meth:`_inherit_tables`). Nothing of size ``n`` is computed
        here: each table's scale (and the cost layer it needs) is computed on first use, by the first
        route of that objective (:meth:`bound_scale`). Returns the objectives whose tables were taken.
        """
        if old is self or old.shape != self.shape or old.cell_size != self.cell_size:
            return ()
        self._inherit_workspace(old)
        out = self._inherit_tables(old)
        self._inherit_mask_layers(old)
        return out

    def _inherit_workspace(self, old: "Grid") -> None:
        """Adopt ``old``'s search workspace (same shape): its arrays are already in memory, so the new
        grid's first searches pay no allocation or page faults. The workspace is only scratch (its
        generation stamps keep counting, so no cell looks touched by the new queries); ``old`` gives
        it up under its lock and allocates a fresh one should it be searched again."""
        with old._pool_lock:
            idle, old._pool = old._pool, []
        with self._pool_lock:
            self._pool.extend(ws for ws in idle if ws.n == self._walk.shape[0])

    def _inherit_mask_layers(self, old: "Grid") -> None:
        """When the walkable mask is identical (a power or on/off event), reuse what depends on it
        alone: component labels, the main component, and the remembered shortest routes. A shortest
        search is a deterministic function of the mask and the ``shortest`` landmark tables, so when
        those tables are the same object too, each remembered route is exactly what the search
        would return here (ties included)."""
        if not np.array_equal(self._walk, old._walk):
            return
        with self._lock, old._lock:
            for key in ("labels", "main_component"):
                if key in old._cache and key not in self._cache:
                    self._cache[key] = old._cache[key]
            if self._alt.get("shortest") is old._alt.get("shortest") and not self._short_routes:
                self._short_routes = dict(old._short_routes)

    def inherit_bounds(self, old: "Grid") -> dict:
        """Reuse ``old``'s prepared landmark bounds after a live update, where that stays exact.

        Each table records the mask and cost field it was computed on (:class:`_Landmarks`), possibly
        several versions back. Valid only when no cell of this grid is walkable that was not walkable
        there (a new cell could shorten distances); fewer cells and moves never make a path cheaper,
        and every move of this grid is a move of that graph. ``shortest`` tables carry over unchanged.
        ``inverse-signal`` tables were computed under entering costs ``A0``; with ``alpha = min(A / A0)``
        over walkable cells every path here costs at least ``alpha`` times its cost under ``A0``, so
        ``alpha`` times both old ALT terms (the backward one formed with ``A0``, ``sym 2``) is still
        admissible and consistent (a consistent bound for ``A0`` scaled by ``alpha`` gains at most
        ``alpha A0[j] <= A[j]`` per move). ``balanced`` likewise with a per-lambda factor
        (:meth:`_balanced_scale`). Scales are always relative to the table's own field, never chained,
        so a change that is undone (a BS off, then on) gets its bounds back at full strength.
        Returns ``{objective: scale}`` of what was inherited (empty when nothing could be); the scales are
        computed here, whereas :meth:`inherit` leaves them to the first route that needs them.
        """
        if old is self or old.shape != self.shape or old.cell_size != self.cell_size:
            return {}
        return {obj: self.bound_scale(obj) for obj in self._inherit_tables(old)}

    def _inherit_tables(self, old: "Grid") -> tuple[str, ...]:
        """Adopt ``old``'s landmark tables where no cell became walkable since they were computed
        (see :meth:`inherit_bounds`); returns the objectives taken. No scale is computed here."""
        out = []
        with self._lock:
            for obj, alt in old._alt.items():
                if obj in self._alt or (obj != "shortest" and self.rss_dbm is None):
                    continue
                if alt.walk is not self._walk and K.any_greater(self._walk, alt.walk):
                    continue
                self._alt[obj] = alt
                out.append(obj)
        return tuple(out)

    def bound_scale(self, objective: str, lam: float | None = None) -> float:
        """The factor (<= 1) on ``objective``'s landmark terms on this grid (for ``balanced`` at weight
        ``lam``, by default the weight its tables were computed at): 1 for ``shortest`` and for tables
        computed here (``balanced`` at that weight); for inherited tables the exact per-cell ratio of
        :meth:`inherit_bounds`, computed once per table (and lambda) on first use."""
        alt = self._alt.get(objective)
        if objective == "inverse-signal":
            return self._inverse_scale(alt)
        if objective == "balanced":
            return self._balanced_scale(float(alt.lam0 if lam is None and alt is not None else lam or 0.0), alt)
        return 1.0

    def _bottleneck_tree(self):
        S = self._S()
        cells = np.flatnonzero(self._walk)
        order = cells[np.argsort(-S[cells], kind="stable")]
        return K.bottleneck_tree(self._walk, self.W, S, order)

    def _random_walkable(self, rng, ok=None) -> int:
        """A random walkable padded index (in ``ok`` cells when given), by rejection sampling."""
        for _ in range(100000):
            i = int(rng.integers(0, self._walk.shape[0]))
            if self._walk[i] and (ok is None or ok[i]):
                return i
        return int(np.flatnonzero(self._walk if ok is None else ok)[0])

    def _landmarks(self, mode: int, A, B, wmin: float, k: int, seed: int, with_reverse: bool = False):
        """``(lm, delta)``: ``(n_padded, k)`` uint32 potentials of ``k`` farthest-first landmarks, and
        with ``with_reverse`` also ``(lm_to, delta_to)`` of distances *to* them (reverse searches)."""
        n = self._walk.shape[0]
        if not self._walk.any() or k <= 0:
            empty = (np.zeros((n, 0), np.uint32), np.zeros(0))
            return empty * 2 if with_reverse else empty
        rng = np.random.default_rng(seed)
        start = self._random_walkable(rng)
        if self.nx * self.ny <= 8_000_000:  # start in the largest component
            lab = self._pad(self._labels(), np.int32, 0)
            counts = np.bincount(lab)
            counts[0] = 0
            start = self._random_walkable(rng, lab == counts.argmax())
        ws, _ = self._scalar(mode, start, _NO_TARGETS, A=A, B=B)
        ok = (ws.stamp == ws.gen + 1).astype(np.uint8)  # the start's component
        with np.errstate(over="ignore", invalid="ignore"):  # cells off the tree hold stale values,
            score = ws.dist.astype(np.float32)           # overwritten next (no warning on stderr)
        score[ok == 0] = -np.inf
        lm, delta = np.empty((n, k), np.uint32), np.empty(k, np.float64)
        lm_to, delta_to = (np.empty((n, k), np.uint32), np.empty(k, np.float64)) if with_reverse else (None, None)
        spare = np.empty(n, np.float32)
        for i in range(k):
            src = int(np.argmax(score))
            ws, _ = self._scalar(mode, src, _NO_TARGETS, A=A, B=B)
            delta[i] = self._quantise(ws, wmin, lm[:, i], score, ok, i == 0)
            if with_reverse:
                ws, _ = self._scalar(mode, src, _NO_TARGETS, A=A, B=B, reverse=True)
                delta_to[i] = self._quantise(ws, wmin, lm_to[:, i], spare, ok, True)
        return (lm, delta, lm_to, delta_to) if with_reverse else (lm, delta)

    @staticmethod
    def _quantise(ws, wmin: float, col: np.ndarray, score: np.ndarray, ok: np.ndarray, first: bool) -> float:
        """Store the finished search in ``ws`` as one landmark column; returns its step ``delta``."""
        closed = ws.gen + 1
        dmax = K.max_closed(ws.dist, ws.stamp, closed)
        eps = max(1e-12, 2.0 * dmax / (K.LM_MAX * wmin))
        K.quantise_landmark(ws.dist, ws.stamp, closed, eps, eps * wmin, col, score, ok, first)
        return eps * wmin
