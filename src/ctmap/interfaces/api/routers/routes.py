"""Route planning endpoints: ``POST /api/route`` (one GeoJSON Feature) and ``POST /api/compare`` (a
FeatureCollection, one Feature per objective). Points in metres (local frame)."""

from __future__ import annotations

from fastapi import APIRouter

from ..deps import State, ok
from ..render import route_feature
from ..responses import json_response
from ..schemas import OBJECTIVE_NAMES, CompareBody, RouteBody, RouteCollection, RouteFeature, RouteOptions

router = APIRouter()


def route_options(body: RouteOptions) -> dict:
    """Keyword options of :meth:`ctmap.routing.Grid.route` from a request body."""
    return {
        "threshold_dbm": body.threshold_dbm,
        "max_detour": body.max_detour,
        "lam": body.lam,
        "snap": body.snap,
        "snap_radius": body.snap_radius,
    }


@router.post("/api/route", summary="One route as a GeoJSON Feature", responses=ok(RouteFeature))
async def route(body: RouteBody, state: State):  # inline: CPU-bound and GIL-bound, so a thread would only add overhead
    t = state.twin
    r = t.route(tuple(body.start), tuple(body.end), objective=body.objective, **route_options(body))
    return json_response(route_feature(r, t, wgs84=body.wgs84))


@router.post("/api/compare", summary="Every objective for one pair (FeatureCollection)", responses=ok(RouteCollection))
async def compare(body: CompareBody, state: State):
    t = state.twin
    names = body.objectives or list(OBJECTIVE_NAMES)
    opts = route_options(body)
    if set(names) == set(OBJECTIVE_NAMES):
        routes = t.grid().compare(tuple(body.start), tuple(body.end), **opts)
    else:
        routes = {n: t.route(tuple(body.start), tuple(body.end), objective=n, **opts) for n in names}
    feats = []
    for name in names:
        r = routes[name]
        r.twin_version = t.version
        feats.append(route_feature(r, t, wgs84=body.wgs84))
    return json_response({"type": "FeatureCollection", "twin_version": t.version, "features": feats})
