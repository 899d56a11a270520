"""One route request over a twin, in either mode: the one place that chooses grid or network.

:func:`plan_routes` answers what the CLI, the API and ``ask`` send: start and end (local metres),
an objective, ``mode`` (``network`` along the OSM walking network stored with the twin, ``grid`` over
any walkable cell, ``auto``/``None``: network when the twin has one), via points, avoid polygons and a
number of alternatives. :func:`read_avoid` reads avoid areas from a GeoJSON document.

What each mode offers: ``max_detour`` is a grid-mode option (the balanced lambda search); alternatives
are a network-mode answer (:func:`ctmap.routing.netroute.alternatives`). Asking for one in the other
mode is refused with a message saying which mode has it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon, shape

from ..errors import InvalidInput, InvalidQuery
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
        raise InvalidQuery("alternatives are computed along the streets; use --mode network (the twin needs a "
                           "street network)")
    if not via and not avoid:
        return [twin.route(start, end, objective, snap=snap, max_detour=max_detour, **opts)]
    from ..routing.via import route_via  # lazy: routing compiles numba kernels

    r = route_via(twin.grid(), start, end, objective, via=via, blocked=avoid_cells(twin, avoid), snap=snap,
                  max_detour=max_detour, **opts)
    r.twin_version = twin.version
    return [r]
