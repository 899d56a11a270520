"""The CTMap REST API: a FastAPI app over one twin, and the web map at ``/``.

:func:`create_app` loads the twin once, builds the routing grid (and warms the compiled kernels) at
start-up, renders the heat map once per twin version, and then serves:

- ``GET /api/health``; ``GET /api/twin`` (= ``ctmap twin info --json``); ``GET /api/twin/heatmap.png``
  (best server, or ``?bs=NAME``); ``GET /api/twin/buildings`` (GeoJSON, local frame);
  ``GET /api/twin/landmarks``; ``GET /api/twin/rss?x=&y=`` (RSS at a point); ``GET /api/twin/layers``
  (the RSS grid, compactly, for the page's hover readout and profiles).
- ``POST /api/route`` -> GeoJSON Feature; ``POST /api/compare`` -> FeatureCollection (every objective);
  ``POST /api/ask`` -> the object of ``ctmap ask --json``; ``POST /api/twin/events`` -> live updates.

Units: metres in the local frame (x east, y north, origin at the south-west corner of the map), dBm for
power. Errors are JSON ``{"code": WORD, "message": sentence}`` with a 4xx status and the code words of
the CLI (``InvalidQuery``, ``OutOfBounds``, ``InsideBuilding``, ``NoRoute``, ``NotUnderstood``,
``TooBig``, ``InvalidEvent``); malformed requests never produce a 5xx.

The package: :mod:`.schemas` (request bodies and answers), :mod:`.render` (heat map, layers, GeoJSON),
:mod:`.responses` (JSON answers), :mod:`.state` (the served twin, live updates), :mod:`.deps` (state
dependency, body limit, error handlers), :mod:`.routers` (the endpoints, one router per area),
:mod:`.app` (:func:`create_app`) and :mod:`.server` (:func:`serve`, workers, sockets). The names below
are re-exported so that ``from ctmap.interfaces.api import create_app, serve`` keeps working.
"""

from __future__ import annotations

from .app import WEB_DIR, create_app
from .deps import MAX_BODY_BYTES, BodyLimitMiddleware
from .render import (
    BUILDING_RGBA,
    COLORMAP,
    COLORMAP_STOPS,
    MAX_LAYER_CELLS,
    NO_SIGNAL_RGBA,
    color_scale,
    colormap_lut,
    layers_payload,
    render_heatmap_png,
    route_feature,
    rss_at,
)
from .responses import error_response, json_response, jsonable
from .schemas import (
    COORD_LIMIT_M,
    MAX_REPLAN,
    OBJECTIVE_NAMES,
    AddObstacle,
    AskAnswer,
    AskBody,
    Box,
    CompareBody,
    DisableBs,
    EnableBs,
    ErrorBody,
    EventsBody,
    Health,
    MoveBs,
    PointRss,
    RemoveObstacle,
    RollbackBody,
    RouteBody,
    RouteCollection,
    RouteFeature,
    RouteOptions,
    RouteSpec,
    SetPower,
    UpdateAnswer,
)
from .server import KEEP_ALIVE_S, serve
from .state import PREPARED_OBJECTIVES, ServerState, apply_update, prepare_twin

__all__ = [
    "BUILDING_RGBA", "COLORMAP", "COLORMAP_STOPS", "COORD_LIMIT_M", "KEEP_ALIVE_S", "MAX_BODY_BYTES",
    "MAX_LAYER_CELLS", "MAX_REPLAN", "NO_SIGNAL_RGBA", "OBJECTIVE_NAMES", "PREPARED_OBJECTIVES", "WEB_DIR",
    "BodyLimitMiddleware", "ServerState", "apply_update", "color_scale", "colormap_lut", "create_app",
    "error_response", "json_response", "jsonable", "layers_payload", "prepare_twin", "render_heatmap_png",
    "route_feature", "rss_at", "serve",
    # request and answer models (ctmap.interfaces.api.schemas)
    "AddObstacle", "AskAnswer", "AskBody", "Box", "CompareBody", "DisableBs", "EnableBs", "ErrorBody",
    "EventsBody", "Health", "MoveBs", "PointRss", "RemoveObstacle", "RollbackBody", "RouteBody",
    "RouteCollection", "RouteFeature", "RouteOptions", "RouteSpec", "SetPower", "UpdateAnswer",
]
