"""Network mode: the six objectives on a street network, solved exactly.

A :class:`Network` is an undirected graph of straight segments between nodes (local metres), over a
:class:`ctmap.routing.Grid` that gives the signal. Every edge is cut into ``n = ceil(L / c)`` equal
pieces (``c`` the grid's cell size, so pieces are at most one cell long) and each piece takes the
signal ``S`` of the cell under its midpoint. Per piece of length ``l`` the objectives cost what a move
of the same length costs on the grid, so both modes mean the same per metre:

======================  ========================================================================
objective               cost of a piece (summed along the route unless said otherwise)
======================  ========================================================================
``shortest``            ``l``
``inverse-signal``      ``(l / c) / (S_hat + 1e-3)``: the grid pays ``1 / (S_hat + eps)`` per cell
                        entered, i.e. per cell length walked (``S_hat = P / P_max``, ``P_max`` over
                        the grid's walkable cells, as on the grid)
``balanced``            ``l * (1 + lam * g(S))`` with the grid's ``g``
``coverage``            ``l`` if ``S < T`` else 0; ties by length (lexicographic)
``widest``              maximise the smallest ``S`` of any piece, then the shortest among those
``paper``               Algorithm 1 on the nodes: best-first by the node's ``S`` from the start,
                        predecessor fixed at first discovery; its cost is ``-min S`` like ``widest``
======================  ========================================================================

Start and end snap to the nearest point of an edge (not only a node) within ``snap_radius``
metres, else :class:`ctmap.errors.NoSegment`. The snapped point splits its edge; the partial costs
of the two halves are the pieces' costs pro rata, the same function for the search and for the
networkx reference of the tests. Ties of every additive objective break by length. Avoid polygons
switch off each edge that meets them.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import shapely

from ..errors import InvalidQuery, NoRoute, NoSegment
from . import kernels as K
from .objectives import INVERSE_EPS, OBJECTIVES, check_objective, check_options, signal_span

BUCKET_M = 25.0  # side of the snapping index's buckets, metres
N_LANDMARKS = 16  # landmark nodes of the A* bounds (farthest-point choice by length)
HSCALE = 1.0 - 1e-9  # A* potentials scaled just below 1: a margin against rounding
_NO_LD = np.zeros((1, 0))
ADDITIVE = ("shortest", "inverse-signal", "balanced", "coverage")


class Snap:
    """A point on edge ``edge`` at fraction ``t`` from its first node (0..1), ``dist_m`` from the query;
    ``xy`` the point (x, y metres)."""

    __slots__ = ("edge", "t", "xy", "dist_m")

    def __init__(self, edge: int, t: float, xy: np.ndarray, dist_m: float):
        self.edge, self.t, self.xy, self.dist_m = int(edge), float(t), xy, float(dist_m)


class Network:
    """A street network over a grid: nodes ``[N, 2]`` metres, edges ``[E, 2]`` node indices.

    ``names`` / ``kinds`` are per-edge strings (street name, or '' ; the way's kind: footway,
    sidewalk, steps, ...). ``version`` stamps routes like a grid's. ``closed`` polygons (shapely; the
    twin's live obstacles) close every edge that meets them for every query.
    """

    def __init__(self, node_xy, edges, grid, *, names=None, kinds=None, ways=None, version=None, closed=None):
        self.xy = np.asarray(node_xy, np.float64).reshape(-1, 2)
        self.edges = np.asarray(edges, np.int64).reshape(-1, 2)
        if len(self.edges) == 0:
            raise InvalidQuery("a network needs at least one edge")
        if self.edges.min() < 0 or self.edges.max() >= len(self.xy):
            raise InvalidQuery("network edges refer to nodes that do not exist")
        self.grid = grid
        self.names = list(names) if names is not None else [""] * len(self.edges)
        self.kinds = list(kinds) if kinds is not None else ["way"] * len(self.edges)
        self.ways = np.asarray(ways if ways is not None else np.zeros(len(self.edges)), np.int64)
        self.version = version if version is not None else getattr(grid, "version", None)
        a, b = self.xy[self.edges[:, 0]], self.xy[self.edges[:, 1]]
        self.length = np.hypot(*(b - a).T)
        self._csr()
        self._sample()
        self._buckets()
        self._cache: dict = {}
        self._local = threading.local()  # per-thread search scratch (:meth:`_work`)
        self._xs, self._ys = np.ascontiguousarray(self.xy[:, 0]), np.ascontiguousarray(self.xy[:, 1])
        self._xy_list, self._edge_list = self.xy.tolist(), self.edges.tolist()
        self._snap_index = (self.bptr, self.bitems, self.b0x, self.b0y, self.bsize, self.nbx, self.nby,
                            self.edges, self.length, self.off, self.npieces)
        self._no_bounds = (_NO_LD, np.zeros(0), _NO_LD, np.zeros(0), 0.0, self._xs, self._ys, 0.0, 0.0, 0.0)
        self._all = np.ones(len(self.edges), bool)
        self._all = self.allowed_edges(closed)  # the edges open to every query, shared read-only

    # ------------------------------------------------------------------ construction
    def _csr(self) -> None:
        n, e = len(self.xy), len(self.edges)
        heads = np.concatenate([self.edges[:, 0], self.edges[:, 1]])
        tails = np.concatenate([self.edges[:, 1], self.edges[:, 0]])
        eid = np.concatenate([np.arange(e), np.arange(e)])
        order = np.argsort(heads, kind="stable")
        self.indptr = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(heads, minlength=n), out=self.indptr[1:])
        self.nbr = tails[order].astype(np.int64)
        self.eid = eid[order].astype(np.int64)

    def _buckets(self, size: float = BUCKET_M) -> None:
        """A uniform grid of ``size``-metre buckets listing the segments whose bounding box meets each
        (the snapping index)."""
        a, b = self.xy[self.edges[:, 0]], self.xy[self.edges[:, 1]]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        self.b0 = self.xy.min(0) - size
        nb = np.floor((self.xy.max(0) + size - self.b0) / size).astype(np.int64) + 1
        self.nbx, self.nby = int(nb[0]), int(nb[1])
        i0, i1 = ((lo - self.b0) // size).astype(np.int64), ((hi - self.b0) // size).astype(np.int64)
        items = [[] for _ in range(self.nbx * self.nby)]
        for e in range(len(self.edges)):
            for j in range(i0[e, 1], i1[e, 1] + 1):
                for i in range(i0[e, 0], i1[e, 0] + 1):
                    items[j * self.nbx + i].append(e)
        self.bptr = np.zeros(len(items) + 1, np.int64)
        np.cumsum([len(x) for x in items], out=self.bptr[1:])
        self.bitems = np.array([e for x in items for e in x], np.int64)
        self.bsize = float(size)
        self.b0x, self.b0y = float(self.b0[0]), float(self.b0[1])
        self._seg = (np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]),
                     np.ascontiguousarray(b[:, 0]), np.ascontiguousarray(b[:, 1]))

    def _sample(self) -> None:
        """Pieces of every edge: ``off`` (CSR offsets per edge), ``pcell`` (iy, ix) and ``plen`` metres."""
        c = self.grid.cell_size
        n = np.maximum(1, np.ceil(self.length / c - 1e-9)).astype(np.int64)
        self.npieces = n
        self.off = np.zeros(len(n) + 1, np.int64)
        np.cumsum(n, out=self.off[1:])
        edge = np.repeat(np.arange(len(n)), n)
        k = np.arange(self.off[-1]) - self.off[edge]
        f = (k + 0.5) / n[edge]
        a, b = self.xy[self.edges[edge, 0]], self.xy[self.edges[edge, 1]]
        mid = a + f[:, None] * (b - a)
        ix = np.clip((mid[:, 0] // c).astype(np.int64), 0, self.grid.nx - 1)
        iy = np.clip((mid[:, 1] // c).astype(np.int64), 0, self.grid.ny - 1)
        self.pcell = np.stack([iy, ix], 1)
        self.plen = self.length[edge] / n[edge]

    @classmethod
    def from_arrays(cls, arrays: dict, record: dict, grid, version=None, closed=None) -> "Network":
        """Network from a twin's stored arrays (:mod:`ctmap.twin.streets`) and its manifest record."""
        meta = arrays["street_meta"]
        names, kinds = record.get("names", []), record.get("kinds", [])
        return cls(arrays["street_nodes"], arrays["street_edges"], grid,
                   names=[names[i] if i < len(names) else "" for i in meta[:, 0]],
                   kinds=[kinds[i] if i < len(kinds) else "way" for i in meta[:, 1]],
                   ways=arrays.get("street_ways"), version=version, closed=closed)

    # ------------------------------------------------------------------ piece values
    def piece_signal(self) -> np.ndarray:
        """Signal ``S`` (dBm) of every piece."""
        if "S" not in self._cache:
            rss = self.grid.require_signal("network")
            self._cache["S"] = rss[self.pcell[:, 0], self.pcell[:, 1]].astype(np.float64)
        return self._cache["S"]

    def piece_values(self, objective: str, threshold_dbm: float = -100.0, lam: float = 1.0) -> np.ndarray:
        """The per-piece primary value of ``objective`` (see the module table); for ``widest`` and
        ``paper`` the piece's signal in dBm (a bottleneck, not a sum)."""
        key = (objective, float(threshold_dbm), float(lam))
        if key in self._cache:
            return self._cache[key]
        if len(self._cache) > 64:  # many thresholds or lambdas: start again rather than grow
            self._cache = {k: v for k, v in self._cache.items() if isinstance(k, str)}
        if objective == "shortest":
            v = self.plen.copy()
        else:
            s = self.piece_signal()
            g = self.grid
            if objective == "inverse-signal":
                smax = float(g.rss_dbm[g.walkable].max()) if g.walkable.any() else float(g.rss_dbm.max())
                v = (self.plen / g.cell_size) / (np.power(10.0, (s - smax) / 10.0) + INVERSE_EPS)
            elif objective == "balanced":
                smax, sfloor = signal_span(g.rss_dbm, g.walkable, g.floor_dbm)
                w = np.clip((smax - s) / (smax - sfloor), 0.0, 1.0) if smax > sfloor else np.zeros_like(s)
                v = self.plen * (1.0 + float(lam) * w)
            elif objective == "coverage":
                v = np.where(s < threshold_dbm, self.plen, 0.0)
            else:
                v = s
        self._cache[key] = v
        return v

    def edge_values(self, objective: str, threshold_dbm: float = -100.0, lam: float = 1.0) -> np.ndarray:
        """Per-edge weight: the sum of its pieces (the minimum signal for ``widest``/``paper``)."""
        key = ("edge", objective, float(threshold_dbm), float(lam))
        if key not in self._cache:
            v = self.piece_values(objective, threshold_dbm, lam)
            red = np.minimum if objective in ("widest", "paper") else np.add
            self._cache[key] = red.reduceat(v, self.off[:-1])
        return self._cache[key]

    def _prefix(self, vals: np.ndarray) -> np.ndarray:
        """Prefix sums of piece values (``P[i]`` = sum of pieces before ``i``), cached per array."""
        key = ("prefix", id(vals))
        if key not in self._cache:
            self._cache[key] = (vals, np.concatenate([[0.0], np.cumsum(vals)]))
        return self._cache[key][1]

    def partial(self, vals: np.ndarray, edge: int, t0: float, t1: float, bottleneck: bool) -> float:
        """The value of the stretch ``[t0, t1]`` (fractions of ``edge``, either order): the pieces'
        values pro rata (sums) or the smallest value of a piece it touches (bottlenecks)."""
        lo, hi = (t0, t1) if t0 <= t1 else (t1, t0)
        n = int(self.npieces[edge])
        o = int(self.off[edge])
        if bottleneck:
            k0, k1 = min(int(lo * n), n - 1), min(int(math.ceil(hi * n - 1e-12)) - 1, n - 1)
            return float(vals[o + k0: o + max(k0, k1) + 1].min())
        P = self._prefix(vals)

        def cum(t):
            m = min(int(t * n), n)
            out = P[o + m] - P[o]
            return out + (t * n - m) * vals[o + m] if m < n else out

        return float(cum(hi) - cum(lo))

    # ------------------------------------------------------------------ snapping
    def allowed_edges(self, avoid=None) -> np.ndarray:
        """Boolean per edge: False for an edge that meets any avoid polygon (shapely geometries)."""
        if not avoid:
            return self._all  # shared, read-only: no copy per query
        ok = self._all.copy()
        if avoid:
            segs = self._segments()
            for poly in avoid:
                ok &= ~shapely.intersects(segs, poly)
        return ok

    def _segments(self):
        if "segs" not in self._cache:
            a, b = self.xy[self.edges[:, 0]], self.xy[self.edges[:, 1]]
            self._cache["segs"] = shapely.linestrings(np.stack([a, b], 1))
        return self._cache["segs"]

    def snap(self, point, what: str, snap_radius: float, allowed: np.ndarray | None = None) -> Snap:
        """The nearest point of an (allowed) edge to ``point`` (x, y metres), or NoSegment beyond the radius."""
        p = np.asarray(point, np.float64).reshape(2)
        if not np.all(np.isfinite(p)):
            raise InvalidQuery(f"{what} must be two finite numbers (x, y metres), got {point!r}")
        ok = self._all if allowed is None else allowed
        e, t, d = K.snap_point(float(p[0]), float(p[1]), float(snap_radius), *self._seg, ok, self.bptr, self.bitems,
                               float(self.b0[0]), float(self.b0[1]), self.bsize, self.nbx, self.nby)
        if e >= 0:
            return self._snap_at(int(e), float(t), float(d))
        if not ok.any():
            raise NoRoute("every street of the network meets an avoid area; give smaller avoid areas")
        far = shapely.distance(shapely.points(p), self._segments()[ok]).min()  # the message's distance
        raise NoSegment(f"{what} ({p[0]:.1f}, {p[1]:.1f}) is {far:.1f} m from the nearest street, beyond "
                        f"the snap radius of {snap_radius:g} m; move it onto a street, widen --snap-radius, "
                        "or use --mode grid")

    # ------------------------------------------------------------------ search
    def _ends(self, sn: Snap, vals, bottleneck: bool):
        """The two nodes of a snapped point's edge with the value of the stretch to each."""
        u, v = self.edges[sn.edge]
        return (np.array([u, v], np.int64),
                np.array([self.partial(vals, sn.edge, sn.t, 0.0, bottleneck),
                          self.partial(vals, sn.edge, sn.t, 1.0, bottleneck)]),
                np.array([self.length[sn.edge] * sn.t, self.length[sn.edge] * (1.0 - sn.t)]))

    def search(self, s: Snap, d: Snap, objective: str, *, threshold_dbm=-100.0, lam=1.0, allowed=None,
               weights=None) -> tuple[list, dict]:
        """Optimal parts ``[(edge, t_from, t_to), ...]`` from snap ``s`` to snap ``d`` and search facts.

        ``weights`` overrides the per-edge primary weights of an additive objective (alternatives)."""
        allowed = self._all if allowed is None else allowed
        n = len(self.xy)
        d1, d2 = np.empty(n), np.empty(n)
        pn, pe = np.empty(n, np.int64), np.empty(n, np.int64)
        if objective == "paper":
            return self._paper(s, d, allowed, pn, pe)
        bottleneck = objective == "widest"
        vals = self.piece_values(objective, threshold_dbm, lam)
        src, s1, sl = self._ends(s, vals, bottleneck)
        tgt, t1, tl = self._ends(d, vals, bottleneck)
        info: dict = {}
        direct = None
        if s.edge == d.edge:
            direct = self.partial(vals, s.edge, s.t, d.t, bottleneck)
        if bottleneck:
            bw = self.edge_values("widest")
            best = K.maximin(self.indptr, self.nbr, self.eid, bw, allowed, src, s1, tgt, t1)
            if direct is not None and direct >= best:
                return [(s.edge, s.t, d.t)], {"bottleneck_dbm": direct, "settled": 0}
            if not np.isfinite(best):
                raise NoRoute("no route along the streets between these points")
            info["bottleneck_dbm"] = float(best)
            allowed = allowed & (bw >= best)
            keep_s, keep_t = s1 >= best, t1 >= best
            src, sl, tgt, tl = src[keep_s], sl[keep_s], tgt[keep_t], tl[keep_t]
            w1, p1, q1 = self.length, sl, tl
            w2, p2, q2 = np.zeros(len(self.edges)), np.zeros(len(sl)), np.zeros(len(tl))
        else:
            w1 = self.edge_values(objective, threshold_dbm, lam) if weights is None else weights
            p1, q1 = s1, t1
            w2, p2, q2 = self.length, sl, tl
        bt, c1, c2, settled = K.lex_dijkstra(self.indptr, self.nbr, self.eid, w1, w2, allowed, src, p1, p2,
                                             tgt, q1, q2, d1, d2, pn, pe, *self._no_bounds)
        info["settled"] = int(settled)
        if direct is not None and not bottleneck:
            dl = abs(d.t - s.t) * self.length[s.edge]
            if bt < 0 or (direct, dl) <= (c1, c2):
                return [(s.edge, s.t, d.t)], info
        if bt < 0:
            raise NoRoute("no route along the streets between these points")
        return self._parts(s, d, int(tgt[bt]), pn, pe), info

    def leg_additive(self, a, b, objective: str, *, threshold_dbm=-100.0, lam=1.0, allowed=None, weights=None,
                     snap_radius: float = 25.0):
        """One leg of an additive objective in one compiled call (snap both points, A* search): returns
        ``(parts, snap_a, snap_b, info)`` (``info["cost"]``: the leg's cost under ``weights`` if given),
        or ``None`` when a point is beyond the radius or no route exists (the caller's general path
        then raises the error that says so). Given ``weights`` (alternatives), the primary potential
        is off and only the length's straight-line bound guides the search."""
        leg = self.leg_raw(a, b, objective, threshold_dbm=threshold_dbm, lam=lam, allowed=allowed, weights=weights,
                           snap_radius=snap_radius)
        return None if leg is None else (self.leg_parts(leg), leg[0], leg[1], leg[2])

    def leg_raw(self, a, b, objective: str, *, threshold_dbm=-100.0, lam=1.0, allowed=None, weights=None,
                snap_radius: float = 25.0):
        """:meth:`leg_additive` with the route still compact: ``(snap_a, snap_b, info, chain)`` where
        ``chain`` is None for a stretch of one edge, else ``(edges, forward flags, first, last)`` for
        :meth:`leg_parts` (so a caller that may never need the parts pays nothing for them)."""
        vals, P, w1, LD, LD2, e1 = self._query_pack(objective, float(threshold_dbm), float(lam))
        if weights is not None:
            w1, LD, e1 = weights, _NO_LD, 0.0
        ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
        if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(bx) and math.isfinite(by)):
            return None
        ws = self._work()
        st, es, ts, ds, ed, td, dd, last, settled, cost, chain, fw, first = K.query_additive(
            ax, ay, bx, by, float(snap_radius), *self._seg, self._all if allowed is None else allowed,
            *self._snap_index, vals, P, w1, self.length, self.indptr, self.nbr, self.eid, *ws,
            LD, LD2, e1, self._xs, self._ys, HSCALE)
        if st in (1, 2, 4):
            return None
        return (self._snap_at(es, ts, ds), self._snap_at(ed, td, dd), {"settled": settled, "cost": cost},
                None if st == 3 else (chain, fw, first, last))

    def leg_parts(self, leg) -> list:
        """The parts of a leg from :meth:`leg_raw`."""
        sa, sb, _, chain = leg
        return [(sa.edge, sa.t, sb.t)] if chain is None else self._chain(sa, sb, int(chain[3]), chain[0], chain[1],
                                                                          int(chain[2]))

    def _query_pack(self, objective: str, threshold_dbm: float, lam: float) -> tuple:
        """What a compiled query of an additive objective needs, cached: piece values, their prefix
        sums, edge weights, landmark distances ``[N, K]`` of its cost and of the length (none when the
        length is the cost) and the least cost per metre of a piece."""
        key = ("pack", objective, threshold_dbm, lam)
        pack = self._cache.get(key)
        if pack is None:
            vals = self.piece_values(objective, threshold_dbm, lam)
            w1 = self.edge_values(objective, threshold_dbm, lam)
            LD = np.ascontiguousarray(np.stack([self._tree(w1, [m]) for m in self._landmark_nodes()], 1))
            LD2 = _NO_LD if objective == "shortest" else self._query_pack("shortest", -100.0, 1.0)[3]
            e1 = float(np.min(vals / self.plen)) if len(vals) else 0.0
            pack = self._cache[key] = (vals, self._prefix(vals), w1, LD, LD2, max(e1, 0.0))
        return pack

    def _tree(self, w1: np.ndarray, sources) -> np.ndarray:
        """Costs under ``w1`` from the nearest of ``sources`` to every node over the open edges (inf
        where unreachable): a full Dijkstra tree."""
        n = len(self.xy)
        d1, d2, pn, pe = np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n, np.int64)
        src = np.asarray(sources, np.int64)
        zero, none = np.zeros(len(src)), np.zeros(0, np.int64)
        K.lex_dijkstra(self.indptr, self.nbr, self.eid, w1, self.length, self._all, src, zero, zero,
                       none, np.zeros(0), np.zeros(0), d1, d2, pn, pe, *self._no_bounds)
        return d1

    def _landmark_nodes(self) -> list[int]:
        """``N_LANDMARKS`` nodes spread by farthest-point choice over walking distance (the first: the
        node farthest from node 0), shared by every objective's bounds."""
        if "landmarks" not in self._cache:
            picks: list[int] = []
            d = self._tree(self.length, [0])
            for _ in range(min(N_LANDMARKS, len(self.xy))):
                far = np.where(np.isfinite(d), d, -1.0)
                m = int(np.argmax(far))
                if far[m] <= 0.0:
                    break
                picks.append(m)
                d = self._tree(self.length, picks)
            self._cache["landmarks"] = picks or [0]
        return self._cache["landmarks"]

    def _snap_at(self, e: int, t: float, d: float) -> Snap:
        u, v = self._edge_list[e]
        (xu, yu), (xv, yv) = self._xy_list[u], self._xy_list[v]
        return Snap(e, t, (xu + t * (xv - xu), yu + t * (yv - yu)), d)

    def _work(self):
        """Scratch arrays of a search (costs, predecessors), one set per thread."""
        ws = getattr(self._local, "work", None)
        if ws is None:
            n = len(self.xy)
            ws = self._local.work = (np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n, np.int64))
        return ws

    def _paper(self, s: Snap, d: Snap, allowed, pn, pe):
        if s.edge == d.edge:  # the start's first expansion discovers the end directly
            return [(s.edge, s.t, d.t)], {"expanded": 1}
        rss = self.grid.require_signal("paper")
        c = self.grid.cell_size
        ix = np.clip((self.xy[:, 0] // c).astype(np.int64), 0, self.grid.nx - 1)
        iy = np.clip((self.xy[:, 1] // c).astype(np.int64), 0, self.grid.ny - 1)
        node_s = rss[iy, ix].astype(np.float64)
        src, tgt = self.edges[s.edge].copy(), self.edges[d.edge].copy()
        bt, expanded = K.best_first(self.indptr, self.nbr, self.eid, allowed, node_s, src, tgt, pn, pe)
        if bt < 0:
            raise NoRoute("no route along the streets between these points")
        return self._parts(s, d, int(tgt[bt]), pn, pe), {"expanded": int(expanded)}

    def _parts(self, s: Snap, d: Snap, last: int, pn, pe) -> list:
        return self._chain(s, d, last, *K.chain_parts(pn, pe, last, self.edges))

    def _chain(self, s: Snap, d: Snap, last: int, es, fw, first: int) -> list:
        """Parts from snap ``s`` to snap ``d`` through the edges ``es`` (walked forward where ``fw``)
        that join node ``first`` (an end of ``s``'s edge) to node ``last`` (an end of ``d``'s)."""
        t_first = 0.0 if self._edge_list[s.edge][0] == first else 1.0
        t_last = 0.0 if self._edge_list[d.edge][0] == last else 1.0
        mid = [(e, 0.0, 1.0) if f else (e, 1.0, 0.0) for e, f in zip(es.tolist(), fw.tolist())]
        return [(s.edge, s.t, t_first), *mid, (d.edge, t_last, d.t)]

    # ------------------------------------------------------------------ values of a route
    def parts_value(self, parts, objective: str, threshold_dbm=-100.0, lam=1.0) -> float:
        """The objective's cost of a route given as parts: the sum of its stretches, or ``-min S``
        over every piece it touches for ``widest`` and ``paper``."""
        bottleneck = objective in ("widest", "paper")
        vals = self.piece_values(objective, threshold_dbm, lam)
        if bottleneck:
            _, k, _ = self._piece_index(parts)
            return -float(vals[k].min())
        full, rest = [], 0.0
        for e, a, b in parts:
            if a + b == 1.0 and a * b == 0.0:  # a whole edge, either way
                full.append(e)
            elif a != b:
                rest += self.partial(vals, e, a, b, False)
        return rest + (float(self.edge_values(objective, threshold_dbm, lam)[full].sum()) if full else 0.0)

    def _piece_index(self, parts):
        """Per stretch of a piece, in walking order: part index, global piece index, metres."""
        if not parts:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        arr = np.asarray(parts, np.float64)
        e = arr[:, 0].astype(np.int64)
        lo, hi = np.minimum(arr[:, 1], arr[:, 2]), np.maximum(arr[:, 1], arr[:, 2])
        n = self.npieces[e]
        k0 = np.minimum((lo * n).astype(np.int64), n - 1)
        k1 = np.maximum(k0, np.minimum(np.ceil(hi * n - 1e-12).astype(np.int64) - 1, n - 1))
        cnt = k1 - k0 + 1
        rep = np.repeat(np.arange(len(e)), cnt)
        j = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        rev = (arr[:, 1] > arr[:, 2])[rep]
        k = np.where(rev, k1[rep] - j, k0[rep] + j)
        nn = n[rep]
        ov = (np.minimum(hi[rep], (k + 1) / nn) - np.maximum(lo[rep], k / nn)) * self.length[e[rep]]
        return rep, self.off[e[rep]] + k, np.maximum(ov, 0.0)

    def part_pieces(self, parts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Along the route, in walking order: the part index, cell ``(iy, ix)`` and length of each
        stretch of a piece (the samples of the statistics and the instructions)."""
        rep, k, ov = self._piece_index(parts)
        keep = ov > 1e-12
        return rep[keep], self.pcell[k[keep]], ov[keep]

    def parts_path(self, parts, start_xy=None, end_xy=None) -> np.ndarray:
        """The route's polyline ``[M, 2]`` metres: the snapped start, every node passed, the snapped end."""
        arr = np.asarray(parts, np.float64).reshape(-1, 3)
        e = arr[:, 0].astype(np.int64)
        A, B = self.xy[self.edges[e, 0]], self.xy[self.edges[e, 1]]
        p = A + arr[:, 1:2] * (B - A)
        q = A + arr[:, 2:3] * (B - A)
        pts = np.stack([p, q], 1).reshape(-1, 2)
        keep = np.ones(len(pts), bool)
        keep[1:] = np.hypot(*(pts[1:] - pts[:-1]).T) > 1e-9
        return pts[keep]

    def __repr__(self) -> str:
        return f"Network({len(self.xy)} nodes, {len(self.edges)} edges, {self.length.sum():.0f} m)"


def check_network_options(objective: str, threshold_dbm: float, lam: float, snap_radius: float) -> None:
    check_objective(objective)
    check_options(lam, threshold_dbm, snap_radius)


__all__ = ["Network", "Snap", "ADDITIVE", "OBJECTIVES", "check_network_options"]
