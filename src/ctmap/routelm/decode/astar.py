"""Constrained decoding by the model's most likely route, found exactly (``search="astar"``).

:func:`decode_most_likely`: A* over cells with edge costs ``-log p(move | waypoint)`` of a model
trained with Markov attention and read in context ``step`` (each cell read once, by
:func:`read_cells`), the greedy passes of :data:`ASTAR_PASSES` first; :func:`astar_texts` is the strategy.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

from ...errors import InvalidQuery
from ...routing.geometry import rasterize_polyline
from ...semantic.routetext import simplify_route
from .beam import draw_texts
from .loading import RouteModel
from .options import ASTAR_PASSES, DecodeOptions, Query
from .search import _constrained_start, _Search, _search_root, _waypoint_ids
from .waypoints import remove_loops


def decode_most_likely(rm: RouteModel, prompt: list[int], walkable: np.ndarray, rss_dbm: np.ndarray, start, end,
                       deadline: float | None = None, prompt_at=None, walk_cells: float | None = None,
                       passes: tuple[float, ...] = ASTAR_PASSES, batch: int = 32,
                       answered: dict | None = None) -> tuple[list[int], bool]:
    """The route the model finds most likely, by A* search over waypoints (``search="astar"``).

    Needs a model read in context ``step`` with Markov attention: its move distribution at a
    waypoint then depends on that waypoint alone, so the log-probability of a route is a sum of
    costs ``-log p(move | waypoint)`` on the edges of a graph whose nodes are the map's cells and
    whose edges are the legal moves (the segment rules of :meth:`RouteConstraints.segment`), and the
    most likely route is a shortest path in it. A cell is read by the model when the search first
    settles it (with the next ``batch`` open cells, in one batched call) and never again. Each of
    ``passes`` is one search whose heuristic is that many nats per cell of straight-line distance
    to the destination: a positive one is greedier (fewer cells read, no longer exact), ``0`` is
    exact (Dijkstra). The passes share the cells read; the answer is the last one that reached the
    destination before the ``deadline``, so by default the exact most likely route whenever it is
    found in time, else the greedy pass's. Unlike the beam, a search cannot wander: a partial route
    dearer than one still open is never extended.

    A waypoint is never visited twice, but a segment may cross an earlier one; such loops are cut
    (:func:`remove_loops`) and the cells written as waypoints again (:func:`simplify_route`, within
    ``max_segment``), so the answer is valid by construction as in the beam. Returns ``(answer ids,
    reached the end)``; when no pass reached it, the route to the settled cell nearest the destination.
    ``answered`` (a dict), when given, receives which pass answered (:func:`_answered`): only the
    exact pass (weight 0) is the most likely route; a greedy one (weight > 0) is not admissible."""
    if not (rm.markov and prompt_at is not None):
        raise InvalidQuery("the A* search needs a model trained with Markov attention, read in context "
                           "step (preset 'markov'); use the beam search")
    sr = _search_root(rm, prompt, walkable, rss_dbm, start, end, prompt_at, walk_cells)
    tok, cons = rm.tok, sr.cons
    moves = np.asarray(tok.moves, dtype=np.int64)
    move_key = tuple(map(tuple, moves.tolist()))
    ex, ey = cons.end
    lp: dict = {tuple(start): sr.root.lp[tok.m0:tok.w0]}  # move log-probabilities of each cell read

    def read(cells):
        lp.update(zip(cells, read_cells(rm, sr, cells, rss_dbm)))

    def search(kappa: float):
        """One A* pass: ``(parent grid, tip, reached the end)``."""
        h = lambda x, y: kappa * math.hypot(x - ex, y - ey)
        g = np.full(cons.walk.shape, np.inf)
        parent = np.full(cons.walk.shape + (2,), -1, dtype=np.int64)
        closed = np.zeros(cons.walk.shape, bool)
        sx, sy = start
        g[sy, sx] = 0.0
        heap = [(h(sx, sy), sx, sy)]
        nearest = (np.inf, tuple(start))
        while heap and (deadline is None or time.perf_counter() < deadline):
            _, x, y = heapq.heappop(heap)
            if closed[y, x]:
                continue
            closed[y, x] = True
            if (x, y) == cons.end:
                return parent, cons.end, True
            d = math.hypot(x - ex, y - ey)
            if d < nearest[0]:
                nearest = (d, (x, y))
            if (x, y) not in lp:  # read it with the next open cells, in one call
                more, back = [(x, y)], []
                while heap and len(more) < batch:
                    back.append(heapq.heappop(heap))
                    c = (back[-1][1], back[-1][2])
                    if not closed[c[1], c[0]] and c not in lp and c != cons.end and c not in more:
                        more.append(c)
                read(more)
                for e in back:
                    heapq.heappush(heap, e)
            idx = cons.map_moves((x, y), move_key)
            qx, qy = x + moves[idx, 0], y + moves[idx, 1]
            cost = g[y, x] - lp[(x, y)][idx].astype(np.float64)
            better = ~closed[qy, qx] & (cost < g[qy, qx])
            for qx_, qy_, c in zip(qx[better].tolist(), qy[better].tolist(), cost[better].tolist()):
                g[qy_, qx_] = c
                parent[qy_, qx_] = (x, y)
                heapq.heappush(heap, (c + h(qx_, qy_), qx_, qy_))
        return parent, nearest[1], False

    best, weight = None, None
    for kappa in passes:
        got = search(kappa)
        if got[2] or best is None:
            best, weight = got, kappa
        if not got[2]:
            break  # out of time
    parent, tip, reached = best
    if answered is not None:
        answered.update(_answered(weight, reached))
    wps = [tip]
    while wps[-1] != tuple(start):
        px, py = parent[wps[-1][1], wps[-1][0]]
        wps.append((int(px), int(py)))
    wps = np.array(wps[::-1], dtype=np.int64)
    cells = rasterize_polyline(wps)
    if len(np.unique(cells, axis=0)) < len(cells):  # a segment crossed an earlier one
        wps = simplify_route(remove_loops(cells), 1.0, cons.max_segment)
    ids = list(sr.root.ids)
    for prev, (x, y) in zip(map(tuple, wps[:-1].tolist()), wps[1:].tolist()):
        ids += _waypoint_ids(tok, x, y, prev, cons.end, rss_dbm, sr.with_rss)
    return ids + [tok.eos_id], reached


def _answered(weight: float | None, reached: bool) -> dict:
    """What a prediction record says of the A* pass that answered: ``astar_pass`` is ``exact`` (weight
    0: the most likely route), ``greedy`` (a pass with a positive straight-line weight, not admissible:
    the exact pass did not finish within the cap) or ``unfinished`` (no pass reached the destination);
    ``astar_weight`` is that pass's weight, nats per cell (None when unfinished)."""
    if not reached:
        return {"astar_pass": "unfinished", "astar_weight": None}
    return {"astar_pass": "exact" if weight == 0 else "greedy", "astar_weight": float(weight)}


def read_cells(rm: RouteModel, sr: _Search, cells: list, rss_dbm: np.ndarray) -> list[np.ndarray]:
    """The move log-probabilities (one row over ``tok.moves`` per cell) of a Markov model read at
    each of ``cells`` alone, in one batched call: the edge costs ``-log p(move | waypoint)`` of
    :func:`decode_most_likely`. The reader skips the move into a waypoint, so any first id will do; a cell is
    read with no way before it (a ``visited`` model's memory is empty: A* costs are per cell, not per route)."""
    tok = rm.tok
    items = [(None, [tok.eos_id, *_waypoint_ids(tok, x, y, None, sr.cons.end, rss_dbm, sr.with_rss)], (x, y))
             for x, y in cells]
    return [row[tok.m0:tok.w0] for row in sr.reader.after_many(items)]


def astar_texts(rm: RouteModel, q: Query, opts: DecodeOptions) -> list[str]:
    """The strategy of ``search="astar"``: the model's most likely route (passes ``opts.passes``), then the
    draws; which pass answered goes to ``q.notes`` (:func:`_answered`)."""
    args, deadline, walk = _constrained_start(rm, q, opts)
    ids, _ = decode_most_likely(*args, deadline=deadline, prompt_at=q.prompt_at, walk_cells=walk, passes=opts.passes,
                                answered=q.notes)
    return [rm.tok.decode_route(ids)] + draw_texts(rm, q, opts, args, deadline, walk)
