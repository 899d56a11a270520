"""Routes through via points and around blocked cells: legs chained on a grid with cells taken out.

:func:`route_via` plans ``start -> via[0] -> ... -> end`` leg by leg under one objective (each leg
optimal for its two ends; with ``max_detour`` each leg keeps within the limit of its own shortest
leg) on the grid, or on a copy of it whose ``blocked`` cells (a bool ``[ny, nx]`` mask, e.g. areas
to avoid) are not walkable. The legs are joined into one :class:`Route` (the junction cells once)
whose cost is the objective's cost of the whole path.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidQuery
from .grid import Grid
from .objectives import path_cost
from .route import Route


def without_cells(grid: Grid, blocked) -> Grid:
    """``grid`` with the ``blocked`` cells (bool ``[ny, nx]``) made unwalkable (the same grid when none)."""
    blocked = np.asarray(blocked, dtype=bool)
    if blocked.shape != grid.walkable.shape:
        raise InvalidQuery(f"blocked mask has shape {blocked.shape}, expected {grid.walkable.shape}")
    if not (blocked & grid.walkable).any():
        return grid
    return Grid(grid.walkable & ~blocked, grid.rss_dbm, grid.cell_size, serving=grid.serving,
                sinr_db=grid.sinr_db, floor_dbm=grid.floor_dbm, version=grid.version)


def route_via(grid: Grid, start, end, objective: str = "inverse-signal", *, via=(), blocked=None,
              snap: bool = False, snap_radius: float = 25.0, **opts) -> Route:
    """Route ``start -> via... -> end`` ((x, y) metres) avoiding ``blocked`` cells; see the module docstring.

    Options are those of :meth:`Grid.route` (``threshold_dbm``, ``lam``, ``max_detour``). A via point
    inside a building or a blocked area is moved to the nearest walkable cell only with ``snap``.
    ``Route.info`` holds ``legs`` (each leg's objective and length) and ``blocked_cells``.
    """
    g = grid if blocked is None else without_cells(grid, blocked)
    points = [start, *via, end]
    if g is not grid:
        c = grid.cell_size
        for k, p in enumerate(points):
            ix, iy = int(float(p[0]) // c), int(float(p[1]) // c)
            if 0 <= ix < grid.nx and 0 <= iy < grid.ny and grid.walkable[iy, ix] and not g.walkable[iy, ix]:
                what = "the start" if k == 0 else "the destination" if k == len(points) - 1 else f"via point {k}"
                raise InvalidQuery(f"{what} ({float(p[0]):g}, {float(p[1]):g}) lies inside an area to avoid; "
                                   "move it or avoid a smaller area")
    legs = [g.route(a, b, objective, snap=snap, snap_radius=snap_radius, **opts) for a, b in zip(points, points[1:])]
    cells = np.concatenate([legs[0].cells] + [leg.cells[1:] for leg in legs[1:]])
    o = {k: v for k, v in legs[0].options.items() if k in ("threshold_dbm", "lam")}
    info = {"legs": [{"objective": leg.objective, "length_m": float(leg.stats["length_m"])} for leg in legs],
            "blocked_cells": int((np.asarray(blocked, bool) & grid.walkable).sum()) if blocked is not None else 0}
    r = Route(g, objective, cells, path_cost(g, cells, objective, **o), options=legs[0].options, info=info,
              snap={"start_m": legs[0].snap["start_m"], "end_m": legs[-1].snap["end_m"]})
    return r
