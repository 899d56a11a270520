"""The movement rule in the kernels' padded layout: move codes, offsets, paths and segments.

Move ``k`` in ``0..7`` is ``(_DX[k], _DY[k])``, the order of :data:`ctmap.routing.geometry.MOVES`
(straight moves first); on a padded grid of width ``W`` it is the flat offset ``_DY[k] * W + _DX[k]``.
Search predecessor arrays store the code of the move that entered a cell (:func:`backtrack` reads them).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)

_DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


def move_offsets(width: int) -> np.ndarray:
    """Flat offsets of the 8 moves on a padded grid of width ``width`` (same order as MOVES)."""
    return (_DY * width + _DX).astype(np.int64)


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
