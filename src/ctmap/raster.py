"""Small raster helpers shared by every stage (no stage-specific knowledge here)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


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
    return ndimage.label(np.asarray(walkable, bool))
