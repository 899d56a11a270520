"""The six route objectives: their costs, the cost of any path under each, and the objective table.

Which signal enters a move's cost: always the signal of the cell the move *enters* (``j`` in a move
``i -> j``); the start cell's signal never enters an additive cost. ``widest`` and ``paper`` are
bottleneck objectives over *every* cell of the path, start and end included.

======================  ==========================================================================
objective               cost the search minimises (``L`` = move length in metres, ``S`` in dBm)
======================  ==========================================================================
``shortest``            sum of ``L``
``inverse-signal``      sum over entered cells of ``1 / (S_hat(j) + 1e-3)``, ``S_hat = P / P_max``,
                        ``P = 10**(S/10)`` mW, ``P_max`` the largest ``P`` over walkable cells
                        (Eq. 2 of the paper; the step length is ignored)
``balanced``            sum of ``L * (1 + lam * g(S(j)))``, ``g = (S_max - S) / (S_max - S_floor)``
                        clipped to [0, 1]; ``S_max`` the strongest walkable cell, ``S_floor`` the
                        twin's floor value (the weakest walkable cell when no floor is given)
``coverage``            lexicographic: first the metres below the threshold ``T`` (a move of
                        length ``L`` into a cell with ``S(j) < T`` counts ``L``), then the length;
                        :func:`path_cost` returns the first component (metres below ``T``)
``widest``              ``-min S`` over the path (lower is better), then the length (two phases)
``paper``               Algorithm 1 of the paper (best-first by ``S``, no cost of its own); its path
                        maximises the weakest cell, so its cost is ``-min S`` like ``widest``
======================  ==========================================================================

The objective table (:data:`OBJECTIVE_TABLE`, one :class:`Objective` per name, in the order of
:data:`OBJECTIVES`) says for each objective how it searches (which kernel, with which bounds), how it
shares one search among many targets (``route_many``), its path cost, and what :meth:`Grid.prepare`
builds for it; :class:`ctmap.routing.Grid` dispatches every query through it.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InvalidQuery, NoRoute
from . import kernels as K
from . import prepare as P
from . import runners
from .geometry import SQRT2, as_cells, step_lengths

INVERSE_EPS = 1e-3
#: Objectives :meth:`Grid.prepare` builds something for (each entry's ``prepared``), in its default order.
PREPARABLE = ("inverse-signal", "shortest", "balanced", "widest")
#: Most shortest routes a grid remembers (see :meth:`Shortest.search`); the cache is cleared when full.
SHORTEST_CACHE_SIZE = 4096


def check_objective(objective: str) -> str:
    """Return ``objective`` if it is one of :data:`OBJECTIVES`, else raise InvalidQuery."""
    if objective not in OBJECTIVES:
        raise InvalidQuery(f"unknown objective '{objective}'; choose one of {', '.join(OBJECTIVES)}")
    return objective


def check_options(lam: float = 1.0, threshold_dbm: float = -100.0, snap_radius: float = 25.0,
                  max_detour: float | None = None) -> None:
    """Raise InvalidQuery unless the numeric route options are finite and in range."""
    for name, val in (("lam", lam), ("threshold_dbm", threshold_dbm), ("snap_radius", snap_radius)):
        if not isinstance(val, (int, float, np.integer, np.floating)) or not math.isfinite(val):
            raise InvalidQuery(f"{name} must be a finite number, got {val!r}")
    if lam < 0:
        raise InvalidQuery(f"lam must be >= 0, got {lam}")
    if snap_radius < 0:
        raise InvalidQuery(f"snap_radius must be >= 0 metres, got {snap_radius}")
    if max_detour is not None:
        if not isinstance(max_detour, (int, float, np.integer, np.floating)) or not np.isfinite(max_detour) \
                or max_detour < 0:
            raise InvalidQuery(f"max_detour must be a number >= 0 (0.2 = 20% longer), got {max_detour!r}")


def inverse_signal_costs(rss_dbm: np.ndarray, walkable: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Per-cell entering cost of ``inverse-signal``: ``1 / (P / P_max + 1e-3)`` (dimensionless).

    ``P_max`` is taken over walkable cells (over all cells when none is walkable); ``S_hat = P / P_max
    = 10**((S - S_max) / 10)``. Computed in place in ``out`` (float64, same shape) when given, so
    a 25M-cell grid needs no temporaries.
    """
    smax = float(rss_dbm[walkable].max()) if walkable.any() else float(rss_dbm.max())
    out = np.empty(rss_dbm.shape, np.float64) if out is None else out
    np.subtract(rss_dbm, smax, out=out, dtype=np.float64)
    out /= 10.0
    np.power(10.0, out, out=out)
    out += INVERSE_EPS
    np.reciprocal(out, out=out)
    return out


def signal_span(rss_dbm: np.ndarray, walkable: np.ndarray, floor_dbm: float | None) -> tuple[float, float]:
    """``(S_max, S_floor)`` in dBm used by ``balanced``'s weakness ``g``."""
    vals = rss_dbm[walkable] if walkable.any() else rss_dbm.ravel()
    smax = float(vals.max())
    sfloor = float(floor_dbm) if floor_dbm is not None else float(vals.min())
    return smax, min(sfloor, smax)


def weakness(rss_dbm: np.ndarray, walkable: np.ndarray, floor_dbm: float | None,
             out: np.ndarray | None = None) -> np.ndarray:
    """``g(S) = (S_max - S) / (S_max - S_floor)`` clipped to [0, 1]; 0 everywhere if the span is 0.

    Float64; computed in place in ``out`` (same shape) when given, with the same operations (hence
    the same bits) as without it."""
    smax, sfloor = signal_span(rss_dbm, walkable, floor_dbm)
    out = np.empty(rss_dbm.shape, np.float64) if out is None else out
    if smax - sfloor <= 0:
        out[...] = 0.0
        return out
    np.subtract(smax, rss_dbm, out=out, dtype=np.float64)
    out /= smax - sfloor
    np.clip(out, 0.0, 1.0, out=out)
    return out


def balanced_factors(g: np.ndarray, lam: float, out: np.ndarray | None = None) -> np.ndarray:
    """Per-metre factor of ``balanced``: ``1 + lam * g`` (into ``out`` when given, same bits)."""
    if out is None:
        return 1.0 + float(lam) * g
    np.multiply(g, float(lam), out=out)
    out += 1.0
    return out


def path_cost(grid, cells, objective: str, *, threshold_dbm: float = -100.0, lam: float = 1.0) -> float:
    """Cost of any contiguous path ``cells`` (``(N, 2)`` of ``(ix, iy)``) under ``objective``.

    Equals the quantity the search for that objective minimises (see the module table); for
    ``coverage`` it is the metres below ``threshold_dbm`` (the length breaks ties in the search);
    for ``widest`` and ``paper`` it is ``-min S`` in dBm. The evaluation harness uses this as J.
    """
    check_objective(objective)
    arr = as_cells(cells)
    if len(arr) == 0:
        raise InvalidQuery("path_cost needs a non-empty path")
    if np.abs(np.diff(arr, axis=0)).max(initial=0) > 1:
        raise InvalidQuery("path_cost needs a contiguous path (each step a king move)")
    entry = OBJECTIVE_TABLE[objective]
    s = None
    if entry.signal:
        rss = grid.require_signal(objective)
        s = rss[arr[:, 1], arr[:, 0]].astype(np.float64)
    return entry.cost(grid, arr, s, threshold_dbm, lam)


# ------------------------------------------------------------------ the objective table
class Objective:
    """One entry of :data:`OBJECTIVE_TABLE`: how an objective searches, its path cost, what it needs.

    ``name`` and ``description`` (:data:`DESCRIPTIONS`); ``signal``: whether it needs the grid's signal
    layer; ``prepared``: what :meth:`Grid.prepare` builds for it (``"landmarks"``, ``"bottleneck tree"``
    or None); ``closed``: whether a search has reached a cell once it is closed (else once discovered).
    Searches run in the workspace the grid lent this thread, between walkable cells ``s != d``
    (``(ix, iy)``; ``src``, ``dst``: their padded flat indices) that are not known to lie apart.
    """

    name = ""
    description = ""
    signal = True
    prepared: str | None = None
    closed = True

    def run(self, grid, src: int, targets: np.ndarray, astar: bool, threshold_dbm: float, lam: float):
        """One search from ``src`` until every cell of ``targets`` is reached (A* towards a single
        target when ``astar``); returns ``(workspace, settled)``."""
        raise NotImplementedError

    def search(self, grid, s, d, src: int, dst: int, threshold_dbm: float, lam: float) -> tuple[np.ndarray, dict]:
        """Optimal cells ``s -> d`` and the search facts (``{"settled": ...}``); NoRoute if unreachable."""
        ws, n = self.run(grid, src, np.array([dst], np.int64), True, threshold_dbm, lam)
        if not runners.reached(ws, dst, self.closed):
            raise runners.no_route(s, d)
        return runners.path(grid, ws, src, dst), {"settled": n}

    def tree(self, grid, s, ends, threshold_dbm: float, lam: float) -> dict:
        """Optimal paths from ``s`` to each cell of ``ends`` (all ``!= s``) from one shared search:
        ``{cell: (cells, info)}``, ``s`` itself included, unreachable ends left out."""
        src = grid._flat(s)
        flat = np.array([grid._flat(d) for d in ends], np.int64)
        out = {s: (np.array([s], np.int64), {"settled": 0})}
        self._tree(grid, s, ends, src, flat, out, threshold_dbm, lam)
        return out

    def _tree(self, grid, s, ends, src: int, flat: np.ndarray, out: dict, threshold_dbm: float, lam: float):
        ws, n = self.run(grid, src, flat, False, threshold_dbm, lam)
        for d, f in zip(ends, flat):
            if runners.reached(ws, int(f), self.closed):
                out[d] = (runners.path(grid, ws, src, int(f)), {"settled": n, "shared": True})

    def cost(self, grid, arr: np.ndarray, s: np.ndarray | None, threshold_dbm: float, lam: float) -> float:
        """:func:`path_cost` of the checked contiguous path ``arr``; ``s``: its signal (float64 dBm,
        None when the objective needs no signal)."""
        raise NotImplementedError

    def prepare(self, grid, n_landmarks, seed: int, lam: float) -> None:
        """Build what the objective needs prepared (``prepared`` is not None), under the tables' lock."""
        raise NotImplementedError

    def table_base(self, grid, lam0: float):
        """The per-cell cost field its landmark tables are computed on (:class:`prepare.Landmarks`
        ``base``; None when the costs depend on the mask alone)."""
        return None


class _Scalar(Objective):
    """An objective searched by :func:`kernels.dijkstra` (A* with octile and landmark bounds)."""

    prepared = "landmarks"

    def bounds(self, grid, lam: float):
        """``(mode, A, B, cs, cd, alt, scale)``: the cost mode of :func:`kernels.dijkstra`, its cost
        layer, lower bounds on a straight / diagonal move, the landmark tables and the factor on their
        terms that keeps them bounding this grid's costs (:func:`prepare.bound_scale`)."""
        raise NotImplementedError

    def run(self, grid, src, targets, astar, threshold_dbm, lam):
        mode, A, B, cs, cd, alt, scale = self.bounds(grid, lam)
        if not astar:
            return runners.scalar(grid, mode, src, targets, A=A, B=B)
        return runners.scalar(grid, mode, src, targets, A=A, B=B, heuristic=True, cs=cs, cd=cd, alt=alt, scale=scale)


class Shortest(_Scalar):
    name, description, signal = "shortest", "shortest walking distance", False

    def bounds(self, grid, lam):
        c = grid.cell_size
        return 0, None, None, c, c * SQRT2, grid._alt.get("shortest"), 1.0

    def search(self, grid, s, d, src, dst, threshold_dbm, lam):
        """The shortest route ``s -> d``, remembered per end-cell pair: the statistics of every route
        compare it with this one, and re-planning asks for the same pairs again. The search is
        deterministic, so a remembered answer is the one a new search would give; each entry names
        the ``shortest`` tables it was found with and counts only while those are this grid's tables
        (new tables may break ties between equal routes differently; :meth:`prepare` also resets it)."""
        mode, A, B, cs, cd, alt, scale = self.bounds(grid, 0.0)
        hit = grid._short_routes.get((s, d))
        if hit is None or hit[2] is not alt:  # remembered under other tables: search again
            ws, n = runners.scalar(grid, mode, src, np.array([dst], np.int64), A=A, B=B, heuristic=True, cs=cs,
                                   cd=cd, alt=alt, scale=scale)
            if not runners.reached(ws, dst):
                raise runners.no_route(s, d)
            hit = (runners.path(grid, ws, src, dst), {"settled": n}, alt)
            if len(grid._short_routes) >= SHORTEST_CACHE_SIZE:
                grid._short_routes.clear()
            grid._short_routes[(s, d)] = hit
        return hit[0].copy(), dict(hit[1])

    def cost(self, grid, arr, s, threshold_dbm, lam):
        return float(step_lengths(arr, grid.cell_size).sum())

    def prepare(self, grid, n_landmarks, seed, lam):
        k = int(n_landmarks)
        grid._short_routes = {}  # new tables may break ties between equal routes differently
        grid._alt["shortest"] = P.Landmarks(*P.landmarks(grid, 0, None, None, grid.cell_size, k, seed), 1,
                                            runners.EMPTY_LM, runners.EMPTY1D, 0.0, grid._walk, None)


class InverseSignal(_Scalar):
    name, description = "inverse-signal", "least inverse-signal cost (Eq. 2 of the paper)"

    def bounds(self, grid, lam):
        A = grid._A()
        amin = grid._cache.made("Amin", lambda: float(K.masked_min(A, grid._walk, 1.0 / 1e-3)))
        alt = grid._alt.get("inverse-signal")
        return 1, A, None, amin, amin, alt, P.inverse_scale(grid, alt)

    def cost(self, grid, arr, s, threshold_dbm, lam):
        entered = arr[1:]
        return float(grid.layer_inverse()[entered[:, 1], entered[:, 0]].sum())

    def prepare(self, grid, n_landmarks, seed, lam):
        k = int(n_landmarks)
        A = self.table_base(grid, 0.0)
        wmin = self.bounds(grid, 1.0)[3]
        grid._alt[self.name] = P.Landmarks(*P.landmarks(grid, 1, A, None, wmin, k, seed), 2, runners.EMPTY_LM,
                                           runners.EMPTY1D, 0.0, grid._walk, A)

    def table_base(self, grid, lam0):
        return grid._A()


class Balanced(_Scalar):
    name, description = "balanced", "distance weighted by signal weakness (lambda trade-off)"

    def bounds(self, grid, lam):
        if lam == 0:
            return OBJECTIVE_TABLE["shortest"].bounds(grid, lam)
        c = grid.cell_size
        B = grid._B(lam)
        bmin = 1.0 + lam * grid._cache.made("gmin", lambda: float(K.masked_min(grid._g(), grid._walk, 0.0)))
        alt = grid._alt.get("balanced")
        return 2, None, B, c * bmin, c * SQRT2 * bmin, alt, P.balanced_scale(grid, lam, alt)

    def cost(self, grid, arr, s, threshold_dbm, lam):
        entered = arr[1:]
        b = balanced_factors(grid.layer_weakness()[entered[:, 1], entered[:, 0]], lam)
        return float((step_lengths(arr, grid.cell_size) * b).sum())

    def prepare(self, grid, n_landmarks, seed, lam):
        k = int(n_landmarks)
        B = self.table_base(grid, lam)
        wmin = self.bounds(grid, lam)[3]
        lm, delta, lm_to, delta_to = P.landmarks(grid, 2, None, B, wmin, k, seed, with_reverse=True)
        grid._alt[self.name] = P.Landmarks(lm, delta, 0, lm_to, delta_to, float(lam), grid._walk, B)

    def table_base(self, grid, lam0):
        return grid._B(lam0)


class Coverage(Objective):
    name, description = "coverage", "fewest metres below the signal threshold, then shortest"

    def run(self, grid, src, targets, astar, threshold_dbm, lam):
        return runners.coverage(grid, grid._below(threshold_dbm), src, targets, astar)

    def cost(self, grid, arr, s, threshold_dbm, lam):
        return float((step_lengths(arr, grid.cell_size) * (s[1:] < threshold_dbm)).sum())


class Paper(Objective):
    name, description = "paper", "the paper's Algorithm 1 (best-first by signal strength)"
    closed = False  # a cell's predecessor is fixed when it is discovered

    def run(self, grid, src, targets, astar, threshold_dbm, lam):
        return runners.paper(grid, src, targets)

    def cost(self, grid, arr, s, threshold_dbm, lam):
        return float(-s.min())


class Widest(Objective):
    name, description = "widest", "strongest weakest-point signal, then shortest"
    prepared = "bottleneck tree"

    def search(self, grid, s, d, src, dst, threshold_dbm, lam):
        """Two-phase exact ``widest``: best bottleneck b*, then the shortest route over cells with
        ``S >= b*``. b* comes from the bottleneck tree when prepared (:func:`kernels.bottleneck`),
        else from a priority flood stopped when ``d`` is discovered (:func:`kernels.bottleneck_flood`).
        That search starts from the bounds ``lo <= b* <= hi`` given by the (remembered) shortest
        route, a feasible path (``lo``: its weakest cell), and by the end cells (``hi = min(S[s],
        S[d])``, on every path): it never enters cells weaker than ``lo``, and is not needed at all
        when ``lo == hi``."""
        tree = grid._cache.get("bottleneck_tree")
        n1 = 0
        if tree is not None:
            b = float(K.bottleneck(*tree, grid._S(), src, dst))
        else:
            short, _ = OBJECTIVE_TABLE["shortest"].search(grid, s, d, src, dst, threshold_dbm, 0.0)
            lo = float(grid.rss_dbm[short[:, 1], short[:, 0]].min())
            hi = float(min(grid.rss_dbm[s[1], s[0]], grid.rss_dbm[d[1], d[0]]))
            b = lo
            if lo < hi:
                b, n1 = runners.bottleneck_flood(grid, src, dst, lo)
        if b == -np.inf:
            raise runners.no_route(s, d)
        return self.shortest_above(grid, s, d, b, {"settled": n1, "bottleneck_dbm": b})

    def _tree(self, grid, s, ends, src, flat, out, threshold_dbm, lam):
        """With the bottleneck tree: each end on its own; else one Prim tree (the paper's search) for
        the bottlenecks, its path to each end giving that end's b*."""
        if "bottleneck_tree" in grid._cache:
            for d, f in zip(ends, flat):
                try:
                    out[d] = self.search(grid, s, d, src, int(f), threshold_dbm, lam)
                except NoRoute:
                    pass
            return
        OBJECTIVE_TABLE["paper"]._tree(grid, s, ends, src, flat, out, threshold_dbm, lam)
        for d in list(out):
            if d == s:
                continue
            prim, info = out[d]
            b = float(grid.rss_dbm[prim[:, 1], prim[:, 0]].astype(np.float64).min())
            out[d] = self.shortest_above(grid, s, d, b, {"settled": info["settled"], "bottleneck_dbm": b,
                                                          "shared": True})

    @staticmethod
    def shortest_above(grid, s, d, bottleneck: float, info: dict):
        """The shortest route ``s -> d`` over cells with ``S >= bottleneck`` (the second phase)."""
        src, dst = grid._flat(s), grid._flat(d)
        c = grid.cell_size
        ws, n2 = runners.scalar(grid, 0, src, np.array([dst], np.int64), smin=bottleneck, heuristic=True, cs=c,
                                cd=c * SQRT2, alt=grid._alt.get("shortest"))
        if not runners.reached(ws, dst):  # cannot happen: the Prim path itself is feasible
            raise runners.no_route(s, d)
        info = dict(info, settled=info["settled"] + n2)
        return runners.path(grid, ws, src, dst), info

    def cost(self, grid, arr, s, threshold_dbm, lam):
        return float(-s.min())

    def prepare(self, grid, n_landmarks, seed, lam):
        grid._cache["bottleneck_tree"] = P.bottleneck_tree(grid)


#: ``name -> Objective``, in the order of :data:`OBJECTIVES`.
OBJECTIVE_TABLE = {o.name: o for o in (Shortest(), Paper(), InverseSignal(), Widest(), Coverage(), Balanced())}
OBJECTIVES = tuple(OBJECTIVE_TABLE)
SIGNAL_OBJECTIVES = tuple(name for name, o in OBJECTIVE_TABLE.items() if o.signal)
DESCRIPTIONS = {name: o.description for name, o in OBJECTIVE_TABLE.items()}
