"""Route planning endpoints: ``POST /api/route`` (one GeoJSON Feature) and ``POST /api/compare`` (a
FeatureCollection, one Feature per objective). Points in metres (local frame)."""

from __future__ import annotations

from fastapi import APIRouter

from ....twin import planner
from ..deps import State, ok
from ..limits import check_budget, run_bounded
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
async def route(body: RouteBody, state: State):
    t = state.twin
    check_budget(state.limits, t, [body.objective], body.max_detour)  # search budget (.limits)
    avoid = [{"name": a.name, "polygon": a.polygon} for a in body.avoid]
    r = await run_bounded(state.pool, state.limits, lambda: planner.plan_routes(
        t, tuple(body.start), tuple(body.end), body.objective, mode=body.mode, via=body.via, avoid=avoid,
        **route_options(body))[0])
    return json_response(route_feature(r, t, wgs84=body.wgs84))


@router.post("/api/compare", summary="Every objective for one pair (FeatureCollection)", responses=ok(RouteCollection))
async def compare(body: CompareBody, state: State):
    t = state.twin
    names = body.objectives or list(OBJECTIVE_NAMES)
    opts = route_options(body)
    check_budget(state.limits, t, names, body.max_detour)  # search budget (.limits)
    if planner.resolve_mode(t, body.mode) == "network":
        routes = await run_bounded(state.pool, state.limits, lambda: {
            n: planner.plan_routes(t, tuple(body.start), tuple(body.end), n, mode="network", **opts)[0]
            for n in names})
    elif set(names) == set(OBJECTIVE_NAMES):
        routes = await run_bounded(state.pool, state.limits,
                                   lambda: t.grid().compare(tuple(body.start), tuple(body.end), **opts))
    else:
        routes = await run_bounded(state.pool, state.limits, lambda: {
            n: t.route(tuple(body.start), tuple(body.end), objective=n, **opts) for n in names})
    feats = []
    for name in names:
        r = routes[name]
        r.twin_version = t.version
        feats.append(route_feature(r, t, wgs84=body.wgs84))
    return json_response({"type": "FeatureCollection", "twin_version": t.version, "features": feats})
