"""Small raster helpers shared by every stage (no stage-specific knowledge here).

Owns: walkable components under the move rule (:func:`walkable_components`, :func:`largest_component`), cell-centre coordinates of a grid
(:func:`cell_centres`), the rasterisation of footprint polygons into a height map
(:func:`rasterize_heights`) and of lines into cells no legal move crosses (:func:`supercover_lines`). Cells are ``[iy, ix]``, row 0 southmost; cell ``(ix, iy)`` covers
``[ix*c, (ix+1)*c) x [iy*c, (iy+1)*c)`` metres for cell size ``c``.
"""

from __future__ import annotations

import math

import numpy as np
import shapely


def largest_component(walkable: np.ndarray) -> np.ndarray:
    """Boolean mask of the largest set of walkable cells joined by legal moves.

    Moves are 8-connected without corner cutting: a diagonal step needs both side cells walkable,
    so the cells it joins are already 4-connected. The move graph's components are therefore the
    4-connected components (``ndimage.label``'s default), never the 8-connected ones.
    """
    walkable = np.asarray(walkable, bool)
    lab, n = walkable_components(walkable)
    if n <= 1:
        return walkable.copy()
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return lab == int(np.argmax(sizes))


def walkable_components(walkable: np.ndarray) -> tuple[np.ndarray, int]:
    """Component labels of the walkable cells under the move rule, and how many components there are.

    ``labels`` has the shape of ``walkable``: 0 on cells that are not walkable, 1..n on walkable
    ones; two cells have the same label exactly when legal moves join them. The components are the
    4-connected ones, as in :func:`largest_component` (the mask of the largest label).
    """
    from scipy import ndimage  # lazy: scipy.ndimage costs about 0.6 s at import; `import ctmap` stays cheap

    return ndimage.label(np.asarray(walkable, bool))


def cell_centres(nx: int, ny: int, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates ``X, Y`` ``[ny, nx]`` in metres of an ``nx`` x ``ny`` grid of ``cell`` m."""
    return np.meshgrid((np.arange(nx) + 0.5) * cell, (np.arange(ny) + 0.5) * cell)


def rasterize_heights(polygons, heights, nx: int, ny: int, cell: float) -> np.ndarray:
    """Height map ``[ny, nx]`` (metres): the tallest polygon covering each cell centre, 0 elsewhere.

    ``polygons`` are shapely polygons in the local frame (metres), ``heights`` their heights (metres).
    """
    H = np.zeros((ny, nx), dtype=np.float32)
    for poly, h in zip(polygons, heights):
        x0, y0, x1, y1 = poly.bounds
        i0, i1 = max(0, int(x0 // cell)), min(nx, int(math.ceil(x1 / cell)) + 1)
        j0, j1 = max(0, int(y0 // cell)), min(ny, int(math.ceil(y1 / cell)) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        xs, ys = np.meshgrid((np.arange(i0, i1) + 0.5) * cell, (np.arange(j0, j1) + 0.5) * cell)  # the window's centres
        inside = shapely.contains_xy(poly, xs, ys)
        sub = H[j0:j1, i0:i1]
        sub[inside] = np.maximum(sub[inside], h)
    return H


def supercover_lines(lines, nx: int, ny: int, cell: float) -> np.ndarray:
    """Boolean mask ``[ny, nx]`` of every cell whose closed square a line touches (the supercover).

    ``lines`` are shapely (Multi)LineStrings or polygon boundaries in the local frame (metres). A
    cell counts when its closed square ``[ix*c, (ix+1)*c] x [iy*c, (iy+1)*c]`` meets a segment,
    corners included (tested exactly by the separating axes x, y and the segment's normal, with a
    tolerance of 1e-9 c that only ever adds cells). No legal move crosses such a line: a straight
    move lies inside the closed squares of its two cells and a diagonal move inside the 2 x 2 block
    whose four cells must all be walkable (the move rule), so a move that met the line would start,
    end or cut a corner in a blocked cell.
    """
    out = np.zeros((ny, nx), dtype=bool)
    eps = 1e-9  # in cells
    for line in lines:
        for part in getattr(line, "geoms", [line]):
            xy = np.asarray(part.coords, dtype=float)[:, :2] / cell  # cell units
            for (x0, y0), (x1, y1) in zip(xy[:-1], xy[1:]):
                # candidates: the cells of the bounding box, and the ones left of / below it (a point on a
                # cell's edge touches both cells of that edge); the exact test below keeps the touched ones
                i0, i1 = max(0, int(math.floor(min(x0, x1))) - 1), min(nx - 1, int(math.floor(max(x0, x1) + eps)))
                j0, j1 = max(0, int(math.floor(min(y0, y1))) - 1), min(ny - 1, int(math.floor(max(y0, y1) + eps)))
                if i0 > i1 or j0 > j1:
                    continue
                ii = np.arange(i0, i1 + 1, dtype=float)[None, :]
                jj = np.arange(j0, j1 + 1, dtype=float)[:, None]
                inx = (ii <= max(x0, x1) + eps) & (ii + 1 >= min(x0, x1) - eps)
                iny = (jj <= max(y0, y1) + eps) & (jj + 1 >= min(y0, y1) - eps)
                dx, dy = x1 - x0, y1 - y0  # corners' sides of the segment's line: some <= 0 <= some
                sx0, sx1 = -dy * (ii - x0), -dy * (ii + 1 - x0)
                sy0, sy1 = dx * (jj - y0), dx * (jj + 1 - y0)
                lo = np.minimum(sx0, sx1) + np.minimum(sy0, sy1)
                hi = np.maximum(sx0, sx1) + np.maximum(sy0, sy1)
                tol = eps * max(1.0, math.hypot(dx, dy))
                hit = inx & iny & (lo <= tol) & (hi >= -tol)
                r, c = np.nonzero(hit)
                out[r + j0, c + i0] = True
    return out
