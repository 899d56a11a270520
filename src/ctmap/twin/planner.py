"""One route request over a twin, in either mode: the one place that chooses grid or network.

:func:`plan_routes` answers what the CLI, the API and ``ask`` send: start and end (local metres),
an objective, ``mode`` (``network`` along the OSM walking network stored with the twin, ``grid`` over
any walkable cell, ``auto``/``None``: network when the twin has one), via points, avoid polygons and a
number of alternatives. :func:`read_avoid` reads avoid areas from a GeoJSON document.

What each mode offers: ``max_detour`` is a grid-mode option (the balanced lambda search; refused along
the streets with a message saying so). Alternatives exist in both modes: along the streets by the
penalty rule of :func:`ctmap.routing.netroute.alternatives`; on the grid by :func:`grid_alternatives`
(each next route may not use the cells of the routes found before it, widened by one cell, except
within :data:`ALT_END_M` of the start and the end; kept when at most ``ALT_MAX_OVERLAP`` of its cells
are cells of a kept route).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon, shape

from ..errors import InvalidInput, InvalidQuery, NoRoute
from ..raster import rasterize_heights


def read_avoid(source, twin) -> list[dict]:
    """Avoid areas ``[{name, polygon}]`` (polygon: exterior ring, local metres) from a GeoJSON file
    path or parsed document (a FeatureCollection, a Feature or a bare Polygon/MultiPolygon).

    Coordinates are WGS84 longitude/latitude (RFC 7946) on a georeferenced twin, unless the document
    or the feature says ``"frame": "local"`` (CTMap's own exports; a member or a property), then
    local metres. A twin without a CRS takes local metres. InvalidInput names the problem.
    """
    if isinstance(source, (str, Path)):
        try:
            doc = json.loads(Path(source).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InvalidInput(f"cannot read avoid GeoJSON '{source}' ({e})") from None
    else:
        doc = source
    if not isinstance(doc, dict) or "type" not in doc:
        raise InvalidInput("avoid GeoJSON must be an object with a 'type' (FeatureCollection, Feature or Polygon)")
    local_doc = doc.get("frame") == "local" or (doc.get("properties") or {}).get("frame") == "local"
    if doc["type"] == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list) or not feats:
            raise InvalidInput("avoid GeoJSON FeatureCollection has no features")
    elif doc["type"] == "Feature":
        feats = [doc]
    else:
        feats = [{"type": "Feature", "geometry": doc, "properties": {}}]
    georef = bool((twin.manifest.get("crs") or {}).get("epsg"))
    out = []
    for i, f in enumerate(feats):
        props = (f.get("properties") or {}) if isinstance(f, dict) else {}
        try:
            geom = shape(f["geometry"])
        except Exception as e:
            raise InvalidInput(f"avoid feature {i}: its geometry is not valid GeoJSON ({type(e).__name__}: {e})") from None
        if geom.geom_type not in ("Polygon", "MultiPolygon") or geom.is_empty:
            raise InvalidInput(f"avoid feature {i} is a {geom.geom_type}; give Polygon or MultiPolygon areas")
        local = local_doc or props.get("frame") == "local" or not georef
        for j, poly in enumerate(getattr(geom, "geoms", [geom])):
            ring = np.asarray(poly.exterior.coords, float)
            if not local:
                if np.abs(ring[:, 0]).max() > 180 or np.abs(ring[:, 1]).max() > 90:
                    raise InvalidInput(f"avoid feature {i} has coordinates outside longitude/latitude; give WGS84, "
                                       "or set \"frame\": \"local\" for metres in the twin's frame")
                ring = twin.wgs84_to_local(ring)
            name = str(props.get("name") or f"area {i + 1}" + (f".{j + 1}" if j else ""))
            out.append({"name": name, "polygon": ring.tolist()})
    return out


def avoid_cells(twin, avoid) -> np.ndarray | None:
    """Cells ``[ny, nx]`` whose centre lies in one of the avoid polygons (None when there are none)."""
    if not avoid:
        return None
    polys = [Polygon(a["polygon"]) for a in avoid]
    return rasterize_heights(polys, [1.0] * len(polys), twin.nx, twin.ny, twin.cell_size) > 0


def resolve_mode(twin, mode: str | None) -> str:
    """``"network"`` or ``"grid"`` for a requested mode (``None``/``"auto"``: network when the twin has one)."""
    if mode in (None, "auto"):
        return "network" if twin.has_network else "grid"
    if mode not in ("network", "grid"):
        raise InvalidQuery(f"unknown mode '{mode}'; choose network (along the streets) or grid (any walkable cell)")
    return mode


def plan_routes(twin, start, end, objective: str = "inverse-signal", *, mode: str | None = None, via=(),
                avoid=(), alternatives: int = 1, snap: bool = False, snap_radius: float = 25.0,
                threshold_dbm: float = -100.0, lam: float = 1.0, max_detour: float | None = None) -> list:
    """The routes for one request (one, or up to ``alternatives`` in network mode); see the module."""
    mode = resolve_mode(twin, mode)
    via = [tuple(map(float, v)) for v in (via or ())]
    opts = {"threshold_dbm": threshold_dbm, "lam": lam, "snap_radius": snap_radius}
    if mode == "network":
        from ..routing import netroute  # lazy: routing compiles numba kernels

        if max_detour is not None:
            raise InvalidQuery("max_detour is a grid-mode option; use --mode grid, or the balanced objective "
                               "with --lam along the streets")
        polys = [Polygon(a["polygon"]) for a in avoid or ()]
        net = twin.network()
        if alternatives and alternatives > 1:
            routes = netroute.alternatives(net, start, end, int(alternatives), objective, via=via, avoid=polys, **opts)
        else:
            routes = [netroute.plan(net, start, end, objective, via=via, avoid=polys, **opts)]
        for r in routes:
            r.twin_version = twin.version
        return routes
    if alternatives and alternatives > 1:
        return grid_alternatives(twin, start, end, objective, int(alternatives), via=via, avoid=avoid, snap=snap,
                                 max_detour=max_detour, **opts)
    if not via and not avoid:
        return [twin.route(start, end, objective, snap=snap, max_detour=max_detour, **opts)]
    from ..routing.via import route_via  # lazy: routing compiles numba kernels

    r = route_via(twin.grid(), start, end, objective, via=via, blocked=avoid_cells(twin, avoid), snap=snap,
                  max_detour=max_detour, **opts)
    r.twin_version = twin.version
    return [r]


ALT_END_M = 15.0  # grid alternatives may share the first and last metres with earlier routes


def grid_alternatives(twin, start, end, objective: str, k: int, *, via=(), avoid=(), snap=False, max_detour=None,
                      **opts) -> list:
    """Up to ``k`` distinct grid routes (see the module docstring); the first is the optimum."""
    from scipy import ndimage

    from ..routing.netroute import ALT_MAX_OVERLAP, ALT_TRIES_PER_ROUTE
    from ..routing.via import route_via  # lazy: routing compiles numba kernels

    grid = twin.grid()
    base = avoid_cells(twin, avoid)
    blocked = np.zeros(grid.walkable.shape, bool) if base is None else base.copy()
    kept = [route_via(grid, start, end, objective, via=via, blocked=base, snap=snap, max_detour=max_detour, **opts)]
    last = kept[0]
    free = _near(grid, [start, *via, end])  # the ends and via points stay open to every alternative
    for _ in range(ALT_TRIES_PER_ROUTE * k):
        if len(kept) >= k:
            break
        used = np.zeros_like(blocked)
        used[last.cells[:, 1], last.cells[:, 0]] = True
        blocked |= ndimage.binary_dilation(used, np.ones((3, 3), bool)) & ~free
        try:
            cand = route_via(grid, start, end, objective, via=via, blocked=blocked, snap=snap, **opts)
        except NoRoute:
            break
        last = cand
        cells = {tuple(x) for x in cand.cells.tolist()}
        if all(len(cells & {tuple(x) for x in r.cells.tolist()}) / len(cells) <= ALT_MAX_OVERLAP for r in kept):
            kept.append(cand)
    for r in kept:
        r.twin_version = twin.version
        r.info["alternatives_rule"] = {"blocked_widening_cells": 1, "free_ends_m": ALT_END_M,
                                       "max_overlap": ALT_MAX_OVERLAP}
    return kept


def _near(grid, points) -> np.ndarray:
    """Cells within :data:`ALT_END_M` of any of ``points`` (x, y metres)."""
    c = grid.cell_size
    near = np.zeros(grid.walkable.shape, bool)
    r = int(np.ceil(ALT_END_M / c))
    for x, y in points:
        ix, iy = int(float(x) // c), int(float(y) // c)
        i0, i1, j0, j1 = max(0, ix - r), min(grid.nx, ix + r + 1), max(0, iy - r), min(grid.ny, iy + r + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        ys, xs = np.mgrid[j0:j1, i0:i1]
        near[j0:j1, i0:i1] |= np.hypot((xs + 0.5) * c - float(x), (ys + 0.5) * c - float(y)) <= ALT_END_M
    return near
