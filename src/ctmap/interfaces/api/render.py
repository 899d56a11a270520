"""What the API draws and reports from a twin: the heat map PNG, its colour scale, the map tiles (one
layer's colours and a tile of them, for Leaflet's L.CRS.Simple), the page's layers payload, routes as GeoJSON
Features and the RSS facts at a point.

Pure functions of a :class:`ctmap.twin.Twin` (no server state). Row 0 of every array is the southmost
row; images are north up. Units: metres in the local frame, dBm.
"""

from __future__ import annotations

import base64
import functools
import io
import math

import matplotlib
import numpy as np
from PIL import Image

from ...errors import InvalidQuery, OutOfBounds
from ...twin.layers import LAYERS
from ...twin.model import Twin

COLORMAP = "viridis"
COLORMAP_STOPS = 64
BUILDING_RGBA = (205, 205, 212, 255)  # non-walkable cells on the heat map
NO_SIGNAL_RGBA = (72, 72, 80, 255)  # walkable cells that no enabled BS reaches
LAYER_RGBA = {  # cells a walkability layer blocks (ctmap.twin.layers), drawn over the building colour
    "water": (86, 150, 224, 255), "rail": (150, 122, 98, 255), "barriers": (12, 12, 12, 255)}


def paint_blocked(rgba: np.ndarray, twin: Twin) -> np.ndarray:
    """Colour the cells no route passes in ``rgba`` ``[ny, nx, 4]`` (in place): buildings and obstacles
    :data:`BUILDING_RGBA`, cells that water, rail or a barrier blocks (and no building) their
    :data:`LAYER_RGBA` colour, from the twin's ``blocked_by`` bitmask (twins built before the layers
    have none: their blocked cells are all buildings)."""
    walk = twin.walkable
    rgba[~walk] = BUILDING_RGBA
    bb = twin.extra_arrays.get("blocked_by")
    if bb is not None and bb.shape == walk.shape:
        for bit, name in enumerate(LAYERS):
            if name in LAYER_RGBA:
                rgba[~walk & ((bb >> bit) & 1 == 1) & (bb & 1 == 0)] = LAYER_RGBA[name]
    return rgba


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
    lut = (matplotlib.colormaps[COLORMAP](np.linspace(0.0, 1.0, n)) * 255).round().astype(np.uint8)
    lut.setflags(write=False)
    return lut


def render_heatmap_png(rss_dbm: np.ndarray, walkable: np.ndarray, covered: np.ndarray, scale: dict,
                       twin: Twin | None = None) -> bytes:
    """PNG of an RSS layer ``[ny, nx]`` in dBm: one pixel per cell, north up (row 0 is south).

    Walkable covered cells take the colour map over ``[vmin_dbm, vmax_dbm]`` (clipped); buildings are
    :data:`BUILDING_RGBA`, walkable cells with no signal :data:`NO_SIGNAL_RGBA`; with ``twin``, cells
    its other layers block are coloured as in :func:`paint_blocked`.
    """
    lut = colormap_lut(256)
    t = (np.asarray(rss_dbm, dtype=np.float64) - scale["vmin_dbm"]) / (scale["vmax_dbm"] - scale["vmin_dbm"])
    idx = np.clip(np.nan_to_num(t, nan=0.0) * 255.0, 0, 255).round().astype(np.uint8)
    rgba = lut[idx]
    rgba[walkable & ~covered] = NO_SIGNAL_RGBA
    rgba[~walkable] = BUILDING_RGBA
    if twin is not None:
        paint_blocked(rgba, twin)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba[::-1]), "RGBA").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


MAX_LAYER_CELLS = 2_000_000  # larger grids are sampled for the page (every k-th cell each way)


def layers_payload(twin: Twin, scale: dict) -> dict:
    """The signal grid for the page, compactly: base64 of little-endian arrays in ``[iy, ix]`` order.

    ``rss_cdbm``: int16 best-server RSS in hundredths of a dBm; ``serving``: int8 index of the serving BS
    (-1 none); ``walkable``: uint8 0/1; ``main``: uint8 1 on the main area (the largest set of
    mutually reachable walkable cells, which routes with ``snap`` use), 0 elsewhere. Row 0 is the southmost row. Grids over :data:`MAX_LAYER_CELLS`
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
        "main": b64(twin.grid().main_component[pick].astype("u1")),
        "enclosed_rgba": list(ENCLOSED_RGBA),
        # what blocks each cell: bit 0 buildings, 1 water, 2 rail, 3 barriers (0 on walkable cells and obstacles)
        "blocked_by": b64(np.asarray(twin.extra_arrays.get("blocked_by", (~twin.walkable).astype("u1")), "u1")[pick]),
        "layer_rgba": {k: list(v) for k, v in LAYER_RGBA.items()},
    }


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
    if getattr(route, "mode", "grid") == "network":
        props["mode"] = "network"
        props["instructions"] = route.instructions
    return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": path}, "properties": props}


def rss_at(twin: Twin, x: float, y: float) -> dict:
    """RSS facts at point (x, y) metres: cell, walkable, best-server and per-BS RSS in dBm."""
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
        "per_bs_dbm": dict(zip((bs.name for bs in twin.base_stations), twin.bs_rss_at(iy, ix))),
        "twin_version": twin.version,
    }


# ----------------------------------------------------------------------------- map tiles
TILE_PX = 256  # Leaflet's tile size; with L.CRS.Simple one metre is 2**z pixels at zoom z
TILE_ZOOMS = (-8, 6)  # the zoom levels served (inclusive)
ENCLOSED_RGBA = (120, 86, 150, 255)  # walkable cells no route from the streets reaches (hatched)
ABOVE_T_RGBA = (34, 160, 90, 255)  # coverage layer: RSS at or above the threshold T
BELOW_T_RGBA = (220, 60, 60, 255)  # coverage layer: RSS below T (but some signal)
TILE_LAYERS = ("best", "coverage")  # besides one layer per base station (its name)


def layer_rgba(twin: Twin, layer: str, scale: dict, threshold_dbm: float = -100.0) -> np.ndarray:
    """``[ny, nx, 4]`` uint8 colours of one tile layer, one per cell (row 0 south; not flipped).

    ``best``: the best server's RSS on the heat map's colour scale; ``coverage``: RSS at or above
    ``threshold_dbm`` against below it; a base station's name: that station's RSS. Buildings are
    :data:`BUILDING_RGBA` (water, rail and barriers their :data:`LAYER_RGBA`), walkable cells with no
    signal :data:`NO_SIGNAL_RGBA`, walkable cells outside
    the main area (``twin.grid().main_component``: no route from the streets reaches them)
    :data:`ENCLOSED_RGBA` (the tiles hatch them over their signal colour).
    """
    if layer == "best":
        rss, covered = twin.rss_dbm, twin.covered
    elif layer == "coverage":
        rss, covered = twin.rss_dbm, twin.covered
    else:
        i = twin.bs_index(layer, InvalidQuery)  # a 422 naming the known stations
        mw, rss = twin.bs_layer(i)
        covered = mw > 0
    if layer == "coverage":
        rgba = np.empty(rss.shape + (4,), np.uint8)
        rgba[...] = BELOW_T_RGBA
        rgba[np.asarray(rss) >= threshold_dbm] = ABOVE_T_RGBA
    else:
        t = (np.asarray(rss, dtype=np.float64) - scale["vmin_dbm"]) / (scale["vmax_dbm"] - scale["vmin_dbm"])
        rgba = colormap_lut(256)[np.clip(np.nan_to_num(t, nan=0.0) * 255.0, 0, 255).round().astype(np.uint8)]
    walk = twin.walkable
    rgba[walk & ~covered] = NO_SIGNAL_RGBA
    return paint_blocked(rgba, twin)


def tile_png(rgba: np.ndarray, enclosed: np.ndarray, cell_size: float, z: int, tx: int, ty: int) -> bytes:
    """PNG of the ``TILE_PX`` square tile ``(z, tx, ty)`` of a layer in Leaflet's ``L.CRS.Simple``.

    Pixel ``(row r, column c)`` of the tile has its centre at ``x = (tx * 256 + c + 0.5) / 2**z``
    metres east and ``y = -(ty * 256 + r + 0.5) / 2**z`` metres north (the simple CRS flips y), and
    takes the colour of the cell there (nearest cell, so a tile shows the grid at the view's
    resolution); pixels off the map are transparent, cells of ``enclosed`` are hatched.
    """
    ny, nx = rgba.shape[:2]
    scale = 2.0 ** z
    offs = np.arange(TILE_PX, dtype=np.float64) + 0.5
    xs = (tx * TILE_PX + offs) / scale
    ys = -(ty * TILE_PX + offs) / scale
    ix = np.floor(xs / cell_size).astype(np.int64)
    iy = np.floor(ys / cell_size).astype(np.int64)
    okx, oky = (ix >= 0) & (ix < nx), (iy >= 0) & (iy < ny)
    out = np.zeros((TILE_PX, TILE_PX, 4), np.uint8)
    if okx.any() and oky.any():
        rows, cols = np.nonzero(oky)[0], np.nonzero(okx)[0]
        sub_iy, sub_ix = iy[rows][:, None], ix[cols][None, :]
        block = rgba[sub_iy, sub_ix].copy()
        gr = (ty * TILE_PX + rows)[:, None]
        gc = (tx * TILE_PX + cols)[None, :]
        stripe = ((gr + gc) % 8) < 3  # a diagonal hatch, continuous across tiles
        block[enclosed[sub_iy, sub_ix] & stripe] = ENCLOSED_RGBA
        out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] = block
    buf = io.BytesIO()
    Image.fromarray(out, "RGBA").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()
