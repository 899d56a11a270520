"""Per-grid preparation and what a live update inherits: ALT landmark tables, the bottleneck tree,
and how far tables of an earlier grid still bound this grid's costs.

Owns :class:`Landmarks` (one prepared table set), :class:`Tables` (a grid's tables, with their lock),
the farthest-first landmark searches (:func:`landmarks`), the ``widest`` bottleneck tree
(:func:`bottleneck_tree`), the landmark scales (:func:`bound_scale`) and the inheritance of a live
update (:func:`inherit`, :func:`inherit_bounds`). Which objective prepares what is said by the
objective table (:mod:`ctmap.routing.objectives`); :meth:`ctmap.routing.Grid.prepare` runs it.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np

from . import kernels as K
from . import runners


class Landmarks(NamedTuple):
    """One prepared ALT landmark set (see :meth:`Grid.prepare` and :func:`kernels.bounds._heuristic`).

    ``lm``/``delta``: quantised distances from the landmarks; ``sym``: how the backward term is
    formed; ``lm_to``/``delta_to``: distances to the landmarks (``sym == 0``); ``lam0``: the weight of
    ``balanced`` they were computed at. ``walk`` (padded mask) and ``base`` (padded per-cell cost field:
    entering costs ``A`` for inverse-signal, factors ``1 + lam0 g`` for balanced, None for shortest)
    record the graph the tables were computed on, so that a later grid can prove how far they still
    bound its own costs (:func:`inherit_bounds`).
    """

    lm: np.ndarray
    delta: np.ndarray
    sym: int
    lm_to: np.ndarray
    delta_to: np.ndarray
    lam0: float
    walk: np.ndarray | None
    base: np.ndarray | None


class Tables(dict):
    """A grid's prepared landmark tables, ``objective -> Landmarks``; ``lock`` is held while tables are
    made or taken over. A table whose ``walk`` is not the grid's own came from an earlier grid."""

    def __init__(self):
        super().__init__()
        self.lock = threading.RLock()


def shrink(ratio: float) -> float:
    """A landmark scale from a cost ratio: 1 when costs did not fall, else the ratio less a relative
    1e-12 (so that rounding in the ratio itself can never make the scaled bound exceed a true cost)."""
    return 1.0 if ratio >= 1.0 else ratio * (1.0 - 1e-12)


# ------------------------------------------------------------------ landmark scales
def own(grid, alt: Landmarks) -> bool:
    """Whether landmark tables were computed on ``grid`` (else inherited from an earlier one)."""
    return alt.walk is grid._walk


def inverse_scale(grid, alt: Landmarks | None) -> float:
    """Factor on the ``inverse-signal`` landmark terms (see :func:`inherit_bounds`): 1 for tables
    of this grid, else ``alpha = min(A / A0)`` over walkable cells, shrunk by a relative 1e-12."""
    if alt is None or own(grid, alt):
        return 1.0
    return grid._cache.per_table("inverse_scale", alt,
                                 lambda: shrink(float(K.min_ratio(grid._A(), alt.base, grid._walk))))


def balanced_scale(grid, lam: float, alt: Landmarks | None = None) -> float:
    """Factor on the ``balanced`` landmark terms at weight ``lam``.

    The tables bound path costs under per-metre factors ``base = 1 + lam0 g0``. Every move of this
    grid costs ``L B[j]`` with ``B = 1 + lam g``; with ``beta = min_j B[j] / base[j]`` over walkable
    cells each move, hence each path, costs at least ``beta`` times its cost under ``base``, so
    ``beta`` times the old bounds (both ALT terms) is admissible and consistent here. Tables of this
    grid (``g0 = g``) need no pass over the cells: ``beta >= min(1, (1 + lam) / (1 + lam0))``
    since ``g`` lies in [0, 1]. Tables inherited from an earlier grid (another signal map) take the
    exact per-cell minimum, cached per ``lam``."""
    alt = grid._alt.get("balanced") if alt is None else alt
    if alt is None:
        return 1.0
    if own(grid, alt):
        return min(1.0, (1.0 + lam) / (1.0 + alt.lam0))
    return grid._cache.per_table(("balanced_scale", float(lam)), alt,
                                 lambda: shrink(float(K.min_ratio(grid._B(lam), alt.base, grid._walk))))


def bound_scale(grid, objective: str, lam: float | None = None) -> float:
    """The factor (<= 1) on ``objective``'s landmark terms on ``grid`` (for ``balanced`` at weight
    ``lam``, by default the weight its tables were computed at): 1 for ``shortest`` and for tables
    computed here (``balanced`` at that weight); for inherited tables the exact per-cell ratio of
    :func:`inherit_bounds`, computed once per table (and lambda) on first use."""
    alt = grid._alt.get(objective)
    if objective == "inverse-signal":
        return inverse_scale(grid, alt)
    if objective == "balanced":
        return balanced_scale(grid, float(alt.lam0 if lam is None and alt is not None else lam or 0.0), alt)
    return 1.0


# ------------------------------------------------------------------ preprocessing
def bottleneck_tree(grid):
    """The ``widest`` bottleneck tree of ``grid`` (:func:`kernels.bottleneck_tree`)."""
    S = grid._S()
    cells = np.flatnonzero(grid._walk)
    order = cells[np.argsort(-S[cells], kind="stable")]
    return K.bottleneck_tree(grid._walk, grid.W, S, order)


def _random_walkable(grid, rng, ok=None) -> int:
    """A random walkable padded index (in ``ok`` cells when given), by rejection sampling."""
    for _ in range(100000):
        i = int(rng.integers(0, grid._walk.shape[0]))
        if grid._walk[i] and (ok is None or ok[i]):
            return i
    return int(np.flatnonzero(grid._walk if ok is None else ok)[0])


def landmarks(grid, mode: int, A, B, wmin: float, k: int, seed: int, with_reverse: bool = False):
    """``(lm, delta)``: ``(n_padded, k)`` uint32 potentials of ``k`` farthest-first landmarks under the
    cost ``mode`` of :func:`kernels.dijkstra` (``wmin``: the least move cost), and with
    ``with_reverse`` also ``(lm_to, delta_to)`` of distances *to* them (reverse searches)."""
    n = grid._walk.shape[0]
    if not grid._walk.any() or k <= 0:
        empty = (np.zeros((n, 0), np.uint32), np.zeros(0))
        return empty * 2 if with_reverse else empty
    rng = np.random.default_rng(seed)
    start = _random_walkable(grid, rng)
    if grid.nx * grid.ny <= 8_000_000:  # start in the largest component
        start = _random_walkable(grid, rng, grid._pad(grid.main_component, bool, False))
    ws, _ = runners.scalar(grid, mode, start, runners.NO_TARGETS, A=A, B=B)
    ok = (ws.stamp == ws.gen + 1).astype(np.uint8)  # the start's component
    with np.errstate(over="ignore", invalid="ignore"):  # cells off the tree hold stale values,
        score = ws.dist.astype(np.float32)           # overwritten next (no warning on stderr)
    score[ok == 0] = -np.inf
    lm, delta = np.empty((n, k), np.uint32), np.empty(k, np.float64)
    lm_to, delta_to = (np.empty((n, k), np.uint32), np.empty(k, np.float64)) if with_reverse else (None, None)
    spare = np.empty(n, np.float32)
    for i in range(k):
        src = int(np.argmax(score))
        ws, _ = runners.scalar(grid, mode, src, runners.NO_TARGETS, A=A, B=B)
        delta[i] = _quantise(ws, wmin, lm[:, i], score, ok, i == 0)
        if with_reverse:
            ws, _ = runners.scalar(grid, mode, src, runners.NO_TARGETS, A=A, B=B, reverse=True)
            delta_to[i] = _quantise(ws, wmin, lm_to[:, i], spare, ok, True)
    return (lm, delta, lm_to, delta_to) if with_reverse else (lm, delta)


def _quantise(ws, wmin: float, col: np.ndarray, score: np.ndarray, ok: np.ndarray, first: bool) -> float:
    """Store the finished search in ``ws`` as one landmark column; returns its step ``delta``."""
    closed = ws.gen + 1
    dmax = K.max_closed(ws.dist, ws.stamp, closed)
    eps = max(1e-12, 2.0 * dmax / (K.LM_MAX * wmin))
    K.quantise_landmark(ws.dist, ws.stamp, closed, eps, eps * wmin, col, score, ok, first)
    return eps * wmin


# ------------------------------------------------------------------ live updates
def inherit(grid, old) -> tuple[str, ...]:
    """Take over what a live update left valid from ``old``, the grid of the previous version.

    Search scratch space (:meth:`ctmap.routing.workspace.WorkspacePool.adopt`), layers that depend
    on the walkable mask alone when it is unchanged (:func:`_inherit_mask_layers`) and prepared
    landmark tables where they provably stay admissible (:func:`inherit_tables`). Nothing of size
    ``n`` is computed here: each table's scale (and the cost layer it needs) is computed on first use,
    by the first route of that objective (:func:`bound_scale`). Returns the objectives whose tables
    were taken.
    """
    if old is grid or old.shape != grid.shape or old.cell_size != grid.cell_size:
        return ()
    grid._pool.adopt(old._pool)
    out = inherit_tables(grid, old)
    _inherit_mask_layers(grid, old)
    return out


def _inherit_mask_layers(grid, old) -> None:
    """When the walkable mask is identical (a power or on/off event), reuse what depends on it
    alone: component labels, the main component, and the remembered shortest routes. A shortest
    search is a deterministic function of the mask and the ``shortest`` landmark tables, so when
    those tables are the same object too, each remembered route is exactly what the search
    would return here (ties included)."""
    if not np.array_equal(grid._walk, old._walk):
        return
    with grid._alt.lock, old._alt.lock:
        for key in ("labels", "main_component"):
            if key in old._cache and key not in grid._cache:
                grid._cache[key] = old._cache[key]
        if grid._alt.get("shortest") is old._alt.get("shortest") and not grid._short_routes:
            grid._short_routes = dict(old._short_routes)


def inherit_bounds(grid, old) -> dict:
    """Reuse ``old``'s prepared landmark bounds after a live update, where that stays exact.

    Each table records the mask and cost field it was computed on (:class:`Landmarks`), possibly
    several versions back. Valid only when no cell of this grid is walkable that was not walkable
    there (a new cell could shorten distances); fewer cells and moves never make a path cheaper,
    and every move of this grid is a move of that graph. ``shortest`` tables carry over unchanged.
    ``inverse-signal`` tables were computed under entering costs ``A0``; with ``alpha = min(A / A0)``
    over walkable cells every path here costs at least ``alpha`` times its cost under ``A0``, so
    ``alpha`` times both old ALT terms (the backward one formed with ``A0``, ``sym 2``) is still
    admissible and consistent (a consistent bound for ``A0`` scaled by ``alpha`` gains at most
    ``alpha A0[j] <= A[j]`` per move). ``balanced`` likewise with a per-lambda factor
    (:func:`balanced_scale`). Scales are always relative to the table's own field, never chained,
    so a change that is undone (a BS off, then on) gets its bounds back at full strength.
    Returns ``{objective: scale}`` of what was inherited (empty when nothing could be); the scales are
    computed here, whereas :func:`inherit` leaves them to the first route that needs them.
    """
    if old is grid or old.shape != grid.shape or old.cell_size != grid.cell_size:
        return {}
    return {obj: bound_scale(grid, obj) for obj in inherit_tables(grid, old)}


def inherit_tables(grid, old) -> tuple[str, ...]:
    """Adopt ``old``'s landmark tables where no cell became walkable since they were computed
    (see :func:`inherit_bounds`); returns the objectives taken. No scale is computed here."""
    out = []
    with grid._alt.lock:
        for obj, alt in old._alt.items():
            if obj in grid._alt or (obj != "shortest" and grid.rss_dbm is None):
                continue
            if alt.walk is not grid._walk and K.any_greater(grid._walk, alt.walk):
                continue
            grid._alt[obj] = alt
            out.append(obj)
    return tuple(out)
