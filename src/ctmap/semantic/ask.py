"""``ask``: a question in words -> a route request -> the planner's (or a route model's) route -> an answer.

Owns the composition of the semantic layer (reading with a provider, endpoints reachable from each
other, the route, the grounded answer, the warnings) and the checks on a proposed model route; the
route model itself is handed in (``route_model``), never imported: :func:`ctmap.ask` supplies the one
of :mod:`ctmap.routelm`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import ndimage
from shapely.geometry import Point, Polygon

from ..errors import CTMapError, InvalidQuery, NoRoute
from ..raster import largest_component, rasterize_heights, walkable_components
from ..routing import Route, path_cost, validate_cells
from ..routing.via import route_via
from ..twin.planner import plan_routes
from .answer import grounded_answer
from .llm import LLMConfig, llm_request, load_config, phrase_answer
from .parser import parse_query
from .request import RouteRequest

PROVIDERS = ("parser", "openai", "routelm")


def read_request(twin, text: str, provider: str = "parser", *, llm=None, client=None) -> tuple[RouteRequest, list[str]]:
    """Turn ``text`` into a RouteRequest with ``provider``; return it and warnings.

    ``openai``: the LLM provider (:mod:`ctmap.semantic.llm`, config ``llm`` = LLMConfig or dict of
    options); any failure of the LLM, or arguments that do not validate, fall back to the offline
    parser with a warning. ``parser`` and ``routelm`` read the query with the offline parser.
    """
    warnings: list[str] = []
    if provider == "openai":
        try:
            cfg = llm if isinstance(llm, LLMConfig) else load_config(**(llm or {}))
            req = llm_request(text, twin, cfg, client=client)
            return req, warnings
        except CTMapError as e:
            warnings.append(f"LLM provider not used ({e}); read the query with the offline parser")
    req = parse_query(text, twin)
    return req, warnings + list(req.assumed)


def reachable_landmarks(twin, request: RouteRequest) -> tuple[RouteRequest, list[str]]:
    """Move landmark endpoints out of enclosed walkable pockets (courtyards) when they cut the route off.

    A landmark's ``cell_m`` is its nearest walkable cell, which for a building can lie in a closed
    courtyard. When the two endpoints are in different 4-connected walkable areas (no route under
    the move rule), each landmark endpoint outside the largest walkable area is moved to the nearest
    cell of that area, with a warning giving the distance. Coordinates typed by the user are never moved.
    """
    c = twin.cell_size
    lab, n = walkable_components(twin.walkable)
    if n <= 1 or not request.landmarks:
        return request, []

    def label(p):
        ix, iy = int(p[0] // c), int(p[1] // c)
        return int(lab[iy, ix]) if 0 <= ix < twin.nx and 0 <= iy < twin.ny else 0

    if label(request.start) == label(request.end) or 0 in (label(request.start), label(request.end)):
        return request, []
    main = largest_component(twin.walkable)
    _, (iy, ix) = ndimage.distance_transform_edt(~main, return_indices=True)
    warnings, moved = [], {}
    for role, name in request.landmarks.items():
        p = request.start if role == "start" else request.end
        if main[int(p[1] // c), int(p[0] // c)]:
            continue
        jx, jy = int(ix[int(p[1] // c), int(p[0] // c)]), int(iy[int(p[1] // c), int(p[0] // c)])
        q = ((jx + 0.5) * c, (jy + 0.5) * c)
        moved[role] = q
        warnings.append(f"{name}'s nearest walkable cell is in an enclosed area; used the nearest street cell "
                        f"({q[0]:.1f}, {q[1]:.1f}), {float(np.hypot(q[0] - p[0], q[1] - p[1])):.0f} m away")
    if not moved:
        return request, []
    return replace(request, start=moved.get("start", request.start), end=moved.get("end", request.end)), warnings


def avoid_mask(twin, request: RouteRequest) -> np.ndarray | None:
    """Cells ``[ny, nx]`` whose centre lies in one of the request's avoid polygons (None when it has none)."""
    if not request.avoid:
        return None
    polys = [Polygon(a["polygon"]) for a in request.avoid]
    return rasterize_heights(polys, [1.0] * len(polys), twin.nx, twin.ny, twin.cell_size) > 0


def _endpoints_outside_avoid(request: RouteRequest) -> None:
    """Refuse a request whose start, destination or a via point lies inside one of its areas to avoid."""
    points = [("the start", request.start, request.landmarks.get("start")),
              ("the destination", request.end, request.landmarks.get("end"))]
    points += [(f"via point {k + 1}", p, None) for k, p in enumerate(request.via)]
    for a in request.avoid:
        poly = Polygon(a["polygon"])
        for what, p, name in points:
            if poly.covers(Point(float(p[0]), float(p[1]))):
                label = f"{what} ({name})" if name else f"{what} ({float(p[0]):g}, {float(p[1]):g})"
                raise InvalidQuery(f"{label} lies inside an area to avoid ({a['name']}): a route there must enter it; "
                                   "avoid another area or choose a point outside it")


def planned_route(twin, request: RouteRequest, *, snap: bool = False):
    """The planner's route for ``request``: through its via points, out of its avoid areas."""
    opts = request.route_options()
    if request.mode == "network":  # "along the streets": the street network's route, via and avoid included
        _endpoints_outside_avoid(request)
        return plan_routes(twin, request.start, request.end, request.objective, mode="network", via=request.via,
                           avoid=request.avoid, **opts)[0]
    if not request.via and not request.avoid:
        return twin.route(request.start, request.end, objective=request.objective, snap=snap, **opts)
    _endpoints_outside_avoid(request)
    blocked = avoid_mask(twin, request)
    try:
        route = route_via(twin.grid(), request.start, request.end, request.objective, via=request.via,
                          blocked=blocked, snap=snap, **opts)
    except NoRoute as e:
        if blocked is None:
            raise
        names = " and ".join(dict.fromkeys(a["name"] for a in request.avoid))
        raise NoRoute(f"no route avoids {names}: without it the points are cut off from each other ({e.message}); "
                      "avoid a smaller area or choose other points") from None
    route.twin_version = twin.version
    if blocked is not None and blocked[route.cells[:, 1], route.cells[:, 0]].any():  # never, by construction
        raise CTMapError("internal error: the route enters an area to avoid")
    return route


def _model_route(twin, request: RouteRequest, route_model, model_dir, decoding: str, warnings: list[str]):
    """The route model's route for ``request``, validated; None (with a warning) to fall back to the planner.

    ``route_model(twin, start_cell, end_cell)`` proposes the route as cells ``(ix, iy)``; it is
    asked only for strongest-signal queries without a detour limit or a signal floor.
    """
    grid = twin.grid()
    c = grid.cell_size
    s = (int(request.start[0] // c), int(request.start[1] // c))
    d = (int(request.end[0] // c), int(request.end[1] // c))
    if request.objective != "inverse-signal" or request.max_detour is not None or request.threshold_dbm is not None:
        warnings.append("the route model answers strongest-signal queries only; the planner answered this one")
        return None
    if request.via or request.avoid:
        warnings.append("the route model does not take via points or areas to avoid; the planner answered this one")
        return None
    if route_model is None:
        if model_dir is None:
            warnings.append("no route model given (model_dir); the planner answered")
        else:
            warnings.append("no route model given (route_model; ctmap.ask loads the one in model_dir); "
                            "the planner answered")
        return None
    try:
        cells = np.asarray(route_model(twin, s, d), dtype=np.int64).reshape(-1, 2)
    except CTMapError as e:
        warnings.append(f"route model unavailable ({e}); the planner answered")
        return None
    except (ImportError, OSError, ValueError, RuntimeError) as e:
        warnings.append(f"route model unavailable ({type(e).__name__}: {e}); the planner answered")
        return None
    reason = validate_cells(grid, cells)
    if reason is None and (tuple(cells[0]) != s or tuple(cells[-1]) != d):
        reason = "wrong_endpoints"
    if reason is not None:
        warnings.append(f"the route model's route was invalid ({reason}); the planner answered")
        return None
    route = Route(grid, "inverse-signal", cells, path_cost(grid, cells, "inverse-signal"),
                  info={"source": "routelm", "decoding": decoding})
    route.twin_version = twin.version
    return route


def ask(twin, text: str, provider: str = "parser", *, snap: bool = False, llm=None, client=None,
        model_dir=None, decoding: str = "constrained", phrase: bool = False, route_model=None) -> dict:
    """Answer a route question on ``twin``.

    Returns ``{"request", "route", "answer", "warnings"}``: the request (:meth:`RouteRequest.to_dict`),
    the route (:meth:`ctmap.routing.Route.to_dict`, the JSON of ``ctmap route --json``), a grounded
    answer comparing it with the shortest route, and warnings (defaults assumed, fallbacks taken).

    ``provider``: ``parser`` (offline, default), ``openai`` (an OpenAI-compatible LLM reads the query;
    ``llm`` = LLMConfig or options; ``phrase=True`` also lets it rephrase the answer, kept only when
    it changes no number), ``routelm`` (``route_model(twin, start_cell, end_cell) -> cells`` proposes
    the route; an invalid or unavailable model, or none given, falls back to the planner with a
    warning). This layer loads no route model: :func:`ctmap.ask` takes ``model_dir`` and ``decoding``
    (as in :func:`ctmap.routelm.generate_route`) and passes the route model of ``model_dir``; here
    ``decoding`` is only recorded in the route's info. Errors: NotUnderstood, OutOfBounds,
    InsideBuilding, NoRoute.
    """
    if provider not in PROVIDERS:
        raise InvalidQuery(f"unknown provider '{provider}'; choose one of {', '.join(PROVIDERS)}")
    request, warnings = read_request(twin, text, provider, llm=llm, client=client)
    request, notes = reachable_landmarks(twin, request)
    warnings += notes
    route = None
    if provider == "routelm":
        route = _model_route(twin, request, route_model, model_dir, decoding, warnings)
    if route is None:
        route = planned_route(twin, request, snap=snap)
    for role in ("start", "end"):
        moved = float(route.snap.get(f"{role}_m", 0.0))
        if moved > 0:
            warnings.append(f"the {role} moved {moved:.1f} m onto the nearest street" if request.mode == "network" else
                            f"the {role} was inside a building or off the map; moved {moved:.1f} m to the nearest walkable cell")
    legs = route.info.get("legs") or []
    if route.objective != request.objective or any(leg["objective"] != request.objective for leg in legs):
        warnings.append(f"the {request.objective} route was more than {100 * (request.max_detour or 0):.0f}% longer "
                        f"than the shortest; used the balanced route that fits (lambda {route.info.get('lam', 0):.3g})")
    threshold = {"threshold_dbm": request.threshold_dbm} if request.threshold_dbm is not None else {}
    if request.mode == "network":
        shortest = plan_routes(twin, request.start, request.end, "shortest", mode="network", **threshold)[0]
    else:
        shortest = twin.route(request.start, request.end, objective="shortest", snap=snap, **threshold)
    source = "route model" if route.info.get("source") == "routelm" else ""
    answer = grounded_answer(twin, route, shortest, request, source=source)
    if phrase and provider == "openai":
        try:
            cfg = llm if isinstance(llm, LLMConfig) else load_config(**(llm or {}))
            better = phrase_answer(answer, cfg, client=client)
        except CTMapError:
            better = None
        if better is None:
            warnings.append("the LLM's phrasing was not used (it failed or changed a number)")
        else:
            answer = better
    return {"request": request.to_dict(), "route": route.to_dict(), "answer": answer, "warnings": warnings}
