"""Waypoint decoding (``decoding="waypoints"``): the model proposes, the exact planner joins.

:func:`join_waypoints` joins the usable proposals of a free decode with the planner of
:mod:`ctmap.routing` under the record's objective and cuts loops (:func:`remove_loops`, also used
by the A* search); :func:`waypoint_texts` is the strategy.
"""

from __future__ import annotations

import numpy as np

from ...errors import NoRoute
from ...semantic.routetext import format_route_text, parse_route_text
from .free import free_text
from .loading import RouteModel
from .options import DecodeOptions, Query, _need_twin


def join_waypoints(grid, start, end, proposals, objective: str) -> np.ndarray:
    """Join ``start``, the usable model proposals and ``end`` with the exact planner; cut loops.

    A proposal is skipped when it is outside the map, not walkable, equal to the previous point, or
    unreachable from it. Returns the route's cells (``N x 2``).
    """
    c = float(grid.cell_size)
    walk = grid.walkable
    pts = [tuple(map(int, start))]
    for q in proposals:
        q = (int(q[0]), int(q[1]))
        if 0 <= q[0] < walk.shape[1] and 0 <= q[1] < walk.shape[0] and walk[q[1], q[0]] and q != pts[-1] \
                and q != tuple(end):
            pts.append(q)
    pts.append(tuple(map(int, end)))
    cells = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        a = cells[-1]
        j = i + 1
        while True:
            b = pts[j]
            try:
                r = grid.route(((a[0] + .5) * c, (a[1] + .5) * c), ((b[0] + .5) * c, (b[1] + .5) * c),
                               objective=objective)
                break
            except NoRoute:
                if j == len(pts) - 1:
                    raise
                j += 1  # unreachable proposal: skip it
        cells += [tuple(map(int, v)) for v in np.asarray(r.cells)[1:]]
        i = j
    return remove_loops(cells)


def remove_loops(cells) -> np.ndarray:
    """Cut every cycle out of a cell path: on reaching a cell seen before, return to its first visit."""
    out: list[tuple[int, int]] = []
    where: dict[tuple[int, int], int] = {}
    for c in map(tuple, np.asarray(cells).tolist()):
        if c in where:
            k = where[c]
            for d in out[k + 1:]:
                del where[d]
            del out[k + 1:]
            continue
        where[c] = len(out)
        out.append(c)
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def waypoint_texts(rm: RouteModel, q: Query, opts: DecodeOptions) -> list[str]:
    """The strategy of ``decoding="waypoints"``: the free answer's waypoints joined by the planner
    under the record's objective (:func:`join_waypoints`), written with the twin's RSS when the
    model's answers carry it."""
    text = free_text(rm, q, opts, stop_on_repeat=False)  # the whole walk: loops are removed below
    _need_twin(q.twin, rm)
    cells = join_waypoints(q.twin.grid(), q.start, q.end, parse_route_text(text), q.objective)
    return [format_route_text(cells, q.twin.rss_dbm[cells[:, 1], cells[:, 0]] if rm.run.answer_rss else None)]
