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
"""

from __future__ import annotations

import base64
import functools
import gzip
import io
import json
import logging
import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from ..errors import CTMapError, InvalidQuery, TooBig
from ..routing import OBJECTIVES
from ..twin.model import Twin

log = logging.getLogger("ctmap.api")

WEB_DIR = Path(__file__).resolve().parent / "web"
MAX_BODY_BYTES = 64 * 1024  # largest accepted request body
COORD_LIMIT_M = 1.0e6  # |x|, |y| accepted by the schema; points off the map then get OutOfBounds
MAX_REPLAN = 10  # routes re-planned with one event request
COLORMAP = "viridis"
COLORMAP_STOPS = 64
BUILDING_RGBA = (205, 205, 212, 255)  # non-walkable cells on the heat map
NO_SIGNAL_RGBA = (72, 72, 80, 255)  # walkable cells that no enabled BS reaches

OBJECTIVE_NAMES: tuple[str, ...] = tuple(OBJECTIVES)
ObjectiveName = Literal[OBJECTIVE_NAMES]  # type: ignore[valid-type]

# ----------------------------------------------------------------------------- request models
Coord = Annotated[float, Field(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False)]
Point = Annotated[list[Coord], Field(min_length=2, max_length=2, description="[x, y] in metres, local frame")]
Point3 = Annotated[list[Coord], Field(min_length=3, max_length=3, description="[x, y, z] in metres, local frame")]
BsName = Annotated[str, Field(min_length=1, max_length=64, description="base-station name")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class RouteOptions(_Strict):
    """Options shared by every route request (see :meth:`ctmap.routing.Grid.route`)."""

    threshold_dbm: float = Field(-100.0, ge=-200.0, le=50.0, description="outage threshold T, dBm")
    max_detour: float | None = Field(
        None, ge=0.0, le=10.0, description="at most this share longer than the shortest route (0.2 = +20%)"
    )
    lam: float = Field(1.0, ge=0.0, le=1.0e4, description="lambda of the balanced objective")
    snap: bool = Field(False, description="move a point inside a building to the nearest walkable cell")
    snap_radius: float = Field(25.0, gt=0.0, le=500.0, description="largest snap distance, metres")
    wgs84: bool = Field(False, description="also return the geometry in WGS84 (georeferenced twins only)")


class RouteBody(RouteOptions):
    start: Point
    end: Point
    objective: ObjectiveName = "inverse-signal"


class CompareBody(RouteOptions):
    start: Point
    end: Point
    objectives: list[ObjectiveName] | None = Field(
        None, min_length=1, max_length=len(OBJECTIVE_NAMES), description="default: every objective"
    )


class AskBody(_Strict):
    query: str = Field(min_length=1, max_length=500, description="a route request in words")
    snap: bool = Field(False, description="move a point inside a building to the nearest walkable cell")


class SetPower(_Strict):
    type: Literal["set_power"]
    bs: BsName
    power_dbm: float = Field(ge=-30.0, le=80.0)


class DisableBs(_Strict):
    type: Literal["disable_bs"]
    bs: BsName


class EnableBs(_Strict):
    type: Literal["enable_bs"]
    bs: BsName


class MoveBs(_Strict):
    type: Literal["move_bs"]
    bs: BsName
    position_m: Point3
    look_at_m: Point3 | None = None


class Box(_Strict):
    center_m: Point
    size_m: list[Annotated[float, Field(gt=0.0, le=1000.0)]] = Field(
        min_length=3, max_length=3, description="[width, depth, height] metres"
    )
    yaw_deg: float = Field(0.0, ge=-360.0, le=360.0)


ObstacleName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class AddObstacle(_Strict):
    type: Literal["add_obstacle"]
    name: ObstacleName
    polygon_m: list[Point] | None = Field(None, min_length=3, max_length=200)
    box: Box | None = None
    height_m: float | None = Field(None, gt=0.0, le=500.0)
    material: str = Field("metal", min_length=1, max_length=32)


class RemoveObstacle(_Strict):
    type: Literal["remove_obstacle"]
    name: ObstacleName


Event = Annotated[
    Union[SetPower, DisableBs, EnableBs, MoveBs, AddObstacle, RemoveObstacle], Field(discriminator="type")
]


class RouteSpec(_Strict):
    start: Point
    end: Point
    objective: ObjectiveName = "inverse-signal"


class EventsBody(_Strict):
    events: list[Event] = Field(min_length=1, max_length=16)
    replan: list[RouteSpec] = Field(default_factory=list, max_length=MAX_REPLAN)


class RollbackBody(_Strict):
    version: int = Field(ge=1, le=1_000_000, description="the version whose maps to restore")
    replan: list[RouteSpec] = Field(default_factory=list, max_length=MAX_REPLAN)


# ----------------------------------------------------------------------------- response models
# They document the answers in /openapi.json (and the fuzz test checks answers against them); the
# handlers build plain JSON themselves, for speed.
Num = float | None  # null where a value does not exist (e.g. no signal layer)


class ErrorBody(BaseModel):
    code: str = Field(description="a stable word: InvalidQuery, OutOfBounds, InsideBuilding, NoRoute, ...")
    message: str = Field(description="what is wrong and what to do about it")
    details: dict[str, Any] | None = None


class LineString(BaseModel):
    type: Literal["LineString"]
    coordinates: list[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(min_length=2)


class RouteProperties(BaseModel):
    objective: ObjectiveName
    cost: Num
    stats: dict[str, Num] = Field(description="the statistics of ctmap route --json (metres, dBm, mW)")
    snap: dict[str, float] = Field(description="how far start and end were moved, metres")
    twin_version: int
    rss_dbm: list[Num] = Field(description="RSS at each point of the geometry, dBm")
    distance_m: list[float] = Field(description="distance along the route at each point, metres")
    wgs84: LineString | None = Field(None, description="the geometry as (lon, lat), when asked for")


class RouteFeature(BaseModel):
    type: Literal["Feature"]
    geometry: LineString
    properties: RouteProperties


class RouteCollection(BaseModel):
    type: Literal["FeatureCollection"]
    twin_version: int
    features: list[RouteFeature]


class Health(BaseModel):
    status: Literal["ok"]
    ctmap_version: str
    twin: str
    twin_version: int
    uptime_s: float
    live_updates: bool
    pid: int


class PointRss(BaseModel):
    x: float
    y: float
    cell: list[int]
    walkable: bool
    rss_dbm: float
    covered: bool
    serving_bs: str | None
    sinr_db: float
    per_bs_dbm: dict[str, float]
    twin_version: int


class AskAnswer(BaseModel):
    request: dict[str, Any]
    route: dict[str, Any] | None
    answer: str
    warnings: list[str]


class UpdateAnswer(BaseModel):
    twin_version: int
    previous_version: int
    applied: list[dict[str, Any]] = Field(description="the update engine's record of each event")
    update_s: float
    replan_s: float
    routes: list[dict[str, Any]] = Field(description="re-planned routes: changed, deltas, the new route")
    changed: int
    base_stations: list[dict[str, Any]]


# ----------------------------------------------------------------------------- JSON helpers
def jsonable(obj: Any) -> Any:
    """Plain JSON types for ``obj``: numpy scalars/arrays unpacked, non-finite floats -> None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):  # fast path: one tolist() per array
        if obj.dtype.kind == "f" and not np.isfinite(obj).all():
            obj = np.where(np.isfinite(obj), obj, None)
        elif obj.dtype.kind not in "fiub":
            return jsonable(obj.tolist())
        return obj.tolist()
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "to_dict"):
        return jsonable(obj.to_dict())
    return str(obj)


def json_response(obj: Any, status_code: int = 200) -> Response:
    """A JSON response that never fails on numpy types or NaN (they become numbers / null)."""
    body = json.dumps(jsonable(obj), separators=(",", ":"), allow_nan=False)
    # X-CTMap-Worker: which server process answered (to check load balancing over --workers)
    return Response(body, status_code=status_code, media_type="application/json",
                    headers={"X-CTMap-Worker": str(os.getpid())})


def error_response(code: str, message: str, status_code: int, details: dict | None = None) -> Response:
    """The one error shape of the API: ``{"code", "message"}`` (plus ``details`` when known)."""
    out = {"code": code, "message": message}
    if details:
        out["details"] = details
    return json_response(out, status_code)


# ----------------------------------------------------------------------------- heat map
def color_scale(twin: Twin) -> dict:
    """The heat map's colour range in dBm, fixed at start-up so that live updates stay comparable.

    ``vmin`` is the 2nd and ``vmax`` the 99.8th percentile of the RSS over covered walkable cells,
    rounded outwards to 5 dB; ``floor_dbm`` is the twin's value for "no signal".
    """
    rss = twin.rss_dbm[twin.walkable & twin.covered]
    if rss.size == 0:
        lo, hi = -120.0, -40.0
    else:
        lo = 5.0 * math.floor(float(np.percentile(rss, 2.0)) / 5.0)
        hi = 5.0 * math.ceil(float(np.percentile(rss, 99.8)) / 5.0)
        if hi <= lo:
            hi = lo + 5.0
    return {"vmin_dbm": lo, "vmax_dbm": hi, "floor_dbm": twin.rss_floor_dbm}


@functools.lru_cache(maxsize=4)
def colormap_lut(n: int = 256) -> np.ndarray:
    """``[n, 4]`` uint8 RGBA lookup table of the heat map's colour map (low signal first; read-only)."""
    import matplotlib

    lut = (matplotlib.colormaps[COLORMAP](np.linspace(0.0, 1.0, n)) * 255).round().astype(np.uint8)
    lut.setflags(write=False)
    return lut


def render_heatmap_png(rss_dbm: np.ndarray, walkable: np.ndarray, covered: np.ndarray, scale: dict) -> bytes:
    """PNG of an RSS layer ``[ny, nx]`` in dBm: one pixel per cell, north up (row 0 is south).

    Walkable covered cells take the colour map over ``[vmin_dbm, vmax_dbm]`` (clipped); buildings are
    :data:`BUILDING_RGBA`, walkable cells with no signal :data:`NO_SIGNAL_RGBA`.
    """
    from PIL import Image

    lut = colormap_lut(256)
    t = (np.asarray(rss_dbm, dtype=np.float64) - scale["vmin_dbm"]) / (scale["vmax_dbm"] - scale["vmin_dbm"])
    idx = np.clip(np.nan_to_num(t, nan=0.0) * 255.0, 0, 255).round().astype(np.uint8)
    rgba = lut[idx]
    rgba[walkable & ~covered] = NO_SIGNAL_RGBA
    rgba[~walkable] = BUILDING_RGBA
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba[::-1]), "RGBA").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


MAX_LAYER_CELLS = 2_000_000  # larger grids are sampled for the page (every k-th cell each way)


def layers_payload(twin: Twin, scale: dict) -> dict:
    """The signal grid for the page, compactly: base64 of little-endian arrays in ``[iy, ix]`` order.

    ``rss_cdbm``: int16 best-server RSS in hundredths of a dBm; ``serving``: int8 index of the serving BS
    (-1 none); ``walkable``: uint8 0/1. Row 0 is the southmost row. Grids over :data:`MAX_LAYER_CELLS`
    are sampled at the centre of every ``stride`` x ``stride`` block (``cell_size_m`` is then the block
    size); ``width_m`` and ``height_m`` are always the map's true extent.
    """

    def b64(a: np.ndarray) -> str:
        return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")

    k = max(1, math.ceil(math.sqrt(twin.nx * twin.ny / MAX_LAYER_CELLS)))
    pick = (slice(k // 2, None, k), slice(k // 2, None, k))
    rss = twin.rss_dbm[pick]
    cdbm = np.clip(np.round(rss.astype(np.float64) * 100.0), -32768, 32767).astype("<i2")
    return {
        "version": twin.version,
        "nx": int(rss.shape[1]),
        "ny": int(rss.shape[0]),
        "stride": k,
        "cell_size_m": twin.cell_size * k,
        "width_m": twin.nx * twin.cell_size,
        "height_m": twin.ny * twin.cell_size,
        "scale": scale,
        "colormap": ["#%02x%02x%02x" % tuple(int(v) for v in c[:3]) for c in colormap_lut(COLORMAP_STOPS)],
        "building_rgba": list(BUILDING_RGBA),
        "no_signal_rgba": list(NO_SIGNAL_RGBA),
        "base_stations": [bs.name for bs in twin.base_stations],
        "rss_cdbm": b64(cdbm),
        "serving": b64(twin.serving_bs[pick].astype("i1")),
        "walkable": b64(twin.walkable[pick].astype("u1")),
    }


# ----------------------------------------------------------------------------- routes as GeoJSON
def route_feature(route, twin: Twin, *, wgs84: bool = False) -> dict:
    """GeoJSON Feature of a :class:`ctmap.routing.Route`.

    ``geometry``: LineString of cell centres in local metres. ``properties``: the JSON of
    ``ctmap route --json`` without the path (``objective``, ``cost``, ``stats``, ``snap``,
    ``twin_version``), plus ``rss_dbm`` (per point) and ``distance_m`` (cumulative, metres) for RSS
    profiles, and, with ``wgs84``, ``wgs84`` = the same LineString as (lon, lat).
    """
    path = np.asarray(route.path_m, dtype=np.float64).reshape(-1, 2)
    steps = np.hypot(*np.diff(path, axis=0).T) if len(path) > 1 else np.zeros(0)
    # the fields of Route.to_dict() but the path (its list of lists costs 0.6 ms per request to build)
    props = {
        "objective": route.objective,
        "cost": route.cost,
        "stats": dict(route.stats),
        "snap": {"start_m": float(route.snap["start_m"]), "end_m": float(route.snap["end_m"])},
        "twin_version": route.twin_version if route.twin_version is not None else twin.version,
    }
    rss = np.round(np.asarray(route.rss_dbm, dtype=np.float64), 2)
    dist = np.round(np.concatenate([[0.0], np.cumsum(steps)]), 3)
    if len(path) == 1:  # start and end in one cell: a LineString needs two positions
        path, rss, dist = np.repeat(path, 2, axis=0), np.repeat(rss, 2), np.repeat(dist, 2)
    props["rss_dbm"] = rss
    props["distance_m"] = dist
    if wgs84:
        props["wgs84"] = {"type": "LineString", "coordinates": twin.local_to_wgs84(path)}
    return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": path}, "properties": props}


def _route_options(body: RouteOptions) -> dict:
    """Keyword options of :meth:`ctmap.routing.Grid.route` from a request body."""
    return {
        "threshold_dbm": body.threshold_dbm,
        "max_detour": body.max_detour,
        "lam": body.lam,
        "snap": body.snap,
        "snap_radius": body.snap_radius,
    }


# ----------------------------------------------------------------------------- server state
class ServerState:
    """The twin being served and what was derived from it once (grid, heat maps, colour scale).

    Requests read :attr:`twin`, which is never edited: a live update edits :attr:`master` (through the
    update engine, under :attr:`update_lock`) and then publishes a prepared snapshot copy of it, so a
    request that started on one version finishes on it and readers never take a lock.
    """

    def __init__(self, twin: Twin, *, live_updates: bool = True, save_updates: bool = False):
        self.twin = twin  # what requests read: replaced, never edited
        self.save_updates = save_updates
        self.master = twin.copy() if live_updates else None  # what the update engine edits in place
        self.live_updates = live_updates
        self.started = time.time()
        self.scale = color_scale(twin)
        self.update_lock = threading.Lock()
        self._png: dict[tuple[int, str], bytes] = {}
        self._layers: dict[int, bytes] = {}
        self._background: threading.Thread | None = None
        prepare_twin(twin)
        self.render(twin)

    def render(self, twin: Twin, *, per_bs: bool = True) -> None:
        """Render what the page loads for ``twin``: the best-server heat map, the layers payload and
        (``per_bs``) each BS's heat map, so that no request pays for it."""
        for bs in [None, *(b.name for b in twin.base_stations if per_bs)]:
            self.heatmap_png(twin, bs)
        self.layers_gzip(twin)

    def publish(self, master: Twin) -> Twin:
        """Serve a snapshot copy of ``master`` from now on (grid built, kernels warm); returns it."""
        snap = master.copy()
        prepare_twin(snap, landmarks=False, warm=False)  # kernels are compiled already
        self.render(snap, per_bs=False)  # per-BS maps of a new version: on first request
        self.twin = snap
        return snap

    def prepare_in_background(self, twin: Twin) -> threading.Thread:
        """Build the landmark preprocessing for ``twin`` on a copy in a thread, then serve the copy if
        ``twin`` is still the current one (so an update answers at once and queries speed up soon after)."""

        def work():
            ready = twin.copy()
            prepare_twin(ready, warm=False)
            with self.update_lock:
                if self.twin is twin:
                    self.twin = ready

        th = threading.Thread(target=work, name="ctmap-prepare", daemon=True)
        th.start()
        self._background = th
        return th

    def heatmap_png(self, twin: Twin, bs: str | None) -> bytes:
        """PNG bytes of the best-server map (``bs=None``) or of one BS, cached per twin version."""
        key = (twin.version, bs or "")
        png = self._png.get(key)
        if png is None:
            if bs is None:
                png = render_heatmap_png(twin.rss_dbm, twin.walkable, twin.covered, self.scale)
            else:
                i = bs_index(twin, bs)
                png = render_heatmap_png(twin.rss_bs_dbm[i], twin.walkable, twin.rss_bs_mw[i] > 0, self.scale)
            if len(self._png) > 64:
                self._png.clear()
            self._png[key] = png
        return png

    def layers_gzip(self, twin: Twin) -> bytes:
        """Gzipped JSON of :func:`layers_payload`, cached per twin version."""
        data = self._layers.get(twin.version)
        if data is None:
            raw = json.dumps(jsonable(layers_payload(twin, self.scale)), separators=(",", ":")).encode()
            data = gzip.compress(raw, compresslevel=5)
            self._layers = {twin.version: data}
        return data


PREPARED_OBJECTIVES = ("inverse-signal", "shortest")  # objectives with landmark (ALT) preprocessing


def prepare_twin(twin: Twin, *, landmarks: bool = True, warm: bool = True) -> None:
    """Per-twin preprocessing, done once before serving: signal layers, routing grid, landmark lower
    bounds for :data:`PREPARED_OBJECTIVES` (``landmarks=True``; about 1 s at 420k cells, after which an
    inverse-signal query takes milliseconds), and compiled kernels (``warm=True``): one route per
    objective between two walkable cells, so that the first real request pays no JIT compilation.
    """
    _ = twin.rss_dbm, twin.serving_bs, twin.covered
    grid = twin.grid()
    if landmarks and hasattr(grid, "prepare"):
        grid.prepare(PREPARED_OBJECTIVES)
    cells = np.argwhere(twin.walkable)
    if not warm or len(cells) < 2:
        return
    c = twin.cell_size
    a, b = cells[0], cells[-1]
    start, end = ((a[1] + 0.5) * c, (a[0] + 0.5) * c), ((b[1] + 0.5) * c, (b[0] + 0.5) * c)
    for name in OBJECTIVE_NAMES:
        try:
            grid.route(start, end, objective=name)
        except CTMapError:
            pass  # e.g. the two cells are not connected: compilation happened anyway


def bs_index(twin: Twin, name: str) -> int:
    """Index of base station ``name``, or InvalidQuery naming the known ones."""
    try:
        return twin.bs_index(name)
    except KeyError:
        names = ", ".join(bs.name for bs in twin.base_stations)
        raise InvalidQuery(f"unknown base station '{name}'; this twin has: {names}") from None


def rss_at(twin: Twin, x: float, y: float) -> dict:
    """RSS facts at point (x, y) metres: cell, walkable, best-server and per-BS RSS in dBm."""
    from ..errors import OutOfBounds

    c = twin.cell_size
    ix, iy = int(math.floor(x / c)), int(math.floor(y / c))
    if not (0 <= ix < twin.nx and 0 <= iy < twin.ny):
        raise OutOfBounds(
            f"point ({x:g}, {y:g}) is outside the map; x must be in [0, {twin.nx * c:g}) and y in [0, {twin.ny * c:g}) metres"
        )
    serving = int(twin.serving_bs[iy, ix])
    return {
        "x": x,
        "y": y,
        "cell": [ix, iy],
        "walkable": bool(twin.walkable[iy, ix]),
        "rss_dbm": float(twin.rss_dbm[iy, ix]),
        "covered": bool(twin.covered[iy, ix]),
        "serving_bs": twin.base_stations[serving].name if serving >= 0 else None,
        "sinr_db": float(twin.sinr_db[iy, ix]),
        "per_bs_dbm": {bs.name: float(twin.rss_bs_dbm[i, iy, ix]) for i, bs in enumerate(twin.base_stations)},
        "twin_version": twin.version,
    }


# ----------------------------------------------------------------------------- live updates
def _updates_module():
    """The live-update engine (``ctmap.twin.updates``), or None while it does not exist."""
    import importlib

    try:
        return importlib.import_module("ctmap.twin.updates")
    except ModuleNotFoundError as e:
        if e.name == "ctmap.twin.updates":
            return None
        raise


def _semantic_ask():
    """The semantic layer's ``ask(twin, text, ...)``, or None while it does not exist."""
    import importlib

    try:
        mod = importlib.import_module("ctmap.semantic.ask")
    except ModuleNotFoundError as e:
        if e.name == "ctmap.semantic.ask":
            return None
        raise
    return getattr(mod, "ask", None)


def apply_update(state: "ServerState", change, replan: list[RouteSpec]) -> dict:
    """Apply ``change`` (a function that edits the twin it is given through the update engine and
    returns the engine's records) to the served twin, and re-plan the ``replan`` routes.

    The update engine (:mod:`ctmap.twin.updates`) edits :attr:`ServerState.master` in place (it keeps
    the ray-tracing scene and the version log there); requests are served from a snapshot copy that
    is swapped in once the update is complete, so a request never sees half an update. If ``change``
    fails part-way, the maps are rolled back to the previous version (exactly; the restore is itself a
    logged version) and the error is raised. Re-planning uses the engine's :func:`replan` with the
    routes as they were on the previous version, so the report says what changed.
    """
    updates = _updates_module()
    save = True if state.save_updates else None
    with state.update_lock:
        old = state.twin
        t0 = time.perf_counter()
        active = []
        for spec in replan:
            entry = {"start": list(spec.start), "end": list(spec.end), "objective": spec.objective, "snap": True}
            try:
                entry["cells"] = old.route(tuple(spec.start), tuple(spec.end), objective=spec.objective, snap=True).cells
            except CTMapError:
                pass  # no route before the update: re-planned without a comparison
            active.append(entry)
        master = state.master
        first = master.version
        try:
            records = change(master, save)
        except Exception:  # a bad event (4xx) or a failure of the engine: serve what is consistent
            if master.version != first:  # restore the maps of `first` (a new version), and serve that
                updates.rollback(master, first, who="api (failed update)", save=save)
                state.publish(master)
            raise
        new = state.publish(master)
        update_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        report = updates.replan(master, active) if active else {"routes": [], "changed": 0}
        replan_s = time.perf_counter() - t1
    state.prepare_in_background(new)
    return {
        "twin_version": new.version,
        "previous_version": old.version,
        "applied": records,
        "update_s": round(update_s, 4),
        "replan_s": round(replan_s, 4),
        "routes": report["routes"],
        "changed": report["changed"],
        "base_stations": new.info()["base_stations"],
    }


def _updates_refused(state: "ServerState") -> Response | None:
    """The answer to an update request when updates cannot be made here (else None)."""
    if _updates_module() is None:
        return error_response(
            "NotImplemented",
            "live twin updates are not available in this build (the update engine ctmap.twin.updates "
            "is not installed); the twin is served read-only",
            501,
        )
    if not state.live_updates:
        return error_response(
            "LiveUpdatesOff",
            "live updates are off because several server processes each hold a copy of the twin; "
            "restart with 'ctmap serve DIR --workers 1' to use them",
            409,
        )
    return None


# ----------------------------------------------------------------------------- body size limit
class BodyLimitMiddleware:
    """ASGI middleware: refuse request bodies over ``max_bytes`` with 413 ``TooBig`` before parsing.

    A declared ``Content-Length`` is checked at once; a body without one (chunked) is read up to the
    limit and then handed on as one piece.
    """

    def __init__(self, app, max_bytes: int = MAX_BODY_BYTES):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        cl = headers.get(b"content-length")
        if cl is not None:
            if not cl.strip().isdigit() or int(cl) > self.max_bytes:
                return await self._refuse(send)
            return await self.app(scope, receive, send)
        if b"chunked" not in headers.get(b"transfer-encoding", b"").lower():
            return await self.app(scope, receive, send)
        chunks, size, more = [], 0, True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                return  # the client went away
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes:
                return await self._refuse(send)
            more = msg.get("more_body", False)
        body, replayed = b"".join(chunks), False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)

    async def _refuse(self, send):
        body = json.dumps(
            {"code": TooBig.code, "message": f"request body is larger than {self.max_bytes} bytes"}
        ).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


# ----------------------------------------------------------------------------- the app
_HTTP_CODES = {400: "InvalidQuery", 404: "NotFound", 405: "MethodNotAllowed", 413: "TooBig", 415: "InvalidQuery"}


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors()[:4]:
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
        parts.append(f"{loc}: {err.get('msg', 'invalid')}")
    more = len(exc.errors()) - len(parts)
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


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

    # ---- errors
    @app.exception_handler(CTMapError)
    async def _ctmap_error(request: Request, exc: CTMapError):
        return error_response(exc.code, exc.message, exc.http_status, exc.details or None)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        return error_response(InvalidQuery.code, _validation_message(exc), 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        code = _HTTP_CODES.get(exc.status_code, "HTTPError")
        msg = exc.detail if isinstance(exc.detail, str) else json.dumps(jsonable(exc.detail))
        if exc.status_code == 404:
            msg = f"no such resource: {request.method} {request.url.path}; the API is described at /openapi.json"
        elif exc.status_code == 405:
            msg = f"{request.method} is not allowed on {request.url.path}; the API is described at /openapi.json"
        resp = error_response(code, msg, exc.status_code)
        resp.headers.update(getattr(exc, "headers", None) or {})  # e.g. Allow on a 405
        return resp

    @app.exception_handler(Exception)
    async def _internal_error(request: Request, exc: Exception):  # a bug, never bad input
        log.exception("internal error on %s %s", request.method, request.url.path)
        return error_response("InternalError", f"internal error ({type(exc).__name__}); see the server log", 500)

    err = {"model": ErrorBody, "description": "error: {code, message}"}
    errors = {400: err, 404: err, 413: err, 422: err}

    def ok(model):
        return {200: {"model": model}, **errors}

    # ---- read-only
    @app.get("/api/health", summary="Liveness and the served twin's version", responses={200: {"model": Health}})
    def health():
        t = state.twin
        return json_response({
            "status": "ok",
            "ctmap_version": __version__,
            "twin": t.manifest.get("name", ""),
            "twin_version": t.version,
            "uptime_s": round(time.time() - state.started, 3),
            "live_updates": state.live_updates and _updates_module() is not None,
            "pid": os.getpid(),
        })

    @app.get("/api/twin", summary="Facts about the twin (= ctmap twin info --json)")
    def twin_info():
        return json_response(state.twin.info())

    @app.get(
        "/api/twin/heatmap.png",
        summary="RSS heat map, one pixel per cell, north up",
        responses={200: {"content": {"image/png": {}}}, 422: err},
        response_class=Response,
    )
    def heatmap(bs: Annotated[str | None, Query(max_length=64, description="one base station's map")] = None):
        t = state.twin
        png = state.heatmap_png(t, bs)
        return Response(png, media_type="image/png", headers={
            "Cache-Control": "no-cache",
            "X-CTMap-Twin-Version": str(t.version),
            "X-CTMap-Scale-Dbm": f"{state.scale['vmin_dbm']:g},{state.scale['vmax_dbm']:g}",
        })

    @app.get("/api/twin/buildings", summary="Building footprints (GeoJSON, local metres)")
    def buildings():
        return json_response(state.twin.buildings_geojson())

    @app.get("/api/twin/landmarks", summary="Named places with their nearest walkable cell")
    def landmarks():
        return json_response({"landmarks": [lm.to_dict() for lm in state.twin.landmarks]})

    @app.get("/api/twin/rss", summary="RSS at a point (dBm), best server and per BS", responses=ok(PointRss))
    def rss(
        x: Annotated[float, Query(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False, description="metres east")],
        y: Annotated[float, Query(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False, description="metres north")],
    ):
        return json_response(rss_at(state.twin, x, y))

    @app.get("/api/twin/layers", summary="The RSS grid, compactly (base64 arrays), for map clients")
    def layers(request: Request):
        data = state.layers_gzip(state.twin)
        if "gzip" in request.headers.get("accept-encoding", ""):
            return Response(data, media_type="application/json", headers={"Content-Encoding": "gzip", "Vary": "Accept-Encoding"})
        return Response(gzip.decompress(data), media_type="application/json")

    # ---- routes
    @app.post("/api/route", summary="One route as a GeoJSON Feature", responses=ok(RouteFeature))
    async def route(body: RouteBody):  # inline: CPU-bound and GIL-bound, so a thread would only add overhead
        t = state.twin
        r = t.route(tuple(body.start), tuple(body.end), objective=body.objective, **_route_options(body))
        return json_response(route_feature(r, t, wgs84=body.wgs84))

    @app.post("/api/compare", summary="Every objective for one pair (FeatureCollection)", responses=ok(RouteCollection))
    async def compare(body: CompareBody):
        t = state.twin
        names = body.objectives or list(OBJECTIVE_NAMES)
        opts = _route_options(body)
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

    @app.post("/api/ask", summary="A route request in words (= ctmap ask --json)", responses={**ok(AskAnswer), 501: err})
    def ask_route(body: AskBody):
        ask = _semantic_ask()
        if ask is None:
            return error_response(
                "NotImplemented",
                "route questions in words are not available in this build (ctmap.semantic.ask is missing); "
                "use POST /api/route with coordinates",
                501,
            )
        return json_response(ask(state.twin, body.query, snap=body.snap))

    # ---- live updates
    @app.post(
        "/api/twin/events",
        summary="Apply live updates (BS power, on/off, position; obstacles) and re-plan routes",
        responses={**ok(UpdateAnswer), 409: err, 501: err},
    )
    def events(body: EventsBody):
        refused = _updates_refused(state)
        if refused is not None:
            return refused
        evs = [e.model_dump(exclude_none=True) for e in body.events]
        return json_response(apply_update(
            state, lambda twin, save: [twin.apply(ev, who="api", save=save) for ev in evs], body.replan))

    @app.post(
        "/api/twin/rollback",
        summary="Restore an earlier version's maps exactly (recorded as a new version) and re-plan routes",
        responses={**ok(UpdateAnswer), 409: err, 501: err},
    )
    def rollback(body: RollbackBody):
        refused = _updates_refused(state)
        if refused is not None:
            return refused
        if body.version == state.twin.version:
            from ..errors import InvalidEvent

            raise InvalidEvent(f"the twin is already at version {body.version}; nothing to roll back")
        return json_response(apply_update(
            state, lambda twin, save: [twin.rollback(body.version, save=save)], body.replan))

    @app.get("/api/twin/versions", summary="The version log: the build and every applied update")
    def versions():
        if _updates_module() is None:
            return json_response({"versions": [{"version": state.twin.version, "who": "build", "event": None}]})
        with state.update_lock:
            twin = state.master if state.master is not None else state.twin
            return json_response({"versions": twin.versions()})

    # ---- the page
    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(WEB_DIR / "index.html", media_type="text/html")

    app.mount("/static", StaticFiles(directory=WEB_DIR), name="static")
    return app


# ----------------------------------------------------------------------------- serving
KEEP_ALIVE_S = 30  # idle keep-alive connections are closed after this many seconds


def _listen_socket(host: str, port: int, *, reuse_port: bool) -> socket.socket:
    """A listening TCP socket on ``host:port``; with ``reuse_port`` several processes can each bind one
    (``SO_REUSEPORT``) and the kernel spreads new connections evenly over them."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if reuse_port:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        from ..errors import InvalidInput

        raise InvalidInput(f"cannot listen on {host}:{port} ({e.strerror}); choose another --port or --host") from None
    sock.listen(2048)
    return sock


def _url(host: str, port: int) -> str:
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def _uvicorn_config(app, log_level: str):
    import uvicorn

    return uvicorn.Config(app, log_level=log_level, access_log=False, timeout_keep_alive=KEEP_ALIVE_S)


def _worker(twin_dir: str, host: str, port: int, log_level: str) -> None:
    """One server process of :func:`serve` with several workers: its own twin, its own socket."""
    import sys

    import uvicorn

    try:
        sock = _listen_socket(host, port, reuse_port=True)
        app = create_app(twin_dir, live_updates=False)
    except CTMapError as e:  # one line, as everywhere in the CLI
        sys.stderr.write(f"{e}\n")
        sys.exit(2)
    uvicorn.Server(_uvicorn_config(app, log_level)).run(sockets=[sock])


def serve(twin_dir: str | Path, host: str = "127.0.0.1", port: int = 8000, workers: int = 1,
          log_level: str = "warning", save_updates: bool = False, announce=None) -> None:
    """Serve the API and the page until interrupted.

    One worker: one process, live updates on. Several: ``workers`` processes, each loading the twin and
    binding its own ``SO_REUSEPORT`` socket, so the kernel balances connections (keep-alive clients
    included) across them; live updates are off because each process holds its own copy of the twin.
    ``announce(url)`` is called once the address is bound (``port=0`` picks a free port).
    """
    import multiprocessing
    import signal

    import uvicorn

    if workers <= 1:
        sock = _listen_socket(host, port, reuse_port=False)
        app = create_app(twin_dir, save_updates=save_updates)
        if announce:
            announce(_url(host, sock.getsockname()[1]))
        uvicorn.Server(_uvicorn_config(app, log_level)).run(sockets=[sock])
        return
    if port == 0:
        raise InvalidQuery("several workers need a fixed --port (not 0)")
    Twin.load(twin_dir)  # a clear error here rather than one per worker
    _listen_socket(host, port, reuse_port=True).close()  # the port is free for us
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_worker, args=(str(twin_dir), host, port, log_level), name=f"ctmap-worker-{i}")
             for i in range(workers)]
    for p in procs:
        p.start()
    if announce:
        announce(_url(host, port))

    def stop(signum, frame):
        for p in procs:
            if p.is_alive():
                p.terminate()

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        while all(p.is_alive() for p in procs):
            procs[0].join(timeout=0.5)
    finally:
        stop(None, None)
        for p in procs:
            p.join(timeout=30)
        for sig, handler in old.items():
            signal.signal(sig, handler)
    codes = [p.exitcode for p in procs]
    if any(c not in (0, -signal.SIGTERM, None) for c in codes):
        from ..errors import InvalidInput

        raise InvalidInput(f"a server worker stopped unexpectedly (exit codes {codes}); see the messages above")
