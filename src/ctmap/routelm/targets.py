"""Training targets of the route model: compact polylines of the dataset's routes, and sub-routes.

The dataset's answers are a *lossless* simplification of the oracle's cells (``rasterize_polyline``
of the waypoints gives the route back cell for cell). The inverse-signal objective ignores step
length, so in weak areas, where every cell costs about ``1 / eps``, the oracle picks among many
paths of equal cell count the one through marginally stronger cells and zig-zags; losslessly,
such a route needs a waypoint at almost every turn (about 135 waypoints for a 580 m route on the
default twin). A language model has to learn each of those turns, although none of them matters.

:func:`compact_route` replaces a route by a polyline of far fewer vertices whose rasterisation is
still a valid route with a cost within ``(1 + tol)`` of the original *under the record's own
objective*: greedily, from each kept vertex, the farthest later cell of the route is kept whose
straight (Bresenham) segment is walkable, cuts no corner, touches no cell the new route has used or
the original route still needs, stays within ``max_segment`` cells, and costs at most ``(1 + tol)``
times the stretch of the original route it replaces. Every segment obeys the bound, so the whole
route does: targets of the default ``tol = 0.005`` score at least 99.5 % coverage against the
oracle. Only additive objectives are compacted (``inverse-signal``, ``shortest``, ``balanced``);
others keep the dataset's lossless waypoints.

:func:`training_routes` adds *sub-routes* of every training route (and the reversed route) as
extra examples. This uses no information beyond the training routes: for an objective that sums a
cost of entering each cell (``inverse-signal``) or of each step (``shortest``, ``balanced``), every
stretch of an optimal route is itself optimal between its two ends, and a reversed optimal route is
optimal for the reversed query (all routes between two cells share those two cells, so reversal
changes every route's cost by the same constant for ``inverse-signal``, and by nothing for the
symmetric step costs).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import NoRoute
from ..routing.kernels import line_cells
from ..routing.objectives import balanced_factors

COMPACT_OBJECTIVES = ("inverse-signal", "shortest", "balanced")
_SQRT2 = float(np.sqrt(2.0))


@njit(cache=True)
def _segment_cost(walk, used, orig, cell_cost, step_mode, line, n, j_last, stamp):
    """Cost of the segment ``line[:n]`` (its first cell excluded), or -1 if it is not allowed.

    Not allowed: a blocked cell, a corner cut, a cell of the new route (``used == stamp``), a cell
    the original route visits after index ``j_last``. ``step_mode`` 0: cost of entering the cell;
    1: step length x cell factor.
    """
    total = 0.0
    for k in range(1, n):
        px, py, x, y = line[k - 1, 0], line[k - 1, 1], line[k, 0], line[k, 1]
        if not walk[y, x] or used[y, x] == stamp or orig[y, x] > j_last:
            return -1.0
        diag = x != px and y != py
        if diag and not (walk[py, x] and walk[y, px]):
            return -1.0
        if step_mode == 0:
            total += cell_cost[y, x]
        else:
            total += (1.4142135623730951 if diag else 1.0) * cell_cost[y, x]
    return total


@njit(cache=True)
def _compact(cells, walk, used, orig, cell_cost, step_mode, stamp, tol, max_segment):
    """Indices of the kept vertices of ``cells`` (see :func:`compact_route`)."""
    n = cells.shape[0]
    cum = np.zeros(n)
    for k in range(n):
        orig[cells[k, 1], cells[k, 0]] = k
        if k > 0:
            x, y = cells[k, 0], cells[k, 1]
            if step_mode == 0:
                cum[k] = cum[k - 1] + cell_cost[y, x]
            else:
                diag = x != cells[k - 1, 0] and y != cells[k - 1, 1]
                cum[k] = cum[k - 1] + (1.4142135623730951 if diag else 1.0) * cell_cost[y, x]
    keep = np.empty(n, np.int64)
    line = np.empty((int(max_segment) + 2, 2), np.int64)
    m = 0
    keep[m] = 0
    m += 1
    used[cells[0, 1], cells[0, 0]] = stamp
    i = 0
    reach = int(3 * max_segment) + 2
    while i < n - 1:
        best = i + 1  # the route's own step is always allowed
        x0, y0 = cells[i, 0], cells[i, 1]
        for j in range(i + 2, min(n, i + reach)):
            x1, y1 = cells[j, 0], cells[j, 1]
            if (x1 - x0) ** 2 + (y1 - y0) ** 2 > max_segment * max_segment + 1e-9:
                continue
            nl = line_cells(x0, y0, x1, y1, line)
            c = _segment_cost(walk, used, orig, cell_cost, step_mode, line, nl, j, stamp)
            if c >= 0.0 and c <= (1.0 + tol) * (cum[j] - cum[i]) + 1e-12:
                best = j
        nl = line_cells(x0, y0, cells[best, 0], cells[best, 1], line)
        for k in range(nl):
            used[line[k, 1], line[k, 0]] = stamp
        keep[m] = best
        m += 1
        i = best
    for k in range(n):
        orig[cells[k, 1], cells[k, 0]] = -1
    return keep[:m]


class Compactor:
    """Compacts routes of one grid under one objective (scratch grids reused between routes).

    grid : the routing :class:`~ctmap.routing.grid.Grid`; objective : the routes' objective;
    tol : allowed relative cost increase per segment (so per route); max_segment : longest segment
    (Euclidean, cells), e.g. the dataset's waypoint spacing so the targets pass the harness's jump
    check; lam : balanced's lambda.
    """

    def __init__(self, grid, objective: str, tol: float = 0.005, max_segment: float = 10.0, lam: float = 1.0):
        self.walk = np.ascontiguousarray(grid.walkable, dtype=np.bool_)
        self.objective = objective
        self.active = objective in COMPACT_OBJECTIVES
        if objective == "inverse-signal":
            self.cost, self.mode = np.ascontiguousarray(grid.layer_inverse(), np.float64), 0
        elif objective == "balanced":
            self.cost, self.mode = np.ascontiguousarray(balanced_factors(grid.layer_weakness(), lam)), 1
        else:
            self.cost, self.mode = np.ones(self.walk.shape, np.float64), 1
        self.tol, self.max_segment = float(tol), max(float(max_segment), _SQRT2)
        self.used = np.zeros(self.walk.shape, np.int64)
        self.orig = np.full(self.walk.shape, -1, np.int64)
        self._stamp = 0

    def __call__(self, cells) -> np.ndarray:
        """Waypoints (``M x 2``) of the compact polyline of ``cells`` (a valid route of this grid)."""
        cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 2)
        if len(cells) <= 2 or not self.active:
            return cells.copy()
        self._stamp += 1
        keep = _compact(cells, self.walk, self.used, self.orig, self.cost, self.mode, self._stamp, self.tol,
                        self.max_segment)
        return cells[keep]


def compact_route(grid, cells, objective: str, tol: float = 0.005, max_segment: float = 10.0) -> np.ndarray:
    """Compact polyline of one route (see the module docstring); ``rasterize_polyline`` of it is valid."""
    return Compactor(grid, objective, tol, max_segment)(cells)


def training_routes(cells, n_sub: int, rng: np.random.Generator, *, reverse: bool = True,
                    min_cells: int = 20) -> list[np.ndarray]:
    """The route itself, its reversal, and ``n_sub`` random stretches (each >= ``min_cells`` cells).

    Stretches start and end at random cells of the route (or of its reversal, alternately); all are
    optimal for their own ends when the route is (module docstring).
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    out = [cells]
    if reverse:
        out.append(cells[::-1].copy())
    n = len(cells)
    if n > min_cells + 1:
        for k in range(n_sub):
            a = int(rng.integers(0, n - min_cells))
            b = int(rng.integers(a + min_cells, n))
            part = cells[a:b + 1]
            out.append(part[::-1].copy() if reverse and k % 2 else part)
    return out


def recovery_routes(grid, cells, n: int, rng: np.random.Generator, objective: str, *, lam: float = 1.0,
                    max_offset: float = 60.0, horizon: int = 150, tries: int = 20) -> list[tuple[np.ndarray, tuple]]:
    """Expert routes back from cells *off* a training route: ``(cells, goal)`` pairs.

    A model that imitates only optimal routes never sees a state off them, so its first slip at
    generation puts it where it has no data (the compounding error of behaviour cloning). Following
    the data-augmentation form of DAgger (noise injected around the expert's path), each of the
    ``n`` examples starts at a cell ``p`` at a uniform distance in ``[2, max_offset]`` cells, in a
    uniform direction, from a uniform cell of the route, and follows the exact planner's route under
    the record's own ``objective`` from ``p`` to the route's end (even ``k``) or to its start (odd
    ``k``: the reversed query). Only the first ``horizon`` cells are kept (the answer then stops
    short of ``goal``); a prefix of an optimal route is optimal between its own ends.
    Points that are blocked, outside the map or cut off from the destination are redrawn (at most
    ``tries`` times per example).
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    ny, nx = grid.walkable.shape
    out: list[tuple[np.ndarray, tuple]] = []
    for k in range(n):
        goal = tuple(int(v) for v in (cells[-1] if k % 2 == 0 else cells[0]))
        for _ in range(tries):
            c = cells[int(rng.integers(0, len(cells)))]
            r, a = rng.uniform(2.0, max_offset), rng.uniform(0.0, 2 * np.pi)
            p = (int(round(c[0] + r * np.cos(a))), int(round(c[1] + r * np.sin(a))))
            if not (0 <= p[0] < nx and 0 <= p[1] < ny) or not grid.walkable[p[1], p[0]] or p == goal:
                continue
            try:
                route = np.asarray(grid.route_cells(p, goal, objective, lam=lam).cells, dtype=np.int64)
            except NoRoute:
                continue
            out.append((route[:horizon], goal))
            break
    return out
