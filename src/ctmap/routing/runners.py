"""Kernel runners: one compiled search on this thread's workspace, run again with a larger heap
when the kernel reports ``HEAP_FULL``, and what a finished search answers (reached cells, paths).

Every runner reads the grid's padded layers (``grid._walk``, ``grid.W``, ``grid._S()``...) and the
workspace the thread borrowed (:meth:`ctmap.routing.workspace.WorkspacePool.borrow`); which objective
runs which kernel is the objective table's business (:mod:`ctmap.routing.objectives`).
"""

from __future__ import annotations

import numpy as np

from ..errors import NoRoute
from . import kernels as K
from .workspace import Workspace

EMPTY_LM = np.zeros((1, 0), np.uint32)
EMPTY1D = np.zeros(1, np.float64)
NO_TARGETS = np.zeros(0, np.int64)


def scalar(grid, mode: int, src: int, targets: np.ndarray, *, A=None, B=None, smin: float = -np.inf,
           heuristic: bool = False, cs: float = 0.0, cd: float = 0.0, alt=None, scale: float = 1.0,
           reverse: bool = False):
    """Run :func:`kernels.dijkstra`; returns ``(workspace, settled)`` with the search state.

    ``alt`` is a prepared :class:`ctmap.routing.prepare.Landmarks` set (None: no landmarks) whose
    terms are multiplied by ``scale``."""
    ws = grid._pool.current()
    if alt is None:
        lm, delta, sym, lm_to, delta_to, base = EMPTY_LM, EMPTY1D, 0, EMPTY_LM, EMPTY1D, None
    else:
        lm, delta, sym, lm_to, delta_to, base = alt.lm, alt.delta, alt.sym, alt.lm_to, alt.delta_to, alt.base
    Ah = base if sym == 2 else EMPTY1D
    while True:
        gen = ws.next_gen()
        status, settled = K.dijkstra(
            grid._walk, EMPTY1D if smin == -np.inf else grid._S(), smin, grid.W, mode,
            EMPTY1D if A is None else A, EMPTY1D if B is None else B, grid.cell_size,
            src, targets, reverse, 1 if heuristic else 0, cs, cd,
            lm.shape[1] if heuristic else 0, lm, delta, sym, Ah, lm_to, delta_to, scale,
            ws.dist, ws.pred, ws.stamp, ws.tmark(targets), gen, ws.hk, ws.hi)
        if status == K.DONE:
            return ws, int(settled)
        ws.grow()


def paper(grid, src: int, targets: np.ndarray):
    """Run :func:`kernels.paper_search` (Algorithm 1); returns ``(workspace, popped)``."""
    ws = grid._pool.current()
    while True:
        gen = ws.next_gen()
        status, popped = K.paper_search(grid._walk, grid.W, grid._S(), src, targets, ws.pred, ws.stamp,
                                        ws.tmark(targets), gen, ws.hk, ws.hk2, ws.hi)
        if status == K.DONE:
            return ws, int(popped)
        ws.grow()


def coverage(grid, below: np.ndarray, src: int, targets: np.ndarray, use_h: bool):
    """Run :func:`kernels.coverage_search`; returns ``(workspace, settled)``."""
    ws = grid._pool.current()
    na, nb, la, lb = ws.coverage_counts()
    while True:
        gen = ws.next_gen()
        status, settled = K.coverage_search(grid._walk, grid.W, below, src, targets, use_h, na, nb, la, lb,
                                            ws.pred, ws.stamp, ws.tmark(targets), gen, ws.hk, ws.hk2, ws.hi)
        if status == K.DONE:
            return ws, int(settled)
        ws.grow()


def bottleneck_flood(grid, src: int, dst: int, smin: float = -np.inf) -> tuple[float, int]:
    """``(b*, expanded)`` of :func:`kernels.bottleneck_flood` on this thread's workspace."""
    ws = grid._pool.current()
    while True:
        gen = ws.next_gen()
        status, b, popped = K.bottleneck_flood(grid._walk, grid.W, grid._S(), smin, src, dst, ws.stamp, gen,
                                               ws.hk, ws.hi, ws.stack())
        if status == K.DONE:
            return float(b), int(popped)
        ws.grow()


def reached(ws: Workspace, dst: int, closed: bool = True) -> bool:
    """Whether the last search in ``ws`` closed (or, ``closed=False``, discovered) the cell ``dst``."""
    return int(ws.stamp[dst]) == ws.gen + (1 if closed else 0)


def path(grid, ws: Workspace, src: int, dst: int) -> np.ndarray:
    """Cells ``(N, 2)`` of the path ``src -> dst`` (flat padded indices) read from ``ws``'s tree."""
    return grid._cells(K.backtrack(ws.pred, grid.W, src, dst))


def no_route(s, d) -> NoRoute:
    """The NoRoute error of two cells ``(ix, iy)`` no walkable route joins."""
    return NoRoute(f"no walkable route joins {tuple(map(int, s))} and {tuple(map(int, d))}",
                   start=list(map(int, s)), end=list(map(int, d)))
