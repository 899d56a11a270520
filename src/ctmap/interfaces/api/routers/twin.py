"""Read-only endpoints over the served twin: health, facts, heat map, buildings, landmarks, RSS at a
point and the compact signal layers of the page. Coordinates in metres (local frame), signal in dBm."""

from __future__ import annotations

import gzip
import os
import time
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from ...._version import __version__
from ..deps import ERR, State, ok
from ..render import rss_at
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
