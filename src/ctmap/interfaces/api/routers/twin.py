"""Read-only endpoints over the served twin: health, facts, heat map, map tiles, buildings, landmarks,
place names, the snap rule at a point, RSS at a point and the compact signal layers of the page. Coordinates in metres (local frame), signal in dBm."""

from __future__ import annotations

import dataclasses
import gzip
import os
import time
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import Response

from ...._version import __version__
from ....errors import NoNetwork, NoRoute
from ....routing.geometry import nearest_walkable, resolve_point
from ....semantic.landmarks import landmark_score, match_landmark, normalize
from ....twin.streets import streets_geojson
from ..deps import ERR, State, ok
from ..render import rss_at
from ..tiles import tiles_of
from ..responses import json_response
from ..schemas import COORD_LIMIT_M, Health, PointRss

router = APIRouter()


@router.get("/api/health", summary="Liveness and the served twin's version", responses={200: {"model": Health}})
def health(state: State):
    t = state.twin
    return json_response({
        "status": "ok",
        "ctmap_version": __version__,
        "twin": t.manifest.get("name", ""),
        "twin_version": t.version,
        "uptime_s": round(time.time() - state.started, 3),
        "live_updates": state.live_updates,
        "pid": os.getpid(),
        "ready": True,  # the twin is loaded and prepared before the server answers at all
        "writes": state.auth.mode,  # token | anonymous | off
        "writes_enabled": state.auth.writes_enabled and state.live_updates,
        "workers": state.workers,
        "shared_log": state.shared_dir is not None,
        "twin_since": round(state.since, 3),  # epoch seconds: when this process began serving twin_version
        "version_times": {str(v): round(t, 3) for v, t in state.version_times.items()},  # each version's since
    })


@router.get("/api/twin", summary="Facts about the twin (= ctmap twin info --json)")
def twin_info(state: State):
    return json_response(state.twin.info())


@router.get(
    "/api/twin/heatmap.png",
    summary="RSS heat map, one pixel per cell, north up",
    responses={200: {"content": {"image/png": {}}}, 422: ERR},
    response_class=Response,
)
def heatmap(state: State,
            bs: Annotated[str | None, Query(max_length=64, description="one base station's map")] = None):
    t = state.twin
    png = state.heatmap_png(t, bs)
    return Response(png, media_type="image/png", headers={
        "Cache-Control": "no-cache",
        "X-CTMap-Twin-Version": str(t.version),
        "X-CTMap-Scale-Dbm": f"{state.scale['vmin_dbm']:g},{state.scale['vmax_dbm']:g}",
    })


@router.get("/api/twin/buildings", summary="Building footprints (GeoJSON, local metres)")
def buildings(state: State):
    return json_response(state.twin.buildings_geojson())


@router.get("/api/twin/streets", summary="The street network of network mode (GeoJSON, local metres; 422 NoNetwork when none)")
def streets(state: State):
    t = state.twin
    if not t.has_network:
        raise NoNetwork("this twin has no street network; routes use the grid")
    return json_response(streets_geojson(t.extra_arrays, t.manifest["network"]))


@router.get("/api/twin/landmarks", summary="Named places with their nearest walkable cell")
def landmarks(state: State):
    return json_response({"landmarks": [lm.to_dict() for lm in state.twin.landmarks]})


@router.get("/api/twin/rss", summary="RSS at a point (dBm), best server and per BS", responses=ok(PointRss))
def rss(
    state: State,
    x: Annotated[float, Query(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False, description="metres east")],
    y: Annotated[float, Query(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False, description="metres north")],
):
    return json_response(rss_at(state.twin, x, y))


@router.get("/api/twin/layers", summary="The RSS grid, compactly (base64 arrays), for map clients")
def layers(state: State, request: Request):
    data = state.layers_gzip(state.twin)
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(data, media_type="application/json", headers={"Content-Encoding": "gzip", "Vary": "Accept-Encoding"})
    return Response(gzip.decompress(data), media_type="application/json")


@router.get(
    "/api/tiles/{layer}/{z}/{x}/{y}.png",
    summary="A 256-px map tile of a signal layer (Leaflet L.CRS.Simple: 2**z px per metre, y flipped)",
    responses={200: {"content": {"image/png": {}}}, 422: ERR},
    response_class=Response,
)
def tile(state: State,
         layer: Annotated[str, Path(max_length=64, description="best, coverage, or a base station's name")],
         z: int, x: int, y: int,
         t: Annotated[float, Query(ge=-200.0, le=50.0, description="coverage threshold T, dBm")] = -100.0,
         v: Annotated[int | None, Query(description="the twin version the client shows (for caching)")] = None):
    tw = state.twin
    png = tiles_of(state).tile(tw, layer, z, x, y, t)
    cache = "public, max-age=600" if v == tw.version else "no-cache"  # a versioned URL never changes
    return Response(png, media_type="image/png", headers={"Cache-Control": cache, "X-CTMap-Twin-Version": str(tw.version)})


@router.get("/api/twin/snap", summary="Where a clicked point goes under the snap rule of POST /api/route (snap: true)",
            responses={200: {"description": "the point used for routes"}, 400: ERR, 404: ERR, 422: ERR})
def snap(
    state: State,
    x: Annotated[float, Query(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False, description="metres east")],
    y: Annotated[float, Query(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False, description="metres north")],
    radius: Annotated[float, Query(gt=0.0, le=500.0, description="snap radius, metres")] = 25.0,
    snap: bool = True,
):
    """The cell a route from or to (x, y) uses, how far the point moved, and whether routes reach it.

    Outside the map or inside a building beyond the radius: 422 OutOfBounds / InsideBuilding. A
    walkable point in an enclosed area (a courtyard no route from the main area reaches) whose main
    area is beyond the radius: 422 NoRoute, saying how far the main area is.
    """
    tw = state.twin
    g = tw.grid()
    (ix, iy), moved = resolve_point(g, (x, y), "the point", snap, radius)
    c = tw.cell_size
    centre = [(ix + 0.5) * c, (iy + 0.5) * c]
    if not g.main_component[iy, ix]:
        _, d = nearest_walkable(g.main_component, x, y, c)
        raise NoRoute(f"the point ({x:.1f}, {y:.1f}) lies in an enclosed area (such as a courtyard) that no route "
                      f"from the streets reaches; the streets are {d:.0f} m away, beyond the snap radius of "
                      f"{radius:g} m. Click on a street or nearer to one.", distance_m=d, point_m=[x, y])
    return json_response({"point_m": [x, y], "cell": [ix, iy], "snapped_m": centre if moved > 0 else [x, y],
                          "moved_m": round(moved, 2), "main_area": True, "twin_version": tw.version})


def unique_places(landmarks) -> list[tuple]:
    """The twin's landmarks with names merged: one ``(landmark, dict)`` per normalised name (the first
    one's place, the group's aliases joined; ``count`` in the dict is how many landmarks share the name)."""
    out: dict[str, list] = {}
    for lm in landmarks:
        key = normalize(lm.name)
        if not key:
            continue
        if key not in out:
            out[key] = [lm, {**lm.to_dict(), "count": 1}]
        else:
            first, d = out[key]
            d["count"] += 1
            d["aliases"] = sorted(set(d["aliases"]) | set(lm.aliases))
            out[key][0] = dataclasses.replace(first, aliases=tuple(d["aliases"]) if isinstance(first.aliases, tuple) else d["aliases"])
    return [(lm, d) for lm, d in out.values()]


@router.get("/api/places", summary="Place names, merged; with q, the places that match it (the Ask box's matcher)")
def places(state: State,
           q: Annotated[str, Query(max_length=200, description="words naming a place")] = "",
           limit: Annotated[int, Query(ge=1, le=2000)] = 10):
    """Without ``q``: every place once, by name. With ``q``: ``match`` is the place the Ask box's matcher
    (:func:`ctmap.semantic.landmarks.match_landmark`) reads in it among the merged places (or null,
    with ``message`` saying why), and ``places`` the best-scoring ones."""
    uniq = unique_places(state.twin.landmarks)
    if not q.strip():
        return json_response({"places": sorted((d for _, d in uniq), key=lambda d: normalize(d["name"]))[:limit],
                              "match": None})
    ambiguous: list[str] = []
    lms = [lm for lm, _ in uniq]
    hit = match_landmark(q, lms, on_ambiguous=ambiguous.append)
    scores = [landmark_score(q, lm) for lm in lms]
    order = sorted((i for i, sc in enumerate(scores) if sc > 0), key=lambda i: -scores[i])
    match = next((d for lm, d in uniq if lm is hit), None)
    msg = ambiguous[0] if ambiguous else (None if match else f"no place is called '{q}'; pick one from the list, "
                                          "or type x, y in metres")
    return json_response({"places": [uniq[i][1] for i in order[:limit]], "match": match, "message": msg})
