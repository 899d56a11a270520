"""Compiled search kernels over the implicit 8-connected grid (numba, ``cache=True``).

No graph is ever built: a kernel walks the grid arrays directly. All arrays are *padded* and flat:
the grid of ``nx x ny`` cells gets a one-cell border of blocked cells, so the padded width is
``W = nx + 2`` and cell ``(ix, iy)`` has flat index ``p = (iy + 1) * W + (ix + 1)``; neighbours are
``p + offset`` with no bounds checks. Moves follow :mod:`ctmap.routing.geometry` (code ``k`` in
``0..7``, straight moves first); a diagonal move needs both side cells walkable (no corner cutting).

Kernels release the GIL (``nogil=True``): searches with separate workspaces run in parallel threads.
Search state lives in a caller-owned workspace that is reused across queries: ``stamp`` marks the
cells touched by the current query (``stamp == gen`` open, ``gen + 1`` closed, anything smaller
untouched), so a new query costs nothing to reset. Predecessors are stored as the move code that
entered a cell (int8). Heaps are lazy binary heaps in fixed arrays; when one would overflow the
kernel returns ``HEAP_FULL`` and the caller grows it and runs the query again.

Cost model of :func:`dijkstra` (scalar costs; ``L`` is the step length in metres):

- ``mode 0``: cost of a move = ``L`` (shortest);
- ``mode 1``: cost of a move into cell ``j`` = ``A[j]`` (inverse-signal; the step length is ignored);
- ``mode 2``: cost of a move into cell ``j`` = ``L * B[j]`` (balanced).

With ``reverse=True`` the kernel searches the reversed graph (the cost of the move ``u -> v`` uses
cell ``u``), which gives distances *to* a cell, as landmark preprocessing needs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)
HEAP_FULL = -1
DONE = 0
#: A* weighs its lower bound by ``TIE`` so that among equal ``f = g + h`` the deepest cell pops first
#: (far fewer expansions on open grids). The result can exceed the optimum by at most
#: ``(TIE - 1) * h`` (a relative 1e-11), below the float rounding of the path sums themselves; for
#: ``shortest`` it is exact, since two different grid path lengths ``c (a + b sqrt 2)`` differ by far more.
TIE = 1.0 + 1e-11
#: Stored landmark potential meaning "unreached" (another component).
LM_INF = np.uint32(0xFFFFFFFF)
LM_MAX = 0xFFFFFFFE

_DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


def move_offsets(width: int) -> np.ndarray:
    """Flat offsets of the 8 moves on a padded grid of width ``width`` (same order as MOVES)."""
    return (_DY * width + _DX).astype(np.int64)


# --------------------------------------------------------------------------- heaps
@njit(cache=True, inline="always")
def _push1(hk, hi, size, key, item):
    """Push ``(key, item)`` on a binary min-heap held in ``hk``/``hi`` of ``size`` entries."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if hk[parent] <= key:
            break
        hk[i] = hk[parent]
        hi[i] = hi[parent]
        i = parent
    hk[i] = key
    hi[i] = item
    return size + 1


@njit(cache=True, inline="always")
def _pop1(hk, hi, size):
    """Remove the minimum of the heap; returns ``(key, item, new_size)``."""
    key = hk[0]
    item = hi[0]
    size -= 1
    lk = hk[size]
    li = hi[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if hk[c] >= lk:
            break
        hk[i] = hk[c]
        hi[i] = hi[c]
        i = c
    hk[i] = lk
    hi[i] = li
    return key, item, size


@njit(cache=True, inline="always")
def _less2(a1, a2, b1, b2):
    """Lexicographic ``(a1, a2) < (b1, b2)``."""
    return a1 < b1 or (a1 == b1 and a2 < b2)


@njit(cache=True, inline="always")
def _push2(hk1, hk2, hi, size, k1, k2, item):
    """Push on a binary min-heap ordered lexicographically by ``(k1, k2)``."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if not _less2(k1, k2, hk1[parent], hk2[parent]):
            break
        hk1[i] = hk1[parent]
        hk2[i] = hk2[parent]
        hi[i] = hi[parent]
        i = parent
    hk1[i] = k1
    hk2[i] = k2
    hi[i] = item
    return size + 1


@njit(cache=True, inline="always")
def _pop2(hk1, hk2, hi, size):
    """Remove the lexicographic minimum; returns ``(item, new_size)``."""
    item = hi[0]
    size -= 1
    l1 = hk1[size]
    l2 = hk2[size]
    li = hi[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _less2(hk1[c + 1], hk2[c + 1], hk1[c], hk2[c]):
            c += 1
        if not _less2(hk1[c], hk2[c], l1, l2):
            break
        hk1[i] = hk1[c]
        hk2[i] = hk2[c]
        hi[i] = hi[c]
        i = c
    hk1[i] = l1
    hk2[i] = l2
    hi[i] = li
    return item, size


# --------------------------------------------------------------------------- heuristics
@njit(cache=True, inline="always")
def _octile(vx, vy, tx, ty, cs, cd):
    """Lower bound on the cost from cell ``(vx, vy)`` to cell ``(tx, ty)`` (padded coordinates).

    ``cs`` / ``cd`` are lower bounds on the cost of one straight / diagonal move. A path covering
    ``a = max(|dx|, |dy|)`` and ``b = min(|dx|, |dy|)`` needs ``n_s + n_d >= a`` and
    ``n_s + 2 n_d >= a + b`` moves; the least cost over those constraints is the minimum over the
    vertices of that region.
    """
    dx = abs(vx - tx)
    dy = abs(vy - ty)
    a = max(dx, dy)
    b = min(dx, dy)
    h = cd * b + cs * (a - b)
    h2 = cd * a
    if h2 < h:
        h = h2
    h3 = cs * (a + b)
    if h3 < h:
        h = h3
    return h


@njit(cache=True, inline="always")
def _heuristic(v, vx, vy, tx, ty, cs, cd, nlm, lm, delta, qt, sym, Ah, At, lm_to, delta_to, qt_to, scale):
    """Admissible, consistent lower bound on the cost ``v -> t``: octile bound and ALT landmarks.

    ``lm[v, k]`` is the quantised potential of landmark ``k`` (see :func:`quantise_landmark`): the
    distance ``d(L_k -> v)`` times ``(1 - eps_k)``, rounded *down* to a multiple of ``delta[k]``, as
    uint32 (cell-major, so the ``k`` values of one cell share a cache line; ``LM_INF`` = unreached).
    ``qt[k]`` is the target's value. Forward term: ``d(L, t) - d(L, v) <= d(v, t)``. Backward term,
    the distance *to* the landmark: ``sym == 1`` for symmetric costs (d(v -> L) = d(L -> v)),
    ``sym == 2`` for entering costs, where d(v -> L) = d(L -> v) + A[L] - A[v] (``A[L]`` cancels;
    ``Ah`` is the entering-cost field the tables were computed under, which after a live update is
    not the field searched, see ``Grid.inherit_bounds``; ``At = Ah[t]``),
    ``sym == 0``: from ``lm_to`` (distances to the landmark, from a reverse search); ``sym == 3``:
    forward term only.
    Rounding down after scaling by ``1 - eps`` with ``delta <= eps * (least move cost)`` keeps every
    term consistent: a move changes the stored potential by at most its own cost. Landmark terms are
    multiplied by ``scale`` <= 1 (a bound for a cheaper cost, e.g. ``balanced`` at a smaller lambda, or
    costs changed by a live update); the whole term is scaled, so the backward term is
    ``scale * ((q_v - q_t) delta - Ah[v] + At)``.
    """
    h = _octile(vx, vy, tx, ty, cs, cd)
    for k in range(nlm):
        qv = lm[v, k]
        if qv != LM_INF and qt[k] != LM_INF:
            diff = (np.float64(qt[k]) - np.float64(qv)) * delta[k] * scale
            if diff > h:
                h = diff
            if sym == 3:
                continue
            if sym == 0:
                rv = lm_to[v, k]
                if rv != LM_INF and qt_to[k] != LM_INF:
                    h2 = (np.float64(rv) - np.float64(qt_to[k])) * delta_to[k] * scale
                else:
                    h2 = 0.0
            else:
                h2 = -diff
                if sym == 2:
                    h2 = h2 + (At - Ah[v]) * scale
            if h2 > h:
                h = h2
    return h


@njit(cache=True, nogil=True)
def quantise_landmark(dist, stamp, closed, eps, delta, col, score, ok, first):
    """Store one landmark's distances ``dist`` (valid where ``stamp == closed``) into ``col`` as
    ``floor(dist * (1 - eps) / delta)`` (uint32, ``LM_INF`` where unreached), and fold them into the
    farthest-first ``score`` (float32 min over landmarks; ``-inf`` where ``ok == 0``)."""
    f = (1.0 - eps) / delta
    for i in range(dist.shape[0]):
        if stamp[i] == closed:
            d = dist[i]
            col[i] = np.uint32(math.floor(d * f))
        else:
            d = np.inf
            col[i] = LM_INF
        if ok[i] == 0:
            score[i] = -np.inf
        elif first or d < score[i]:
            score[i] = d


@njit(cache=True, nogil=True)
def max_closed(dist, stamp, closed):
    """Largest ``dist`` over cells with ``stamp == closed`` (0 when none)."""
    m = 0.0
    for i in range(dist.shape[0]):
        if stamp[i] == closed and dist[i] > m:
            m = dist[i]
    return m


# --------------------------------------------------------------------------- targets
@njit(cache=True, inline="always")
def _mark_targets(targets, tmark, gen):
    """``(remaining, single)``: one target is compared directly (``single``, no ``tmark`` needed, which
    may then be a 1-element dummy); several are marked in ``tmark`` with ``gen``."""
    if targets.shape[0] == 1:
        return 1, targets[0]
    remaining = 0
    for t in targets:
        if tmark[t] != gen:
            tmark[t] = gen
            remaining += 1
    return remaining, -1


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


# --------------------------------------------------------------------------- straight segments
@njit(cache=True, nogil=True)
def line_cells(x0, y0, x1, y1, out):
    """The 8-connected Bresenham line from ``(x0, y0)`` to ``(x1, y1)``, both ends included, written
    to ``out`` (int64, at least ``max(|x1 - x0|, |y1 - y0|) + 1`` rows of ``(x, y)``); returns the
    number of cells. The one segment rule of the project (:func:`ctmap.routing.geometry.bresenham`).
    """
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx = 1 if x0 < x1 else -1
    sy = 1 if y0 < y1 else -1
    err = dx + dy
    x, y = x0, y0
    out[0, 0], out[0, 1] = x, y
    n = 1
    while x != x1 or y != y1:
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x += sx
        if e2 <= dx:
            err += dx
            y += sy
        out[n, 0], out[n, 1] = x, y
        n += 1
    return n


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


# --------------------------------------------------------------------------- landmark scales
@njit(cache=True, nogil=True)
def min_ratio(a, b, walk):
    """``min(a[i] / b[i])`` over cells with ``walk[i] != 0``, and 1 when that is larger (or none is
    walkable): ``np.min(a[w] / b[w], initial=1.0)`` in one pass, without the gathered temporaries."""
    m = 1.0
    for i in range(walk.shape[0]):
        if walk[i] != 0:
            r = a[i] / b[i]
            if r < m:
                m = r
    return m


@njit(cache=True, nogil=True)
def masked_min(a, walk, initial):
    """``min(initial, min(a[i]))`` over cells with ``walk[i] != 0`` (``a[w].min(initial=...)``)."""
    m = initial
    for i in range(walk.shape[0]):
        if walk[i] != 0 and a[i] < m:
            m = a[i]
    return m


@njit(cache=True, nogil=True)
def any_greater(a, b):
    """``np.any(a > b)`` for two equal-length flat arrays, stopping at the first hit."""
    for i in range(a.shape[0]):
        if a[i] > b[i]:
            return True
    return False


# --------------------------------------------------------------------------- paths
@njit(cache=True, nogil=True)
def backtrack(pred, W, src, dst):
    """Flat padded indices of the path ``src -> dst`` read from the entering-move codes ``pred``."""
    n = 1
    p = dst
    while p != src:
        k = pred[p]
        p -= _DY[k] * W + _DX[k]
        n += 1
    out = np.empty(n, np.int64)
    p = dst
    i = n - 1
    out[i] = p
    while p != src:
        k = pred[p]
        p -= _DY[k] * W + _DX[k]
        i -= 1
        out[i] = p
    return out
