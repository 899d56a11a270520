"""Module 3 of CTMap: exact connectivity-aware route search over a grid.

``Grid`` (walkable mask + signal layers) answers route queries under the six objectives of
:data:`OBJECTIVES` with compiled kernels; ``Route`` carries the path, its cost and statistics.
Definitions of the objectives: :mod:`ctmap.routing.objectives`; statistics:
:mod:`ctmap.routing.stats`; the movement rule, validity and rasterisation:
:mod:`ctmap.routing.geometry`.
"""

from .geometry import INVALID_REASONS, path_length, rasterize_polyline, validate_cells
from .grid import Grid
from .objectives import DESCRIPTIONS, OBJECTIVES, path_cost
from .route import Route
from .stats import STAT_KEYS, route_stats

__all__ = ["Grid", "Route", "OBJECTIVES", "DESCRIPTIONS", "STAT_KEYS", "INVALID_REASONS", "route_stats",
           "validate_cells", "rasterize_polyline", "path_cost", "path_length"]
