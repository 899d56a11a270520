"""The search kernels: scalar Dijkstra / A* (:func:`dijkstra`), Algorithm 1 of the paper
(:func:`paper_search`) and the lexicographic ``coverage`` search (:func:`coverage_search`).

Cost model of :func:`dijkstra` (scalar costs; ``L`` is the step length in metres):

- ``mode 0``: cost of a move = ``L`` (shortest);
- ``mode 1``: cost of a move into cell ``j`` = ``A[j]`` (inverse-signal; the step length is ignored);
- ``mode 2``: cost of a move into cell ``j`` = ``L * B[j]`` (balanced).

With ``reverse=True`` the kernel searches the reversed graph (the cost of the move ``u -> v`` uses
cell ``u``), which gives distances *to* a cell, as landmark preprocessing needs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .bounds import LM_INF, TIE, _heuristic, _octile
from .heap import DONE, HEAP_FULL, _less2, _mark_targets, _pop1, _pop2, _push1, _push2
from .moves import SQRT2, _DX, _DY


# --------------------------------------------------------------------------- scalar Dijkstra / A*
@njit(cache=True, nogil=True)
def dijkstra(walk, S, smin, W, mode, A, B, cell, src, targets, reverse,
             hmode, cs, cd, nlm, lm, delta, sym, Ah, lm_to, delta_to, scale,
             dist, pred, stamp, tmark, gen, hk, hi):
    """Dijkstra (``hmode = 0``) or A* (``hmode = 1``, one target) from ``src`` on the padded grid.

    When ``smin > -inf`` only cells with ``S >= smin`` may be entered (the second phase of ``widest``;
    corner cutting is still judged on ``walk``: a diagonal step between two strong cells past a weak
    but walkable side cell is allowed, the side cell is not visited).
    Stops when every cell of ``targets`` is closed (all reachable cells when ``targets`` is empty).
    Writes ``dist`` (cost from ``src``), ``pred`` (entering move code) and ``stamp`` for the touched
    cells. Returns ``(status, settled)``: ``status`` is ``DONE`` or ``HEAP_FULL``; ``settled`` counts
    closed cells. Exact for the cost ``mode`` (see module docstring); A* uses :func:`_heuristic`.
    """
    offs = np.empty(8, np.int64)
    lens = np.empty(8, np.float64)
    for k in range(8):
        offs[k] = _DY[k] * W + _DX[k]
        lens[k] = cell * (SQRT2 if k >= 4 else 1.0)
    closed = gen + 1
    use_smin = smin > -np.inf
    remaining, single = _mark_targets(targets, tmark, gen)
    tx = 0
    ty = 0
    qt = np.empty(nlm, np.uint32)
    qt_to = np.empty(nlm, np.uint32)
    At = 0.0
    if hmode == 1:
        t0 = targets[0]
        tx = t0 % W
        ty = t0 // W
        for k in range(nlm):
            qt[k] = lm[t0, k]
            qt_to[k] = lm_to[t0, k] if sym == 0 else LM_INF
        if sym == 2:
            At = Ah[t0]
    cap = hk.shape[0]
    size = 0
    settled = 0
    dist[src] = 0.0
    stamp[src] = gen
    h0 = 0.0
    if hmode == 1:
        h0 = _heuristic(src, src % W, src // W, tx, ty, cs, cd, nlm, lm, delta, qt, sym, Ah, At, lm_to, delta_to,
                        qt_to, scale)
    size = _push1(hk, hi, size, h0, src)
    while size > 0:
        f, u, size = _pop1(hk, hi, size)
        if stamp[u] == closed:
            continue
        stamp[u] = closed
        settled += 1
        if (u == single) if single >= 0 else (remaining > 0 and tmark[u] == gen):
            remaining -= 1
            if remaining == 0:
                break
        g = dist[u]
        ux = u % W
        uy = u // W
        for k in range(8):
            v = u + offs[k]
            if walk[v] == 0 or stamp[v] == closed:
                continue
            if use_smin and S[v] < smin:
                continue
            if k >= 4 and (walk[u + _DX[k]] == 0 or walk[u + _DY[k] * W] == 0):
                continue
            c = v if not reverse else u
            if mode == 0:
                w = lens[k]
            elif mode == 1:
                w = A[c]
            else:
                w = lens[k] * B[c]
            ng = g + w
            if stamp[v] != gen or ng < dist[v]:
                if size >= cap:
                    return HEAP_FULL, settled
                dist[v] = ng
                pred[v] = k
                stamp[v] = gen
                hv = 0.0
                if hmode == 1:
                    hv = TIE * _heuristic(v, ux + _DX[k], uy + _DY[k], tx, ty, cs, cd, nlm, lm, delta, qt, sym,
                                          Ah, At, lm_to, delta_to, qt_to, scale)
                size = _push1(hk, hi, size, ng + hv, v)
    return DONE, settled


# --------------------------------------------------------------------------- Algorithm 1 of the paper
@njit(cache=True, nogil=True)
def paper_search(walk, W, S, src, targets, pred, stamp, tmark, gen, hk1, hk2, hi):
    """Algorithm 1 of the CTMap paper, verbatim, on the padded grid.

    Best-first by signal: the heap holds ``(-S(v), v)`` and pops the largest ``S`` (ties: smaller flat
    index, i.e. the row-major order ``(iy, ix)``); a cell's predecessor is fixed when it is first
    discovered (the paper's test ``S(v) > V[v]`` can never hold again since ``V[v] = S(v)``); the
    search stops when every target has been popped. The tree is Prim's maximum-spanning tree of the
    vertex-weighted graph, so each tree path maximises the weakest ``S`` on the way.
    Returns ``(status, popped)``; ``stamp == gen`` marks discovered cells.
    """
    offs = np.empty(8, np.int64)
    for k in range(8):
        offs[k] = _DY[k] * W + _DX[k]
    remaining, single = _mark_targets(targets, tmark, gen)
    cap = hk1.shape[0]
    size = 0
    popped = 0
    stamp[src] = gen
    size = _push2(hk1, hk2, hi, size, -S[src], float(src), src)
    while size > 0:
        u, size = _pop2(hk1, hk2, hi, size)
        popped += 1
        if (u == single) if single >= 0 else (remaining > 0 and tmark[u] == gen):
            remaining -= 1
            if remaining == 0:
                break
        for k in range(8):
            v = u + offs[k]
            if walk[v] == 0 or stamp[v] == gen:
                continue
            if k >= 4 and (walk[u + _DX[k]] == 0 or walk[u + _DY[k] * W] == 0):
                continue
            if size >= cap:
                return HEAP_FULL, popped
            stamp[v] = gen
            pred[v] = k
            size = _push2(hk1, hk2, hi, size, -S[v], float(v), v)
    return DONE, popped


# --------------------------------------------------------------------------- lexicographic coverage
@njit(cache=True, nogil=True)
def coverage_search(walk, W, below, src, targets, use_h, na, nb, la, lb, pred, stamp, tmark, gen,
                    hk1, hk2, hi):
    """Lexicographic Dijkstra/A* for ``coverage``: minimise (metres below threshold, then length).

    A move of length ``L`` into cell ``j`` costs ``(L * below[j], L)``. Costs are kept *exactly* as
    integer counts per cell: ``na``/``nb`` = straight/diagonal moves into below-threshold cells,
    ``la``/``lb`` = straight/diagonal moves overall, so the primary key ``na + nb * sqrt(2)`` is the
    same float for equal counts however the path was reached (ties are real ties). Keys are in cell
    units (times the cell size = metres). ``use_h`` adds ``(0, octile)``, a consistent lexicographic
    bound, for one target. Returns ``(status, settled)``.
    """
    offs = np.empty(8, np.int64)
    for k in range(8):
        offs[k] = _DY[k] * W + _DX[k]
    closed = gen + 1
    remaining, single = _mark_targets(targets, tmark, gen)
    t0 = targets[0] if targets.shape[0] > 0 else 0
    tx = t0 % W
    ty = t0 // W
    cap = hk1.shape[0]
    size = 0
    settled = 0
    na[src] = 0
    nb[src] = 0
    la[src] = 0
    lb[src] = 0
    stamp[src] = gen
    h0 = _octile(src % W, src // W, tx, ty, 1.0, SQRT2) if use_h else 0.0
    size = _push2(hk1, hk2, hi, size, 0.0, h0, src)
    while size > 0:
        u, size = _pop2(hk1, hk2, hi, size)
        if stamp[u] == closed:
            continue
        stamp[u] = closed
        settled += 1
        if (u == single) if single >= 0 else (remaining > 0 and tmark[u] == gen):
            remaining -= 1
            if remaining == 0:
                break
        ux = u % W
        uy = u // W
        for k in range(8):
            v = u + offs[k]
            if walk[v] == 0 or stamp[v] == closed:
                continue
            if k >= 4 and (walk[u + _DX[k]] == 0 or walk[u + _DY[k] * W] == 0):
                continue
            diag = k >= 4
            bel = below[v] != 0
            nna = na[u] + (1 if (bel and not diag) else 0)
            nnb = nb[u] + (1 if (bel and diag) else 0)
            nla = la[u] + (0 if diag else 1)
            nlb = lb[u] + (1 if diag else 0)
            k1 = nna + nnb * SQRT2
            k2 = nla + nlb * SQRT2
            if stamp[v] == gen:
                o1 = na[v] + nb[v] * SQRT2
                o2 = la[v] + lb[v] * SQRT2
                if not _less2(k1, k2, o1, o2):
                    continue
            if size >= cap:
                return HEAP_FULL, settled
            na[v] = nna
            nb[v] = nnb
            la[v] = nla
            lb[v] = nlb
            pred[v] = k
            stamp[v] = gen
            hv = _octile(ux + _DX[k], uy + _DY[k], tx, ty, 1.0, SQRT2) if use_h else 0.0
            size = _push2(hk1, hk2, hi, size, k1, k2 + hv, v)
    return DONE, settled
