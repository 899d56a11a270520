"""Map tiles of the served twin for the page's Leaflet map (``L.CRS.Simple``, local metres).

Owns :class:`TileCache`: per twin version, each layer's colours (:func:`render.layer_rgba`) and the
mask of enclosed walkable cells (outside the grid's main area) are made once, and the PNG tiles
(:func:`render.tile_png`) are kept in a bounded least-recently-used cache. A new twin version starts a
new cache, so a tile never mixes versions. One cache per :class:`ServerState` (:func:`tiles_of`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from ...errors import InvalidQuery
from ...twin.model import Twin
from .render import TILE_LAYERS, TILE_ZOOMS, layer_rgba, tile_png

MAX_TILES = 4096  # PNG tiles kept (each a few kB)


class TileCache:
    """Tiles of one server: layer colours per (version, layer, threshold), PNGs in an LRU."""

    def __init__(self, scale: dict):
        self.scale = scale
        self._lock = threading.Lock()
        self._version: int | None = None
        self._layers: dict[tuple[str, float], np.ndarray] = {}
        self._enclosed: np.ndarray | None = None
        self._png: OrderedDict = OrderedDict()

    def _reset_for(self, twin: Twin) -> None:
        if self._version != twin.version:
            self._version = twin.version
            self._layers.clear()
            self._png.clear()
            self._enclosed = twin.walkable & ~twin.grid().main_component

    def tile(self, twin: Twin, layer: str, z: int, x: int, y: int, threshold_dbm: float = -100.0) -> bytes:
        """PNG bytes of tile ``(z, x, y)`` of ``layer`` on ``twin`` (cached per version)."""
        lo, hi = TILE_ZOOMS
        if not lo <= z <= hi:
            raise InvalidQuery(f"zoom {z} is not served; use a zoom from {lo} to {hi}")
        if layer not in TILE_LAYERS:
            twin.bs_index(layer, InvalidQuery)  # a 422 naming the known stations
        thr = float(threshold_dbm) if layer == "coverage" else 0.0
        key = (twin.version, layer, thr, z, x, y)
        with self._lock:
            self._reset_for(twin)
            png = self._png.get(key)
            if png is not None:
                self._png.move_to_end(key)
                return png
            rgba = self._layers.get((layer, thr))
            if rgba is None:
                rgba = self._layers[(layer, thr)] = layer_rgba(twin, layer, self.scale, thr)
            enclosed = self._enclosed
        png = tile_png(rgba, enclosed, twin.cell_size, z, x, y)
        with self._lock:
            if self._version == twin.version:
                self._png[key] = png
                while len(self._png) > MAX_TILES:
                    self._png.popitem(last=False)
        return png


def tiles_of(state) -> TileCache:
    """The :class:`TileCache` of a :class:`~ctmap.interfaces.api.state.ServerState` (made on first use)."""
    return state.attached("tiles", lambda: TileCache(state.scale))
