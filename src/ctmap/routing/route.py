"""The :class:`Route`: a path of cells with its cost, statistics, snapping record and exports."""

from __future__ import annotations

import numpy as np

from .geometry import cell_centres
from .stats import route_stats


class Route:
    """A route found on a :class:`ctmap.routing.Grid`.

    Attributes: ``objective`` (name), ``cells`` (``(N, 2)`` int ``(ix, iy)``), ``path_m`` (``(N, 2)``
    float, cell centres in metres, local frame), ``cost`` (the objective's cost, see
    :func:`ctmap.routing.objectives.path_cost`), ``stats`` (mapping of
    :data:`ctmap.routing.stats.STAT_KEYS`, computed on first use), ``snap`` (``{"start_m", "end_m"}``:
    how far each query point was moved, metres), ``twin_version`` (``None`` for plain grids),
    ``rss_dbm`` (signal per cell, ``None`` without a signal layer), ``options`` (the options that
    shaped the cost: ``threshold_dbm``, ``lam``, ...) and ``info`` (search facts: settled cells,
    chosen lambda for ``max_detour``, ...).
    """

    def __init__(self, grid, objective: str, cells: np.ndarray, cost: float, *, snap: dict | None = None,
                 options: dict | None = None, info: dict | None = None):
        self.grid = grid
        self.objective = objective
        self.cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        self.cost = float(cost)
        self.snap = dict(snap) if snap else {"start_m": 0.0, "end_m": 0.0}
        self.options = dict(options or {})
        self.info = dict(info or {})
        self.twin_version = getattr(grid, "version", None)
        self._stats = None

    @property
    def path_m(self) -> np.ndarray:
        """Cell centres in metres, ``(N, 2)``: ``((ix + 0.5) c, (iy + 0.5) c)``."""
        return cell_centres(self.cells, self.grid.cell_size)

    @property
    def rss_dbm(self) -> np.ndarray | None:
        """Signal (dBm) of each cell of the route, or ``None`` when the grid has no signal layer."""
        if self.grid.rss_dbm is None:
            return None
        return self.grid.rss_dbm[self.cells[:, 1], self.cells[:, 0]].astype(np.float64)

    @property
    def length_m(self) -> float:
        return float(self.stats["length_m"])

    @property
    def stats(self) -> dict:
        """Route statistics (:func:`ctmap.routing.stats.route_stats`), computed once on first use."""
        if self._stats is None:
            self._stats = route_stats(self.grid, self.cells,
                                      threshold_dbm=self.options.get("threshold_dbm", -100.0))
        return self._stats

    def to_dict(self) -> dict:
        """The JSON of ``ctmap route --json``: ``{objective, path, cost, stats, snap, twin_version}``."""
        return {
            "objective": self.objective,
            "path": np.asarray(self.path_m, np.float64).tolist(),  # lists of Python floats
            "cost": self.cost,
            "stats": dict(self.stats),
            "snap": {"start_m": float(self.snap["start_m"]), "end_m": float(self.snap["end_m"])},
            "twin_version": self.twin_version,
        }

    def to_geojson(self, twin=None) -> dict:
        """GeoJSON FeatureCollection of the route.

        Always one LineString in the local frame (metres, ``properties.frame = "local"``); when ``twin``
        is georeferenced, a second one in WGS84 longitude/latitude (``properties.frame = "wgs84"``).
        Properties carry the objective, cost, statistics and twin version.
        """
        props = {"objective": self.objective, "cost": self.cost, "stats": dict(self.stats),
                 "snap": dict(self.snap), "twin_version": self.twin_version}
        feats = [{"type": "Feature", "properties": {**props, "frame": "local", "units": "m"},
                  "geometry": {"type": "LineString", "coordinates": self.path_m.tolist()}}]
        crs = (getattr(twin, "manifest", None) or {}).get("crs") or {}
        if twin is not None and crs.get("epsg") and crs.get("origin_utm_m") is not None:
            lonlat = twin.local_to_wgs84(self.path_m)
            feats.append({"type": "Feature", "properties": {**props, "frame": "wgs84", "crs": "EPSG:4326"},
                          "geometry": {"type": "LineString", "coordinates": lonlat.tolist()}})
        return {"type": "FeatureCollection", "features": feats}

    def __len__(self) -> int:
        return len(self.cells)

    def __repr__(self) -> str:
        s = self.cells
        return (f"Route({self.objective!r}, {len(s)} cells from {tuple(map(int, s[0]))} to {tuple(map(int, s[-1]))}, "
                f"cost={self.cost:.6g})")
