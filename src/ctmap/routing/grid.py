"""The routing :class:`Grid`: walkable mask + signal layers, and the public face of route search.

A ``Grid`` holds the arrays (``[iy, ix]``, row 0 southmost), its cost layers (made once, on first
use) and answers route queries; each query goes through the objective table
(:mod:`ctmap.routing.objectives`) to compiled kernels (:mod:`ctmap.routing.kernels`) that walk the
implicit 8-connected grid, in a search workspace the grid lends the thread
(:mod:`ctmap.routing.workspace`); no graph is built per query. Preparation (ALT landmarks, the
bottleneck tree) and what a live update inherits are :mod:`ctmap.routing.prepare`.

Exactness: every objective returns an optimum of the cost defined in
:mod:`ctmap.routing.objectives` (Dijkstra, or A* with a consistent lower bound; ``widest`` in two
phases: the best bottleneck first, then the shortest route among cells at least that strong).
"""

from __future__ import annotations

import math
import time
from collections import defaultdict

import numpy as np

from ..errors import InsideBuilding, InvalidQuery, NoRoute, OutOfBounds
from ..raster import largest_component, walkable_components
from . import prepare as P
from . import runners
from .geometry import check_cell, resolve_point
from .movingai import read_map
from .objectives import (
    OBJECTIVE_TABLE,
    OBJECTIVES,
    PREPARABLE,
    balanced_factors,
    check_objective,
    check_options,
    INVERSE_EPS,
    inverse_signal_costs,
    path_cost,
    weakness,
)
from .route import Route
from .workspace import LayerCache, WorkspacePool, search_threads  # noqa: F401 (search_threads: old import path)

#: Lambdas swept by :meth:`Grid.pareto` (0 is the shortest route).
PARETO_LAMBDAS = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0)
#: Largest lambda tried by the ``max_detour`` search.
MAX_LAMBDA = 4096.0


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
        # Search workspaces: each search borrows one (:meth:`_borrow`), so searches on one grid may run
        # in parallel threads; idle ones wait in the pool, at most ``search_threads()`` exist at once.
        self._pool = WorkspacePool(self._walk.shape[0])
        self._cache = LayerCache()  # cost layers and other values made once (thread-safe)
        self._alt = P.Tables()  # landmark tables; one whose ``walk`` is not ours came from an earlier grid
        self._short_routes: dict = {}  # (s, d) -> (cells, info, tables) of the shortest search
        self.tables: dict | None = None  # how stored tables came (:func:`tablefile.load_or_prepare`), if they did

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

    def _A(self) -> np.ndarray:
        """Padded inverse-signal entering costs (computed in place, no full-size temporaries)."""
        def make():
            flat = np.full((self.ny + 2) * (self.nx + 2), 1.0 / INVERSE_EPS, np.float64)
            inverse_signal_costs(self.require_signal("inverse-signal"), self.walkable, out=self._unpad(flat))
            return flat

        return self._cache.made("A", make)

    def _g(self) -> np.ndarray:
        """Padded signal weakness ``g`` of ``balanced``."""
        def make():
            flat = np.full((self.ny + 2) * (self.nx + 2), 1.0, np.float64)
            weakness(self.require_signal("balanced"), self.walkable, self.floor_dbm, out=self._unpad(flat))
            return flat

        return self._cache.made("g", make)

    def _S(self) -> np.ndarray:
        """Padded signal in dBm (float64) for the paper / widest kernels."""
        return self._cache.made("S", lambda: self._pad(self.require_signal("paper"), np.float64, -np.inf))

    def _B(self, lam: float) -> np.ndarray:
        return self._cache.latest("B", ("B", float(lam)),
                                  lambda: balanced_factors(self._g(), lam, out=np.empty_like(self._g())))

    def _below(self, threshold_dbm: float) -> np.ndarray:
        def make():
            s = self.require_signal("coverage").astype(np.float64)
            return self._pad(s < threshold_dbm, np.uint8, 0)

        return self._cache.latest("below", ("below", float(threshold_dbm)), make)

    def layer_inverse(self) -> np.ndarray:
        """``[ny, nx]`` inverse-signal entering cost ``1 / (S_hat + 1e-3)``."""
        return self._unpad(self._A())

    def layer_weakness(self) -> np.ndarray:
        """``[ny, nx]`` weakness ``g`` in [0, 1] of the ``balanced`` objective."""
        return self._unpad(self._g())

    @property
    def main_component(self) -> np.ndarray:
        """Bool ``[ny, nx]``: the largest set of mutually reachable walkable cells (cached)."""
        return self._cache.made("main_component", lambda: largest_component(self.walkable))

    def _labels(self) -> np.ndarray:
        """4-connected component labels of walkable cells (the move rule's connectivity: a diagonal
        move is only allowed when both side cells are walkable, so it never joins components)."""
        def make():
            lab, _ = walkable_components(self.walkable)
            return lab.astype(np.int32)

        return self._cache.made("labels", make)

    # ------------------------------------------------------------------ cells, workspaces, dispatch
    def _flat(self, cell) -> int:
        return (int(cell[1]) + 1) * self.W + int(cell[0]) + 1

    def _cells(self, flat: np.ndarray) -> np.ndarray:
        return np.stack([flat % self.W - 1, flat // self.W - 1], axis=1).astype(np.int64)

    def _borrow(self):
        """Lend this thread a search workspace for the block (see :meth:`WorkspacePool.borrow`)."""
        return self._pool.borrow()

    def _check_reachable(self, s, d) -> None:
        if self.nx * self.ny <= 8_000_000:
            lab = self._labels()
            if lab[s[1], s[0]] != lab[d[1], d[0]]:
                raise NoRoute(f"no walkable route joins {tuple(map(int, s))} and {tuple(map(int, d))}: "
                              "they lie in separate walkable areas", start=list(map(int, s)), end=list(map(int, d)))

    def _search(self, s, d, objective: str, threshold_dbm: float, lam: float) -> tuple[np.ndarray, dict]:
        """Optimal cells ``s -> d`` for one objective (both cells walkable). Returns (cells, info)."""
        src, dst = self._flat(s), self._flat(d)
        if src == dst:
            return np.array([s], np.int64), {"settled": 0}
        self._check_reachable(s, d)
        return OBJECTIVE_TABLE[objective].search(self, s, d, src, dst, threshold_dbm, lam)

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
        if OBJECTIVE_TABLE[objective].signal:
            self.require_signal(objective)
        s, ds = resolve_point(self, start, "start", snap, snap_radius)
        d, dd = resolve_point(self, end, "end", snap, snap_radius)
        r = self.route_cells(s, d, objective, threshold_dbm=threshold_dbm, lam=lam, max_detour=max_detour)
        r.snap = {"start_m": ds, "end_m": dd}
        return r

    def route_cells(self, start_cell, end_cell, objective: str = "inverse-signal", *,
                    threshold_dbm: float = -100.0, lam: float = 1.0, max_detour: float | None = None) -> Route:
        """Like :meth:`route` but between two walkable cells ``(ix, iy)`` (no snapping)."""
        check_objective(objective)
        check_options(lam, threshold_dbm, 25.0, max_detour)
        s = check_cell(self, start_cell, "start")
        d = check_cell(self, end_cell, "end")
        opts = {"threshold_dbm": float(threshold_dbm), "lam": float(lam)}
        with self._borrow():
            if max_detour is not None and objective != "shortest":
                return self._within_detour(s, d, objective, float(max_detour), opts)
            cells, info = self._search(s, d, objective, threshold_dbm, lam)
        return Route(self, objective, cells, path_cost(self, cells, objective, **opts), options=opts, info=info)

    def shortest_cells(self, start_cell, end_cell) -> np.ndarray | None:
        """Cells of the shortest route between two cells, or ``None`` when there is none."""
        try:
            s = check_cell(self, start_cell, "start")
            d = check_cell(self, end_cell, "end")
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
                   max_detour: float | None = None, errors: str = "raise") -> list:
        """Routes for many ``(start, end)`` pairs (metres), in order.

        Pairs that share a start cell share one search tree (a multi-target Dijkstra that stops when
        all their end cells are settled; for ``paper`` one Prim tree; for ``widest`` one Prim tree
        for the bottlenecks). A bad pair raises its error with the pair's index in the message, or with
        ``errors="return"`` takes that error's place in the list (a :class:`CTMapError`, unprefixed) and
        the other pairs are still routed.
        """
        check_objective(objective)
        check_options(lam, threshold_dbm, snap_radius, max_detour)
        if errors not in ("raise", "return"):
            raise InvalidQuery(f"errors must be 'raise' or 'return', got {errors!r}")

        def fail(i, e):
            if errors == "raise":
                raise type(e)(f"pair {i}: {e.message}", **e.details) from None
            out[i] = e

        out: list = [None] * len(pairs)
        resolved = {}
        for i, (a, b) in enumerate(pairs):
            try:
                s, ds = resolve_point(self, a, "start", snap, snap_radius)
                d, dd = resolve_point(self, b, "end", snap, snap_radius)
            except (OutOfBounds, InsideBuilding, InvalidQuery) as e:
                fail(i, e)
                continue
            resolved[i] = (s, d, {"start_m": ds, "end_m": dd})
        by_src = defaultdict(list)
        for i, (s, d, _) in resolved.items():
            by_src[s].append(i)
        opts = {"threshold_dbm": float(threshold_dbm), "lam": float(lam)}
        for s, idx in by_src.items():
            ends = sorted({resolved[i][1] for i in idx} - {s})
            if len(ends) < 2 or max_detour is not None:
                for i in idx:
                    try:
                        out[i] = self.route_cells(s, resolved[i][1], objective, max_detour=max_detour, **opts)
                    except NoRoute as e:
                        fail(i, e)
                        continue
                    out[i].snap = resolved[i][2]
                continue
            with self._borrow():
                trees = OBJECTIVE_TABLE[objective].tree(self, s, ends, threshold_dbm, lam)
            for i in idx:
                d = resolved[i][1]
                if d not in trees:
                    fail(i, runners.no_route(s, d))
                    continue
                cells, info = trees[d]
                out[i] = Route(self, objective, cells, path_cost(self, cells, objective, **opts), options=opts,
                               info=info, snap=resolved[i][2])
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
        s, ds = resolve_point(self, start, "start", snap, snap_radius)
        d, dd = resolve_point(self, end, "end", snap, snap_radius)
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
    def prepare(self, objectives=PREPARABLE, n_landmarks: int | None = None, seed: int = 0,
                lam: float = 1.0) -> dict:
        """Precompute ALT landmark potentials for ``objectives`` (``inverse-signal``, ``shortest``,
        ``balanced``; the last at weight ``lam``, and it then also serves other lambdas, scaled).

        Landmarks are chosen farthest-first in the objective's own cost metric; each needs one full
        Dijkstra (tens of ms at 420k cells, seconds at 25M) and 4 bytes per cell: the distances are
        stored as uint32 fixed point, scaled by ``1 - eps`` and rounded down, with the step ``delta``
        at most ``eps`` times the least move cost, which keeps the bounds consistent, hence A* exact
        (see :func:`kernels.bounds._heuristic`). One array per landmark bounds both directions: ``shortest``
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
            if obj not in PREPARABLE:
                raise InvalidQuery(f"prepare() supports {', '.join(PREPARABLE)}; got {obj!r}")
            check_options(lam=lam)
            t0 = time.perf_counter()
            with self._borrow(), self._alt.lock:  # the new table replaces the old one when complete
                OBJECTIVE_TABLE[obj].prepare(self, n_landmarks, seed, lam)
            out[obj] = time.perf_counter() - t0
        return out

    def inherit(self, old: "Grid") -> tuple[str, ...]:
        """Take over what a live update left valid from ``old``, the grid of the previous version:
        its idle search workspaces, layers of an unchanged mask, and landmark tables where they provably
        stay admissible (:func:`ctmap.routing.prepare.inherit`). Nothing of size ``n`` is computed here:
        each table's scale is computed by the first route that needs it (:meth:`bound_scale`). Returns
        the objectives whose tables were taken."""
        return P.inherit(self, old)

    def inherit_bounds(self, old: "Grid") -> dict:
        """Reuse ``old``'s prepared landmark bounds after a live update, where that stays exact
        (:func:`ctmap.routing.prepare.inherit_bounds`: no cell became walkable since the tables were
        computed; their terms scaled by the least ratio of new to old costs). Returns
        ``{objective: scale}`` of what was inherited (empty when nothing could be), scales computed here."""
        return P.inherit_bounds(self, old)

    def bound_scale(self, objective: str, lam: float | None = None) -> float:
        """The factor (<= 1) on ``objective``'s landmark terms on this grid (for ``balanced`` at weight
        ``lam``, by default the weight its tables were computed at); see
        :func:`ctmap.routing.prepare.bound_scale`."""
        return P.bound_scale(self, objective, lam)
