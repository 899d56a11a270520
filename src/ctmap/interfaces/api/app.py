"""The FastAPI app over one twin: :func:`create_app` loads and prepares the twin once, then wires the
state, the body limit, the error handlers, the routers of :mod:`ctmap.interfaces.api.routers` and the
web page (``/`` and ``/static``)."""

from __future__ import annotations

import os
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from ..._version import __version__
from ...errors import InvalidQuery
from ...twin.model import Twin
from .responses import error_response
from .deps import MAX_BODY_BYTES, BodyLimitMiddleware, install_error_handlers
from .routers.ask import router as ask_router
from .routers.live import router as live_router
from .routers.routes import router as routes_router
from .routers.twin import router as twin_router
from .state import ServerState

WEB_DIR = Path(__file__).resolve().parent.parent / "web"
# Leaflet and axe-core, installed from npm by scripts/setup.sh into the checkout's .web-vendor/ (git-ignored;
# the package is installed editable), or wherever CTMAP_WEB_VENDOR points (a folder holding node_modules/)
def vendor_dir() -> Path:
    return Path(os.environ.get("CTMAP_WEB_VENDOR") or Path(__file__).resolve().parents[4] / ".web-vendor") / "node_modules"


def create_app(twin_dir: str | Path | None = None, *, twin: Twin | None = None, live_updates: bool = True,
               save_updates: bool = False) -> FastAPI:
    """The FastAPI app serving ``twin_dir`` (or an already loaded ``twin``).

    Loads the twin and prepares it (signal layers, routing grid, compiled kernels, heat map) here, once;
    requests only read. ``live_updates=False`` makes ``POST /api/twin/events`` answer 409 (used when
    several worker processes each hold their own copy of the twin); ``save_updates=True`` writes every
    new version into the twin directory (atomically, with its event log) instead of keeping it in memory.
    """
    if twin is None:
        if twin_dir is None:
            raise InvalidQuery("create_app needs a twin directory or a Twin")
        twin = Twin.load(twin_dir)
    state = ServerState(twin, live_updates=live_updates, save_updates=save_updates)
    app = FastAPI(
        title="CTMap",
        version=__version__,
        description="Connectivity-aware navigation over a radio digital twin. Coordinates are metres in the "
        "twin's local frame (x east, y north, origin at the south-west corner); signal in dBm.",
        docs_url=None,  # FastAPI's Swagger and ReDoc pages load their scripts from a CDN: not here
        redoc_url=None,
    )
    app.state.ctmap = state
    app.add_middleware(BodyLimitMiddleware, max_bytes=MAX_BODY_BYTES)
    install_error_handlers(app)
    for router in (twin_router, routes_router, ask_router, live_router):  # the order of /openapi.json
        app.include_router(router)

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(WEB_DIR / "index.html", media_type="text/html")

    vendor = vendor_dir()
    if vendor.is_dir():
        app.mount("/vendor", StaticFiles(directory=vendor), name="vendor")
    else:
        @app.get("/vendor/{path:path}", include_in_schema=False)
        def vendor_missing(path: str):
            return error_response("MissingDependency", "the web map's libraries (Leaflet, axe-core) are not installed; "
                                  "run scripts/setup.sh once (it installs them from npm)", 404)
    app.mount("/static", StaticFiles(directory=WEB_DIR), name="static")
    return app
