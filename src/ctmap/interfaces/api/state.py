"""The server's state: the twin being served, what was derived from it once, and live updates.

Owns :class:`ServerState` (the served snapshot and the update engine, cached heat maps and layers,
publishing a new version, background preparation), :func:`prepare_twin` (per-twin preprocessing before
serving) and the one place where the API changes the twin: :func:`apply_update` (through the update
engine :class:`ctmap.twin.live.LiveTwin`, with rollback of a failed batch and re-planning) and
:func:`updates_refused` (the 409 when updates are off).

Each request reads one snapshot: the request middleware (:mod:`.gate`) pins :attr:`ServerState.twin`
to the version served when the request starts (:func:`pin_request`), so every read of it in that
request, in any thread, gets the same Twin, and the answer's ``X-CTMap-Twin-Version`` names it. With a
shared twin directory (several workers) updates are written there and followed by every worker
(:mod:`.follow`).
"""

from __future__ import annotations

import contextvars
import ctypes
import gzip
import json
import threading
import time
from pathlib import Path

import numpy as np
from fastapi.responses import Response

from ...errors import CTMapError, InvalidQuery
from ...routing.tablefile import DEFAULT_PREPARED
from ...twin.live import LiveTwin
from ...twin.model import Twin
from ...twin.store import twin_lock
from .follow import Follower, catch_up
from .limits import Limits, RateLimiter, SearchPool
from .render import color_scale, layers_payload, render_heatmap_png
from .responses import error_response, jsonable
from .schemas import OBJECTIVE_NAMES, RouteSpec
from .security import WriteAuth


class Pin:
    """The snapshot one request reads (``twin``); a write moves it to the version it made."""

    __slots__ = ("state", "twin")

    def __init__(self, state, twin):
        self.state, self.twin = state, twin


_REQUEST: contextvars.ContextVar[Pin | None] = contextvars.ContextVar("ctmap_request", default=None)


def pin_request(state: "ServerState") -> tuple[Pin, contextvars.Token]:
    """Pin ``state.twin`` for the current request (context) to the version served now."""
    pin = Pin(state, state.current)
    return pin, _REQUEST.set(pin)


def unpin_request(token: contextvars.Token) -> None:
    _REQUEST.reset(token)


class ServerState:
    """The twin being served and what was derived from it once (grid, heat maps, colour scale).

    Requests read :attr:`twin`, which is never edited: a live update goes through :attr:`live` (the
    update engine, under :attr:`update_lock`), which makes a new version, and then a prepared snapshot
    copy of that version is published, so a request that started on one version finishes on it and
    readers never take a lock.
    """

    def __init__(self, twin: Twin, *, live_updates: bool = True, save_updates: bool = False,
                 shared_dir: str | Path | None = None):
        self._twin = twin  # what requests read: replaced, never edited
        self.shared_dir = Path(shared_dir) if shared_dir is not None else None  # followed by every worker
        self.save_updates = save_updates or self.shared_dir is not None
        self.live = LiveTwin(twin.copy()) if live_updates else None  # the update engine: new versions
        self.follower: Follower | None = None
        # set by create_app: write credentials, worker count, cost limits, search pool, access log
        self.auth = WriteAuth()
        self.workers = 1
        self.limits = Limits()
        self.limiter: RateLimiter | None = None
        self.pool = SearchPool()
        self.access_log = None
        self.started = time.time()
        self.since = self.started  # when this process began serving the current version
        self.version_times: dict[int, float] = {twin.version: self.started}  # version -> since (last 1024)
        self.scale = color_scale(twin)
        self.update_lock = threading.Lock()
        self._png: dict[tuple[int, str], bytes] = {}
        self._layers: dict[int, bytes] = {}
        self._background: threading.Thread | None = None  # the preparation thread, while it runs
        self._bg_next: Twin | None = None
        self._bg_lock = threading.Lock()
        self._attached: dict = {}  # per-server helpers made on first use (update jobs, tile cache)
        self._attached_lock = threading.Lock()
        prepare_twin(twin)
        self.render(twin)

    def attached(self, name: str, make):
        """The per-server helper ``name``, made by ``make()`` on first use (one per server, thread-safe):
        the background update jobs (:func:`ctmap.interfaces.api.jobs.jobs_of`), the tile cache
        (:func:`ctmap.interfaces.api.tiles.tiles_of`)."""
        with self._attached_lock:
            if name not in self._attached:
                self._attached[name] = make()
            return self._attached[name]

    @property
    def twin(self) -> Twin:
        """The twin a request reads: the snapshot pinned at the request's start (else :attr:`current`)."""
        pin = _REQUEST.get()
        return pin.twin if pin is not None and pin.state is self else self._twin

    @twin.setter
    def twin(self, value: Twin) -> None:
        self._twin = value

    @property
    def current(self) -> Twin:
        """The version served to requests that start now."""
        return self._twin

    def follow(self, interval: float | None = None) -> Follower:
        """Start following the shared twin directory's version log (several workers)."""
        self.follower = Follower(self, *(() if interval is None else (interval,)))
        self.follower.start()
        return self.follower

    def versions(self) -> list[dict]:
        """The version log (of the engine; of the directory when updates are off here)."""
        with self.update_lock:
            live = self.live if self.live_updates else LiveTwin(self.current)
            if self.shared_dir is None:
                return live.versions()
            with twin_lock(self.shared_dir, exclusive=False):
                return live.versions()

    @property
    def live_updates(self) -> bool:
        """Whether this process takes live updates (it holds the update engine)."""
        return self.live is not None

    def render(self, twin: Twin, *, per_bs: bool = True) -> None:
        """Render what the page loads for ``twin``: the best-server heat map, the layers payload and
        (``per_bs``) each BS's heat map, so that no request pays for it."""
        for bs in [None, *(b.name for b in twin.base_stations if per_bs)]:
            self.heatmap_png(twin, bs)
        self.layers_gzip(twin)

    def publish(self, version: Twin, *, copy: bool = True, render_first: bool = True) -> Twin:
        """Serve a snapshot copy of ``version`` (``copy=False``: ``version`` itself) from now on, grid
        built and kernels warm, with one reference swap; returns it. The page's maps are rendered
        before the swap (``render_first``) or right after it (a follower: the version is served sooner)."""
        snap = version.copy() if copy else version
        prepare_twin(snap, landmarks=False, warm=False)  # kernels are compiled already
        if render_first:
            self.render(snap, per_bs=False)  # per-BS maps of a new version: on first request
        self._twin = snap
        self.since = time.time()
        self.version_times[snap.version] = self.since
        if len(self.version_times) > 1024:
            del self.version_times[min(self.version_times)]
        if not render_first:
            self.render(snap, per_bs=False)
        release_memory()
        return snap

    def prepare_in_background(self, twin: Twin) -> threading.Thread:
        """Build the landmark preprocessing for ``twin`` on a copy in a thread, then serve the copy if
        ``twin`` is still the current one (so an update answers at once and queries speed up soon after).
        One such thread at a time: versions that arrive while it works are coalesced (only the newest
        is prepared next), so frequent updates never pile up preparations."""
        with self._bg_lock:
            self._bg_next = twin
            if self._background is None:
                self._background = threading.Thread(target=self._prepare_loop, name="ctmap-prepare", daemon=True)
                self._background.start()
            return self._background

    def _prepare_loop(self) -> None:
        while True:
            with self._bg_lock:
                twin, self._bg_next = self._bg_next, None
                if twin is None:
                    self._background = None
                    return
            if self._twin is not twin:
                continue  # already replaced by a newer version
            ready = twin.copy()
            prepare_twin(ready, warm=False)
            with self.update_lock:
                if self._twin is twin:
                    self._twin = ready
            del twin, ready
            release_memory()

    def heatmap_png(self, twin: Twin, bs: str | None) -> bytes:
        """PNG bytes of the best-server map (``bs=None``) or of one BS, cached per twin version."""
        key = (twin.version, bs or "")
        png = self._png.get(key)
        if png is None:
            if bs is None:
                png = render_heatmap_png(twin.rss_dbm, twin.walkable, twin.covered, self.scale, twin)
            else:
                i = twin.bs_index(bs, InvalidQuery)  # a 422 naming the known stations
                mw, rss = twin.bs_layer(i)
                png = render_heatmap_png(rss, twin.walkable, mw > 0, self.scale, twin)
            if len(self._png) > 64 or any(v < twin.version - 1 for v, _ in self._png):
                # keep the maps of this version and the one before (requests in flight); older ones
                # are never asked for again, so memory stays flat however many updates come
                self._png = {k: v for k, v in self._png.items() if twin.version - 1 <= k[0] <= twin.version}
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


def release_memory() -> None:
    """Hand memory freed by an old version back to the system (glibc ``malloc_trim``; elsewhere
    nothing): versions are large arrays made and dropped all the time, and without it the freed
    heap stays with the process, so its size would creep up over a long run of updates."""
    if _TRIM is not None:
        _TRIM(0)


def _malloc_trim():
    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return None


_TRIM = _malloc_trim()

PREPARED_OBJECTIVES = DEFAULT_PREPARED  # what the server prepares (landmark tables, the widest tree)


def prepare_twin(twin: Twin, *, landmarks: bool = True, warm: bool = True) -> None:
    """Per-twin preprocessing, done once before serving: signal layers, routing grid, landmark lower
    bounds for :data:`PREPARED_OBJECTIVES` (``landmarks=True``; loaded from the twin directory's stored
    tables when it has them, else about 2.5 s at 420k cells, after which an
    inverse-signal query takes milliseconds), and compiled kernels (``warm=True``): one route per
    objective between two walkable cells, so that the first real request pays no JIT compilation.
    """
    _ = twin.rss_dbm, twin.serving_bs, twin.covered
    grid = twin.grid()
    if landmarks and hasattr(grid, "prepare") and (grid.tables or {}).get("tables") not in ("loaded", "prepared"):
        grid.prepare(PREPARED_OBJECTIVES)  # an in-memory twin (a twin directory brings its stored tables)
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


def apply_update(state: ServerState, change, replan: list[RouteSpec]) -> dict:
    """Apply ``change`` (a function that makes new versions through the update engine it is given,
    a :class:`~ctmap.twin.live.LiveTwin`, and returns the engine's records) to the served twin, and
    re-plan the ``replan`` routes.

    The engine (:attr:`ServerState.live`) keeps the ray-tracing scene and the version log; requests
    are served from a snapshot copy of its new version that is swapped in once the update is
    complete, so a request never sees half an update. If ``change``
    fails part-way, the maps are rolled back to the previous version (exactly; the restore is itself a
    logged version) and the error is raised. Re-planning uses the engine's :func:`replan` with the
    routes as they were on the previous version, so the report says what changed.
    """
    save = True if state.save_updates else None
    with state.update_lock, _shared_write(state):
        old = state.current
        t0 = time.perf_counter()
        active = []
        for spec in replan:
            entry = {"start": list(spec.start), "end": list(spec.end), "objective": spec.objective, "snap": True}
            try:
                entry["cells"] = old.route(tuple(spec.start), tuple(spec.end), objective=spec.objective, snap=True).cells
            except CTMapError:
                pass  # no route before the update: re-planned without a comparison
            active.append(entry)
        live = state.live
        first = live.version
        try:
            records = change(live, save)
        except Exception:  # a bad event (4xx) or a failure of the engine: serve what is consistent
            if live.version != first:  # restore the maps of `first` (a new version), and serve that
                live.rollback(first, who="api (failed update)", save=save)
                state.publish(live.twin)
            raise
        new = state.publish(live.twin)
        pin = _REQUEST.get()
        if pin is not None and pin.state is state:
            pin.twin = new  # the answer carries the version it made
        update_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        report = live.replan(active) if active else {"routes": [], "changed": 0}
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


class _shared_write:
    """Hold the shared directory's exclusive lock and catch up with it first (several workers)."""

    def __init__(self, state: ServerState):
        self.state, self._lock = state, None

    def __enter__(self):
        if self.state.shared_dir is not None:
            self._lock = twin_lock(self.state.shared_dir)
            self._lock.__enter__()
            catch_up(self.state, locked=True)
        return self

    def __exit__(self, *exc):
        if self._lock is not None:
            self._lock.__exit__(*exc)
        return False


def updates_refused(state: ServerState) -> Response | None:
    """The answer to an update request when updates cannot be made here (else None)."""
    if not state.live_updates:
        return error_response(
            "LiveUpdatesOff",
            "live updates are off on this server (it was created with live_updates=False)",
            409,
        )
    return None
