"""``widest`` bottlenecks: the priority flood (:func:`bottleneck_flood`) and the Kruskal
reconstruction tree with its query (:func:`bottleneck_tree`, :func:`bottleneck`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .heap import DONE, HEAP_FULL, _pop1, _push1
from .moves import _DX, _DY


# --------------------------------------------------------------------------- widest: best bottleneck
@njit(cache=True, nogil=True)
def bottleneck_flood(walk, W, S, smin, src, dst, stamp, gen, hk, hi, stack):
    """Best bottleneck ``b* = max over paths of min S`` between ``src`` and ``dst`` (-inf if apart)
    by a priority flood: best-first growth from ``src`` stopped as soon as ``dst`` is *discovered*,
    where a discovered cell at least as strong as the current level ``m`` (the least ``S`` expanded
    so far) goes on a plain stack instead of the max-heap of ``S``, since expanding it cannot lower
    ``m``; the heap is only popped (lowering ``m``) when the stack is empty. Most cells of a large
    flood never touch the heap. Then ``b* = min(m, S[dst])``:

    - ``b* >= min(m, S[dst])``: the expanded cells are connected to ``src`` and all have ``S >= m``;
    - ``b* <= m``: whenever ``m`` is lowered to ``S[u]`` by a heap pop, the stack is empty, so every
      discovered, unexpanded cell is in the heap with ``S <= S[u]``, among them the first unexpanded
      cell of an optimal path (``dst`` itself is not yet discovered), whose ``S >= b*``; and
      ``b* <= S[dst]``.

    ``smin``: a known lower bound on ``b*`` (the weakest cell of any path found before, else -inf):
    cells weaker than it are never entered, as they could only be expanded after ``dst`` is
    discovered. Ties in ``S`` may expand in any order (unlike the paper's Algorithm 1, no path is
    read from the tree). ``stamp``: ``gen`` discovered, ``gen + 1`` expanded. ``stack``: int32 of at
    least the number of cells (each cell is pushed at most once). Returns ``(status, b, expanded)``;
    ``status`` is ``HEAP_FULL`` when the heap ``hk``/``hi`` was too small.
    """
    offs = np.empty(8, np.int64)
    for k in range(8):
        offs[k] = _DY[k] * W + _DX[k]
    closed = gen + 1
    cap = hk.shape[0]
    size = 0
    top = 1
    popped = 0
    stamp[src] = gen
    stack[0] = src
    m = S[src]
    while True:
        if top > 0:
            top -= 1
            u = np.int64(stack[top])
        elif size > 0:
            key, u, size = _pop1(hk, hi, size)
            if S[u] < m:
                m = S[u]
        else:
            break
        stamp[u] = closed
        popped += 1
        for k in range(8):
            v = u + offs[k]
            if walk[v] == 0 or stamp[v] == gen or stamp[v] == closed or S[v] < smin:
                continue
            if k >= 4 and (walk[u + _DX[k]] == 0 or walk[u + _DY[k] * W] == 0):
                continue
            if v == dst:
                return DONE, min(m, S[dst]), popped
            stamp[v] = gen
            if S[v] >= m:
                stack[top] = v
                top += 1
            else:
                if size >= cap:
                    return HEAP_FULL, m, popped
                size = _push1(hk, hi, size, -S[v], v)
    return DONE, -np.inf, popped


# --------------------------------------------------------------------------- widest bottlenecks
@njit(cache=True, nogil=True)
def _find(uf, x):
    """Union-find root with path halving."""
    while uf[x] != x:
        uf[x] = uf[uf[x]]
        x = uf[x]
    return x


@njit(cache=True, nogil=True)
def bottleneck_tree(walk, W, S, order):
    """Kruskal reconstruction tree of the vertex-weighted grid, for exact ``widest`` bottlenecks.

    Cells are switched on in ``order`` (decreasing ``S``); moves follow the movement rule on ``walk``.
    A cell with no lit neighbour starts a component (a new tree node); one next to a single component
    hangs under that component's node; one joining several creates a node above them all with weight
    ``S`` of that cell. Node ids grow with creation time and a parent is younger than its children,
    so the lowest common ancestor of two cells is found by climbing the older side (see
    :func:`bottleneck`). Returns ``(leaf_parent[cell], node_parent[node], node_weight[node])``; roots
    have parent -1. Build cost O(N alpha(N)) after the sort; memory 8 bytes per cell plus the nodes.
    """
    n = walk.shape[0]
    uf = np.arange(n).astype(np.int32)
    comp = np.full(n, -1, np.int32)  # component root -> its current tree node
    leaf = np.full(n, -1, np.int32)
    m = order.shape[0]
    npar = np.full(m, -1, np.int32)
    nw = np.empty(m, np.float64)
    lit = np.zeros(n, np.uint8)
    roots = np.empty(8, np.int64)
    nn = 0
    for v in order:
        lit[v] = 1
        nr = 0
        for k in range(8):
            u = v + _DY[k] * W + _DX[k]
            if lit[u] == 0:
                continue
            if k >= 4 and (walk[v + _DX[k]] == 0 or walk[v + _DY[k] * W] == 0):
                continue
            r = _find(uf, u)
            dup = False
            for j in range(nr):
                if roots[j] == r:
                    dup = True
            if not dup:
                roots[nr] = r
                nr += 1
        if nr == 0:
            nw[nn] = S[v]
            leaf[v] = nn
            comp[v] = nn
            nn += 1
        elif nr == 1:
            leaf[v] = comp[roots[0]]
            uf[v] = roots[0]
        else:
            x = nn
            nn += 1
            nw[x] = S[v]
            for j in range(nr):
                npar[comp[roots[j]]] = x
                uf[roots[j]] = v
            uf[v] = v
            leaf[v] = x
            comp[v] = x
    return leaf, npar[:nn].copy(), nw[:nn].copy()


@njit(cache=True, nogil=True)
def bottleneck(leaf, npar, nw, S, s, t):
    """Best bottleneck ``max over paths of min S`` between cells ``s`` and ``t`` (-inf if apart):
    ``min(S[s], S[t], weight of the lowest common ancestor)``."""
    a = leaf[s]
    b = leaf[t]
    while a != b:
        if a < b:
            a = npar[a]
            if a < 0:
                return -np.inf
        else:
            b = npar[b]
            if b < 0:
                return -np.inf
    return min(S[s], S[t], nw[a])
