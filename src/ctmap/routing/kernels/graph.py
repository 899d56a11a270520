"""Search kernels over an explicit graph in CSR form (the street network of network mode).

The graph is undirected and stored as a CSR adjacency of directed arcs: ``indptr`` ``[n + 1]``,
``nbr`` (head node of each arc) and ``eid`` (the undirected edge the arc belongs to). Edge weights are
two float64 arrays ``w1, w2`` indexed by edge: the search minimises ``(sum w1, sum w2)``
lexicographically (``w2`` breaks ties of ``w1``: the length for every objective, so equal-cost routes
come back as the shortest of them). ``allowed[e]`` switches an edge off (avoid areas, the second
phase of ``widest``).

Queries start from several nodes at once with initial costs (the two ends of the edge the start
point snapped to, each at its partial cost along that edge) and end at several target nodes with a
final cost each (the ends of the destination's edge): the answer is the target minimising cost to it
plus its final cost. The search stops when the popped key is no smaller than the best answer, which
is exact because all weights and final costs are non-negative.

Point-to-point queries are A* searches with a consistent potential per node (:func:`_potential`):
for the primary key the larger of the landmark (ALT) bound ``max_k |LD[v, k] - LD_dest[k]|`` (``LD`` ``[N, K]``:
exact distances from a few landmark nodes on a supergraph of the query's, so triangle inequalities
bound every remaining cost) and ``e1`` times the straight-line distance to the destination point
(``e1``: the least primary cost per metre of any piece); for the length, the larger of the straight-line
distance and its own landmark bound (``LD2``, when the length is not the primary cost).
Both are scaled by ``hscale`` (1 - 1e-9, a margin against rounding; 0 switches the potentials off).
The key of a node is ``(g1 + h1, g2 + h2)``: every arc's reduced cost is non-negative in both parts,
so this is Dijkstra on reduced costs, which shifts every route's cost between the same points by the
same amount, and its answer is exactly Dijkstra's (lexicographic tie-breaks included).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .heap import _less2, _pop2, _push2


@njit(cache=True, inline="always")
def _new_heap(cap):
    """Empty arrays of a lexicographic heap with room for ``cap`` entries: keys ``hk1, hk2``, items ``hi``."""
    return np.empty(cap, np.float64), np.empty(cap, np.float64), np.empty(cap, np.int64)


@njit(cache=True, inline="always")
def _alt(v, LD, ldt, h):
    """The larger of ``h`` and the landmark bound ``max_k |LD[v, k] - ldt[k]|`` (finite terms only)."""
    for k in range(LD.shape[1]):
        a = LD[v, k]
        b = ldt[k]
        if a < np.inf and b < np.inf and abs(a - b) > h:
            h = abs(a - b)
    return h


@njit(cache=True, inline="always")
def _to_dest(LD, tgt, q):
    """Landmark distances to the destination point: through whichever end of its edge is nearer."""
    out = np.empty(LD.shape[1])
    for k in range(LD.shape[1]):
        out[k] = min(LD[tgt[0], k] + q[0], LD[tgt[1], k] + q[1])
    return out


@njit(cache=True, inline="always")
def _potential(v, LD, ldt, LD2, ldt2, e1, xs, ys, hx, hy, hscale):
    """Lower bounds ``(h1, h2)`` of the primary cost and the length from node ``v`` to the destination
    (``LD2, ldt2``: landmark bounds of the length, used when the length is not the primary cost)."""
    if hscale == 0.0:
        return 0.0, 0.0
    dx = xs[v] - hx
    dy = ys[v] - hy
    h2 = np.sqrt(dx * dx + dy * dy)
    return _alt(v, LD, ldt, e1 * h2) * hscale, _alt(v, LD2, ldt2, h2) * hscale


@njit(cache=True, nogil=True)
def lex_dijkstra(indptr, nbr, eid, w1, w2, allowed, src, src1, src2, tgt, tgt1, tgt2,
                 d1, d2, pnode, pedge, LD, ldt, LD2, ldt2, e1, xs, ys, hx, hy, hscale):
    """Lexicographic multi-source Dijkstra (A* with the potentials of :func:`_potential` when
    ``hscale > 0``); returns ``(best target index or -1, cost1, cost2, settled)``.

    ``d1, d2`` (float64 ``[n]``), ``pnode, pedge`` (int64 ``[n]``) are outputs: the costs of settled
    nodes and their predecessor node and edge (-1 for a source reached at its initial cost). With no
    targets and ``hscale = 0`` it is a full shortest-path tree.
    """
    n = len(indptr) - 1
    for i in range(n):
        d1[i] = np.inf
        d2[i] = np.inf
        pnode[i] = -1
        pedge[i] = -1
    done = np.zeros(n, np.bool_)
    p1 = np.empty(n)
    p2 = np.empty(n)
    hk1, hk2, hi = _new_heap(len(nbr) + len(src) + 1)
    size = 0
    for k in range(len(src)):
        s = src[k]
        if _less2(src1[k], src2[k], d1[s], d2[s]):
            if d1[s] == np.inf:
                p1[s], p2[s] = _potential(s, LD, ldt, LD2, ldt2, e1, xs, ys, hx, hy, hscale)
            d1[s] = src1[k]
            d2[s] = src2[k]
            size = _push2(hk1, hk2, hi, size, src1[k] + p1[s], src2[k] + p2[s], s)
    b1 = np.inf
    b2 = np.inf
    bt = -1
    settled = 0
    while size > 0:
        k1 = hk1[0]
        k2 = hk2[0]
        u, size = _pop2(hk1, hk2, hi, size)
        if done[u] or _less2(d1[u] + p1[u], d2[u] + p2[u], k1, k2):
            continue
        if not _less2(k1, k2, b1, b2):
            break
        done[u] = True
        settled += 1
        g1 = d1[u]
        g2 = d2[u]
        for t in range(len(tgt)):
            if tgt[t] == u and _less2(g1 + tgt1[t], g2 + tgt2[t], b1, b2):
                b1 = g1 + tgt1[t]
                b2 = g2 + tgt2[t]
                bt = t
        for j in range(indptr[u], indptr[u + 1]):
            e = eid[j]
            if not allowed[e]:
                continue
            v = nbr[j]
            if done[v]:
                continue
            n1 = g1 + w1[e]
            n2 = g2 + w2[e]
            if _less2(n1, n2, d1[v], d2[v]):
                if d1[v] == np.inf:
                    p1[v], p2[v] = _potential(v, LD, ldt, LD2, ldt2, e1, xs, ys, hx, hy, hscale)
                d1[v] = n1
                d2[v] = n2
                pnode[v] = u
                pedge[v] = e
                size = _push2(hk1, hk2, hi, size, n1 + p1[v], n2 + p2[v], v)
    return bt, b1, b2, settled


@njit(cache=True, nogil=True)
def best_first(indptr, nbr, eid, allowed, node_s, src, tgt, pnode, pedge):
    """The paper's Algorithm 1 on a graph: expand nodes by decreasing signal ``node_s`` from the sources,
    a node's predecessor fixed when it is first discovered; stop when a target is popped.

    Returns the index of the popped target (-1 when none is reachable) and the number expanded;
    ``pnode``/``pedge`` hold the discovery tree (-1 at the sources).
    """
    n = len(indptr) - 1
    for i in range(n):
        pnode[i] = -1
        pedge[i] = -1
    seen = np.zeros(n, np.bool_)
    hk1, hk2, hi = _new_heap(n + len(src) + 1)
    size = 0
    order = 0.0
    for k in range(len(src)):
        s = src[k]
        if not seen[s]:
            seen[s] = True
            size = _push2(hk1, hk2, hi, size, -node_s[s], order, s)
            order += 1.0
    expanded = 0
    while size > 0:
        u, size = _pop2(hk1, hk2, hi, size)
        expanded += 1
        for t in range(len(tgt)):
            if tgt[t] == u:
                return t, expanded
        for j in range(indptr[u], indptr[u + 1]):
            e = eid[j]
            v = nbr[j]
            if not allowed[e] or seen[v]:
                continue
            seen[v] = True
            pnode[v] = u
            pedge[v] = e
            size = _push2(hk1, hk2, hi, size, -node_s[v], order, v)
            order += 1.0
    return -1, expanded


@njit(cache=True, nogil=True)
def maximin(indptr, nbr, eid, bw, allowed, src, srcb, tgt, tgtb):
    """Largest bottleneck (the weakest edge value ``bw`` on the way, maximised) from the sources
    (each with its own bottleneck ``srcb``) to any target (capped by ``tgtb``); ``-inf`` if none."""
    n = len(indptr) - 1
    b = np.full(n, -np.inf)
    done = np.zeros(n, np.bool_)
    hk1, hk2, hi = _new_heap(len(nbr) + len(src) + 1)
    size = 0
    for k in range(len(src)):
        s = src[k]
        if srcb[k] > b[s]:
            b[s] = srcb[k]
            size = _push2(hk1, hk2, hi, size, -srcb[k], 0.0, s)
    best = -np.inf
    while size > 0:
        key = -hk1[0]
        u, size = _pop2(hk1, hk2, hi, size)
        if done[u] or key < b[u]:
            continue
        if key <= best:
            break
        done[u] = True
        for t in range(len(tgt)):
            if tgt[t] == u:
                best = max(best, min(key, tgtb[t]))
        for j in range(indptr[u], indptr[u + 1]):
            e = eid[j]
            v = nbr[j]
            if not allowed[e] or done[v]:
                continue
            nb = min(key, bw[e])
            if nb > b[v]:
                b[v] = nb
                size = _push2(hk1, hk2, hi, size, -nb, 0.0, v)
    return best


@njit(cache=True, nogil=True)
def snap_point(px, py, radius, ax, ay, bx, by, allowed, bptr, bitems, x0, y0, size, nbx, nby):
    """Nearest point of an allowed segment ``(ax, ay) -> (bx, by)`` to ``(px, py)`` within ``radius``,
    scanning only the buckets (square cells of ``size`` metres from ``(x0, y0)``, CSR ``bptr`` /
    ``bitems`` of the segments whose bounding box meets each) that the radius reaches.

    Returns ``(edge, t, distance)``; edge -1 when no allowed segment lies within the radius.
    """
    i0 = max(0, int((px - radius - x0) // size))
    i1 = min(nbx - 1, int((px + radius - x0) // size))
    j0 = max(0, int((py - radius - y0) // size))
    j1 = min(nby - 1, int((py + radius - y0) // size))
    best, be, bt = np.inf, -1, 0.0
    for j in range(j0, j1 + 1):
        for i in range(i0, i1 + 1):
            b = j * nbx + i
            for k in range(bptr[b], bptr[b + 1]):
                e = bitems[k]
                if not allowed[e]:
                    continue
                dx, dy = bx[e] - ax[e], by[e] - ay[e]
                L2 = dx * dx + dy * dy
                t = ((px - ax[e]) * dx + (py - ay[e]) * dy) / L2 if L2 > 0 else 0.0
                t = min(1.0, max(0.0, t))
                qx, qy = ax[e] + t * dx - px, ay[e] + t * dy - py
                d = np.sqrt(qx * qx + qy * qy)
                if d < best or (d == best and e < be):
                    best, be, bt = d, e, t
    if best > radius:
        return -1, 0.0, best
    return be, bt, best


@njit(cache=True, nogil=True)
def chain_parts(pnode, pedge, last, edges):
    """Edges and directions from the source a search started at to node ``last``: ``(edge ids,
    forward flags, first node)`` in walking order (forward: walked from ``edges[e, 0]`` to ``edges[e, 1]``)."""
    n = 0
    node = last
    while pnode[node] >= 0:
        n += 1
        node = pnode[node]
    es = np.empty(n, np.int64)
    fw = np.empty(n, np.bool_)
    node = last
    i = n - 1
    while pnode[node] >= 0:
        e = pedge[node]
        u = pnode[node]
        es[i] = e
        fw[i] = edges[e, 0] == u
        node = u
        i -= 1
    return es, fw, node


@njit(cache=True, inline="always")
def _cum(P, vals, o, n, t):
    """Value of an edge's pieces from its first node to fraction ``t`` (pro rata inside a piece)."""
    m = min(int(t * n), n)
    out = P[o + m] - P[o]
    if m < n:
        out += (t * n - m) * vals[o + m]
    return out


@njit(cache=True, nogil=True)
def query_additive(sx, sy, tx, ty, radius, ax, ay, bx, by, allowed, bptr, bitems, x0, y0, bsize, nbx, nby,
                   edges, length, off, npieces, vals, P, w1, w2, indptr, nbr, eid, d1, d2, pnode, pedge,
                   LD, LD2, e1, xs, ys, hscale):
    """One additive query end to end: snap both points, search (A* towards the destination point with
    landmark distances ``LD`` and per-metre bound ``e1``, see :func:`lex_dijkstra`), say how it ends.

    Returns ``(status, es, ts, ds, ed, td, dd, last, settled, cost, chain, forward, first)``: status 0
    routed through the graph (``last`` the target node; ``chain, forward, first`` its edges from the
    start's edge as :func:`chain_parts` gives them), 3 the direct stretch along the shared edge is
    best, 1/2 the start/end is beyond the radius, 4 no route; ``e*, t*, d*`` the snaps (edge,
    fraction, distance).
    """
    none_e = np.zeros(0, np.int64)
    none_f = np.zeros(0, np.bool_)
    es, ts, ds = snap_point(sx, sy, radius, ax, ay, bx, by, allowed, bptr, bitems, x0, y0, bsize, nbx, nby)
    if es < 0:
        return 1, es, ts, ds, -1, 0.0, 0.0, -1, 0, np.inf, none_e, none_f, -1
    ed, td, dd = snap_point(tx, ty, radius, ax, ay, bx, by, allowed, bptr, bitems, x0, y0, bsize, nbx, nby)
    if ed < 0:
        return 2, es, ts, ds, ed, td, dd, -1, 0, np.inf, none_e, none_f, -1
    src = np.empty(2, np.int64)
    tgt = np.empty(2, np.int64)
    s1 = np.empty(2)
    s2 = np.empty(2)
    q1 = np.empty(2)
    q2 = np.empty(2)
    o, n = off[es], npieces[es]
    c = _cum(P, vals, o, n, ts)
    src[0], src[1] = edges[es, 0], edges[es, 1]
    s1[0], s1[1] = c, _cum(P, vals, o, n, 1.0) - c
    s2[0], s2[1] = length[es] * ts, length[es] * (1.0 - ts)
    o, n = off[ed], npieces[ed]
    c = _cum(P, vals, o, n, td)
    tgt[0], tgt[1] = edges[ed, 0], edges[ed, 1]
    q1[0], q1[1] = c, _cum(P, vals, o, n, 1.0) - c
    q2[0], q2[1] = length[ed] * td, length[ed] * (1.0 - td)
    ldt, ldt2 = _to_dest(LD, tgt, q1), _to_dest(LD2, tgt, q2)
    hx = ax[ed] + td * (bx[ed] - ax[ed])
    hy = ay[ed] + td * (by[ed] - ay[ed])
    bt, c1, c2, settled = lex_dijkstra(indptr, nbr, eid, w1, w2, allowed, src, s1, s2, tgt, q1, q2,
                                       d1, d2, pnode, pedge, LD, ldt, LD2, ldt2, e1, xs, ys, hx, hy, hscale)
    if es == ed:
        o, n = off[es], npieces[es]
        direct = abs(_cum(P, vals, o, n, td) - _cum(P, vals, o, n, ts))
        dl = abs(td - ts) * length[es]
        if bt < 0 or direct < c1 or (direct == c1 and dl <= c2):
            return 3, es, ts, ds, ed, td, dd, -1, settled, direct, none_e, none_f, -1
    if bt < 0:
        return 4, es, ts, ds, ed, td, dd, -1, settled, np.inf, none_e, none_f, -1
    chain, forward, first = chain_parts(pnode, pedge, tgt[bt], edges)
    return 0, es, ts, ds, ed, td, dd, tgt[bt], settled, c1, chain, forward, first
