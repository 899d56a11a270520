"""The FastAPI app over one twin: :func:`create_app` loads and prepares the twin once, then wires the
state, the request gate (snapshot, rate limit, write credentials, access log), the body limit, the
error handlers, the routers of :mod:`ctmap.interfaces.api.routers` and the web page (``/`` and
``/static``)."""

from __future__ import annotations

import os
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from ..._version import __version__
from ...errors import InvalidQuery
from ...twin.model import Twin
from .accesslog import AccessLog
from .deps import MAX_BODY_BYTES, BodyLimitMiddleware, install_error_handlers
from .gate import RequestGate
from .limits import DEFAULT_MAX_SEARCH_CELLS, DEFAULT_TIMEOUT_S, Limits, RateLimiter, SearchPool
from .routers.ask import router as ask_router
from .routers.live import router as live_router
from .routers.routes import router as routes_router
from .responses import error_response
from .routers.twin import router as twin_router
from .security import WriteAuth, declare_security
from .state import ServerState

WEB_DIR = Path(__file__).resolve().parent.parent / "web"
# Leaflet and axe-core, installed from npm by scripts/setup.sh into the checkout's .web-vendor/ (git-ignored;
# the package is installed editable), or wherever CTMAP_WEB_VENDOR points (a folder holding node_modules/)
def vendor_dir() -> Path:
    return Path(os.environ.get("CTMAP_WEB_VENDOR") or Path(__file__).resolve().parents[4] / ".web-vendor") / "node_modules"


def create_app(twin_dir: str | Path | None = None, *, twin: Twin | None = None, live_updates: bool = True,
               save_updates: bool = False, tokens=(), allow_anonymous_writes: bool = False,
               rate_limit: float = 0.0, max_search_cells: int | None = DEFAULT_MAX_SEARCH_CELLS,
               request_timeout: float | None = DEFAULT_TIMEOUT_S, access_log: str | Path | None = None,
               shared_log: bool = False, workers: int = 1, follow_interval: float | None = None) -> FastAPI:
    """The FastAPI app serving ``twin_dir`` (or an already loaded ``twin``).

    Loads the twin and prepares it (signal layers, routing grid, compiled kernels, heat map) here, once;
    requests only read. Writes (:data:`~ctmap.interfaces.api.security.WRITE_ROUTES`) need one of
    ``tokens`` as a bearer token, or ``allow_anonymous_writes=True`` (the caller's choice here;
    :func:`~ctmap.interfaces.api.serve` allows it on loopback addresses only); with neither they are
    403 ``WritesDisabled``. ``rate_limit`` is requests per second per client (0: off; with ``workers``
    worker processes each holds ``rate_limit / workers``); ``max_search_cells`` and ``request_timeout``
    are the per-request search budget (:mod:`.limits`; None: off); ``access_log`` a JSON-lines file
    (``"-"``: stderr). ``live_updates=False`` makes writes answer 409; ``save_updates=True`` writes every
    new version into the twin directory (atomically, with its event log) instead of keeping it in
    memory; ``shared_log=True`` (several workers over ``twin_dir``) saves updates there and follows the
    versions other workers save (:mod:`.follow`).
    """
    if twin is None:
        if twin_dir is None:
            raise InvalidQuery("create_app needs a twin directory or a Twin")
        twin = Twin.load(twin_dir)
    if shared_log and twin_dir is None:
        raise InvalidQuery("shared_log needs the twin directory that the workers share")
    auth = WriteAuth(tuple(tokens), anonymous=allow_anonymous_writes)
    state = ServerState(twin, live_updates=live_updates, save_updates=save_updates,
                        shared_dir=twin_dir if shared_log else None)
    state.auth = auth
    state.workers = max(1, int(workers))
    state.limits = Limits(rate=rate_limit, max_search_cells=max_search_cells, timeout_s=request_timeout)
    state.limiter = RateLimiter(rate_limit / state.workers) if rate_limit and rate_limit > 0 else None
    state.pool = SearchPool()
    state.access_log = AccessLog(access_log) if access_log else None
    app = FastAPI(
        title="CTMap",
        version=__version__,
        description="Connectivity-aware navigation over a radio digital twin. Coordinates are metres in the "
        "twin's local frame (x east, y north, origin at the south-west corner); signal in dBm. Reads are "
        "open; writes (live updates, rollback) need 'Authorization: Bearer TOKEN'. Every answer carries "
        "X-CTMap-Twin-Version (the version it was computed on) and X-CTMap-Worker.",
        docs_url=None,  # FastAPI's Swagger and ReDoc pages load their scripts from a CDN: not here
        redoc_url=None,
    )
    app.state.ctmap = state
    app.add_middleware(BodyLimitMiddleware, max_bytes=MAX_BODY_BYTES)
    app.add_middleware(RequestGate, state=state)  # outermost: before the body is read
    install_error_handlers(app)
    for router in (twin_router, routes_router, ask_router, live_router):  # the order of /openapi.json
        app.include_router(router)
    base_openapi = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = declare_security(base_openapi())
        return app.openapi_schema

    app.openapi = openapi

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
    if shared_log:
        state.follow(follow_interval)  # a daemon thread: it ends with the process
    return app
