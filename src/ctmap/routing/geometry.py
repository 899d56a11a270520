"""Grid geometry shared by every part of routing: moves, path length, validity, rasterisation, and
query points to cells (:func:`resolve_point`, :func:`check_cell`, with the errors that name the nearest
walkable cell).

The movement rule (DESIGN.md, the Moving AI rule): 8-connected moves between walkable cells, a
straight step has length ``c`` (the cell size in metres), a diagonal step ``c * sqrt(2)``, and a
diagonal step may not cut the corner of a blocked cell, i.e. both side cells it passes between must
be walkable. Cells are ``(ix, iy)`` integer pairs; arrays are indexed ``[iy, ix]``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InsideBuilding, InvalidQuery, NoRoute, OutOfBounds
from .kernels import line_cells

SQRT2 = math.sqrt(2.0)

#: The 8 moves as (dx, dy); the index of a move is the code stored in search predecessor arrays.
MOVES = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)], dtype=np.int64)

#: Reason words of :func:`validate_cells`.
INVALID_REASONS = ("out_of_bounds", "through_building", "jump", "corner_cut", "loop")


def as_cells(cells) -> np.ndarray:
    """Return ``cells`` as an ``int64`` array of shape ``(N, 2)`` holding ``(ix, iy)`` rows."""
    arr = np.asarray(cells, dtype=np.int64)
    if arr.size == 0:
        return arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"cells must be an (N, 2) sequence of (ix, iy), got shape {arr.shape}")
    return arr


def step_lengths(cells, cell_size: float = 1.0) -> np.ndarray:
    """Length in metres of each move of a path: ``c`` for straight, ``c*sqrt(2)`` for diagonal steps.

    ``cells`` must be contiguous (each step a king move); the result has ``N - 1`` entries.
    """
    d = np.abs(np.diff(as_cells(cells), axis=0))
    return np.where((d[:, 0] > 0) & (d[:, 1] > 0), SQRT2, 1.0) * float(cell_size)


def path_length(cells, cell_size: float = 1.0) -> float:
    """Total length of a contiguous cell path in metres (sum of :func:`step_lengths`)."""
    return float(step_lengths(cells, cell_size).sum())


def validate_cells(grid, cells) -> str | None:
    """Check that ``cells`` is a route the movement rule allows on ``grid``.

    Returns ``None`` when valid, otherwise the first reason found, one word of
    :data:`INVALID_REASONS`: ``out_of_bounds`` (a cell outside the map), ``through_building`` (a
    non-walkable cell), ``jump`` (consecutive cells are not neighbours, or the path is empty),
    ``corner_cut`` (a diagonal step between two cells whose side cells are not both walkable),
    ``loop`` (a cell repeats, including a zero-length step). Whether the path starts and ends where it
    should is the caller's check.
    """
    try:
        arr = as_cells(cells)
    except (ValueError, TypeError):
        return "jump"
    if len(arr) == 0:
        return "jump"
    walk = grid.walkable
    ny, nx = walk.shape
    ix, iy = arr[:, 0], arr[:, 1]
    if np.any((ix < 0) | (ix >= nx) | (iy < 0) | (iy >= ny)):
        return "out_of_bounds"
    if not np.all(walk[iy, ix]):
        return "through_building"
    if len(arr) > 1:
        d = np.diff(arr, axis=0)
        cheb = np.abs(d).max(axis=1)
        if np.any(cheb > 1):
            return "jump"
        if np.any(cheb == 0):
            return "loop"
        diag = (d[:, 0] != 0) & (d[:, 1] != 0)
        if np.any(diag):
            a = arr[:-1][diag]
            dd = d[diag]
            side1 = walk[a[:, 1], a[:, 0] + dd[:, 0]]
            side2 = walk[a[:, 1] + dd[:, 1], a[:, 0]]
            if not np.all(side1 & side2):
                return "corner_cut"
    if len(np.unique(iy * nx + ix)) != len(arr):
        return "loop"
    return None


def bresenham(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """Cells of the 8-connected Bresenham line from ``(x0, y0)`` to ``(x1, y1)``, both included.

    Each step moves one cell along the major axis and at most one along the minor axis, so
    consecutive cells are king-move neighbours. The line is symmetric in the sense that it depends
    only on the two end cells and the direction of travel. (:func:`ctmap.routing.kernels.line_cells`
    does the stepping, shared with the numba code that walks segments.)
    """
    x0, y0, x1, y1 = int(x0), int(y0), int(x1), int(y1)
    out = np.empty((max(abs(x1 - x0), abs(y1 - y0)) + 1, 2), dtype=np.int64)
    return out[:line_cells(x0, y0, x1, y1, out)]


def rasterize_polyline(points) -> np.ndarray:
    """Join integer waypoints ``[(ix, iy), ...]`` into one 8-connected cell path.

    Consecutive waypoints are joined by :func:`bresenham` lines; the shared joint cell is kept once,
    and repeated identical waypoints are dropped. This is the single rasterisation rule used by the
    dataset's waypoint simplification and by the evaluation of polyline outputs. The result may still
    cut corners or cross buildings: check it with :func:`validate_cells`. Returns ``(N, 2)`` int64.
    """
    pts = as_cells(np.rint(np.asarray(points, dtype=float)) if len(points) else points)
    if len(pts) == 0:
        return pts
    parts = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        if a[0] == b[0] and a[1] == b[1]:
            continue
        parts.append(bresenham(a[0], a[1], b[0], b[1])[1:])
    return np.concatenate(parts, axis=0)


def cell_of_point(x: float, y: float, cell_size: float) -> tuple[int, int]:
    """Cell ``(ix, iy)`` containing the point ``(x, y)`` metres (may lie outside the map)."""
    return int(math.floor(x / cell_size)), int(math.floor(y / cell_size))


def cell_centres(cells, cell_size: float) -> np.ndarray:
    """Centres ``((ix + 0.5) c, (iy + 0.5) c)`` in metres of ``cells``, shape ``(N, 2)`` float."""
    return (as_cells(cells).astype(np.float64) + 0.5) * float(cell_size)


def nearest_walkable(walkable: np.ndarray, x: float, y: float, cell_size: float):
    """Nearest walkable cell to the point ``(x, y)`` metres, by distance to cell centres.

    Searches growing square windows around the point's (clamped) cell, so no global distance
    transform is needed. Returns ``((ix, iy), distance_m)``, or ``(None, inf)`` when the map has no
    walkable cell at all.
    """
    ny, nx = walkable.shape
    cx = min(max(int(math.floor(x / cell_size)), 0), nx - 1)
    cy = min(max(int(math.floor(y / cell_size)), 0), ny - 1)
    # distance (in cells) from the point to the clamped cell: outside points start farther away
    off = max(abs(x / cell_size - (cx + 0.5)), abs(y / cell_size - (cy + 0.5)))
    r = 4
    while True:
        x0, x1 = max(cx - r, 0), min(cx + r + 1, nx)
        y0, y1 = max(cy - r, 0), min(cy + r + 1, ny)
        win = walkable[y0:y1, x0:x1]
        if win.any():
            wy, wx = np.nonzero(win)
            px = (wx + x0 + 0.5) * cell_size
            py = (wy + y0 + 0.5) * cell_size
            d = np.hypot(px - x, py - y)
            k = int(np.argmin(d))
            # any cell outside the window is at least (r + 0.5 - off) cells away from the point
            covered = x0 == 0 and y0 == 0 and x1 == nx and y1 == ny
            if covered or d[k] <= (r + 0.5 - off) * cell_size:
                return (int(wx[k] + x0), int(wy[k] + y0)), float(d[k])
        elif x0 == 0 and y0 == 0 and x1 == nx and y1 == ny:
            return None, math.inf
        r *= 2


def resolve_point(grid, point, what: str, snap: bool, snap_radius: float):
    """Cell of a query point (metres) on ``grid``; OutOfBounds / InsideBuilding, or snap within the cap.

    Returns ``((ix, iy), moved_m)`` where ``moved_m`` is the distance from the point to the centre
    of the snapped cell (0 when the point's own cell is used).

    The snap rule (``snap=True``): a point is moved to the nearest cell of the grid's main area
    (``grid.main_component``, the largest set of mutually reachable walkable cells) when that lies
    within ``snap_radius`` metres, so that a point in an enclosed courtyard or just inside a building
    ends on the streets every route can reach. A walkable point whose main area is farther stays
    where it is (a route inside its own area may exist); a point outside the map or inside a
    building whose main area is farther goes to its nearest walkable cell within the radius, and is
    refused beyond it. Without ``snap`` a walkable point is used as it is and any other is refused.
    """
    try:
        x, y = (float(v) for v in point)
    except (TypeError, ValueError):
        raise InvalidQuery(f"{what} must be an (x, y) pair of metres, got {point!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InvalidQuery(f"{what} ({x}, {y}) must be finite metres")
    ix, iy = cell_of_point(x, y, grid.cell_size)
    inside = 0 <= ix < grid.nx and 0 <= iy < grid.ny
    walkable_here = inside and bool(grid.walkable[iy, ix])
    if walkable_here and not snap:
        return (ix, iy), 0.0
    main = getattr(grid, "main_component", None) if snap else None
    if main is not None:
        if walkable_here and main[iy, ix]:
            return (ix, iy), 0.0
        cell, dist = nearest_walkable(main, x, y, grid.cell_size)
        if cell is not None and dist <= snap_radius:
            return cell, dist
    if walkable_here:
        return (ix, iy), 0.0
    cell, dist = nearest_walkable(grid.walkable, x, y, grid.cell_size)
    if cell is None:
        raise NoRoute("the map has no walkable cell")
    if snap and dist <= snap_radius:
        return cell, dist
    cx, cy = (cell[0] + 0.5) * grid.cell_size, (cell[1] + 0.5) * grid.cell_size
    where = (f"is outside the map (0..{grid.nx * grid.cell_size:g} x 0..{grid.ny * grid.cell_size:g} m)"
             if not inside else "is inside a building")
    hint = (f", beyond the snap radius of {snap_radius:g} m" if snap
            else "; pass --snap (snap=True) to use it")
    err = OutOfBounds if not inside else InsideBuilding
    raise err(f"{what} ({x:.1f}, {y:.1f}) {where}; nearest walkable cell is ({cell[0]}, {cell[1]}) "
              f"centred at ({cx:.1f}, {cy:.1f}) m, {dist:.1f} m away{hint}",
              point_m=[x, y], nearest_cell=list(cell), nearest_m=[cx, cy], distance_m=dist)


def check_cell(grid, cell, what: str):
    """The walkable cell ``(ix, iy)`` of a query given in cells; raise OutOfBounds / InsideBuilding
    (naming the nearest walkable cell) otherwise."""
    ix, iy = int(cell[0]), int(cell[1])
    if not (0 <= ix < grid.nx and 0 <= iy < grid.ny):
        raise OutOfBounds(f"{what} cell ({ix}, {iy}) is outside the {grid.nx} x {grid.ny} grid")
    if not grid.walkable[iy, ix]:
        c, dist = nearest_walkable(grid.walkable, (ix + 0.5) * grid.cell_size, (iy + 0.5) * grid.cell_size,
                                   grid.cell_size)
        raise InsideBuilding(f"{what} cell ({ix}, {iy}) is not walkable; nearest walkable cell is "
                             f"{tuple(c)}, {dist:.1f} m away", nearest_cell=list(c), distance_m=dist)
    return ix, iy
