"""Small raster helpers shared by every stage (no stage-specific knowledge here).

Owns: walkable components under the move rule (:func:`walkable_components`, :func:`largest_component`), cell-centre coordinates of a grid
(:func:`cell_centres`) and the rasterisation of footprint polygons into a height map
(:func:`rasterize_heights`). Cells are ``[iy, ix]``, row 0 southmost; cell ``(ix, iy)`` covers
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
