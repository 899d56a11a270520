"""``ask``: a question in words -> a route request -> the planner's (or route model's) route -> an answer."""

from __future__ import annotations

import numpy as np

from ..errors import CTMapError, InvalidQuery
from .answer import grounded_answer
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
        from .llm import LLMConfig, llm_request, load_config

        try:
            cfg = llm if isinstance(llm, LLMConfig) else load_config(**(llm or {}))
            req = llm_request(text, twin, cfg, client=client)
            return req, warnings
        except CTMapError as e:
            warnings.append(f"LLM provider not used ({e}); read the query with the offline parser")
    req = parse_query(text, twin)
    return req, warnings + list(req.assumed)


def _routelm_route(twin, request: RouteRequest, model_dir, decoding: str, warnings: list[str]):
    """The route model's route for ``request``, validated; None (with a warning) to fall back to the planner."""
    from ..routing import Route, path_cost, validate_cells

    grid = twin.grid()
    c = grid.cell_size
    s = (int(request.start[0] // c), int(request.start[1] // c))
    d = (int(request.end[0] // c), int(request.end[1] // c))
    if request.objective != "inverse-signal" or request.max_detour is not None or request.threshold_dbm is not None:
        warnings.append("the route model answers strongest-signal queries only; the planner answered this one")
        return None
    if model_dir is None:
        warnings.append("no route model given (model_dir); the planner answered")
        return None
    try:
        from ..routelm import generate_route

        cells = np.asarray(generate_route(model_dir, twin, s, d, decoding=decoding), dtype=np.int64).reshape(-1, 2)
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
        model_dir=None, decoding: str = "constrained", phrase: bool = False) -> dict:
    """Answer a route question on ``twin``.

    Returns ``{"request", "route", "answer", "warnings"}``: the request (:meth:`RouteRequest.to_dict`),
    the route (:meth:`ctmap.routing.Route.to_dict`, the JSON of ``ctmap route --json``), a grounded
    answer comparing it with the shortest route, and warnings (defaults assumed, fallbacks taken).

    ``provider``: ``parser`` (offline, default), ``openai`` (an OpenAI-compatible LLM reads the query;
    ``llm`` = LLMConfig or options; ``phrase=True`` also lets it rephrase the answer, kept only when
    it changes no number), ``routelm`` (the route language model in ``model_dir`` proposes the route,
    ``decoding`` as in :func:`ctmap.routelm.generate_route`; an invalid or unavailable model falls
    back to the planner with a warning). Errors: NotUnderstood, OutOfBounds, InsideBuilding, NoRoute.
    """
    if provider not in PROVIDERS:
        raise InvalidQuery(f"unknown provider '{provider}'; choose one of {', '.join(PROVIDERS)}")
    request, warnings = read_request(twin, text, provider, llm=llm, client=client)
    opts = request.route_options()
    route = None
    if provider == "routelm":
        route = _routelm_route(twin, request, model_dir, decoding, warnings)
    if route is None:
        route = twin.route(request.start, request.end, objective=request.objective, snap=snap, **opts)
    for role in ("start", "end"):
        moved = float(route.snap.get(f"{role}_m", 0.0))
        if moved > 0:
            warnings.append(f"the {role} was inside a building or off the map; moved {moved:.1f} m to the nearest walkable cell")
    if route.objective != request.objective:
        warnings.append(f"the {request.objective} route was more than {100 * (request.max_detour or 0):.0f}% longer "
                        f"than the shortest; used the balanced route that fits (lambda {route.info.get('lam', 0):.3g})")
    threshold = {"threshold_dbm": request.threshold_dbm} if request.threshold_dbm is not None else {}
    shortest = twin.route(request.start, request.end, objective="shortest", snap=snap, **threshold)
    source = "route model" if route.info.get("source") == "routelm" else ""
    answer = grounded_answer(twin, route, shortest, request, source=source)
    if phrase and provider == "openai":
        from .llm import LLMConfig, load_config, phrase_answer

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
