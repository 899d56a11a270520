"""Live-update events: the event types, their validation, and obstacle geometry.

Owns what an event may say and what it means on the map: :func:`validate_event` (one event against
a twin, normalised), :func:`prevalidate` (a batch, each event against the state the events before it
make), the footprint and height of an obstacle (:func:`obstacle_polygon`, :func:`obstacle_height`) and
the cells obstacles cover (:func:`obstacle_mask`, :func:`base_walkable`). Nothing here traces rays
or changes a twin (:class:`ctmap.twin.live.LiveTwin` applies the events).

Events (JSON objects; unknown fields are refused):

- ``{"type": "set_power", "bs": NAME, "power_dbm": 30}`` -> no ray tracing: per-BS path gain does not
  depend on power, only the derived RSS / serving / SINR layers are recomputed;
- ``{"type": "disable_bs", "bs": NAME}``, ``{"type": "enable_bs", "bs": NAME}`` -> no ray tracing;
- ``{"type": "move_bs", "bs": NAME, "position_m": [x, y, z], "look_at_m": [x, y, z]}`` (look-at or
  ``orientation_deg`` optional; without them the BS keeps its pointing *direction*) -> that BS only is
  re-traced (same seed as in a full build, so the layer equals a rebuild's);
- ``{"type": "add_obstacle", "name": N, "polygon_m": [[x, y], ...], "height_m": 4, "material": "metal"}``
  or with ``"box": {"center_m": [x, y], "size_m": [w, d, h], "yaw_deg": 0}`` -> the obstacle mesh is
  added to the scene, every BS is re-traced and the walkable mask loses the covered cells;
- ``{"type": "remove_obstacle", "name": N}`` -> the mesh leaves the scene, every BS is re-traced, the
  cells return to the mask (unless a building covers them).
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..errors import InvalidEvent, InvalidInput
from ..raster import rasterize_heights
from .model import Twin
from .scene import check_material_frequency

EVENT_TYPES = ("set_power", "disable_bs", "enable_bs", "move_bs", "add_obstacle", "remove_obstacle")
_FIELDS = {
    "set_power": {"bs", "power_dbm"},
    "disable_bs": {"bs"},
    "enable_bs": {"bs"},
    "move_bs": {"bs", "position_m", "look_at_m", "orientation_deg"},
    "add_obstacle": {"name", "polygon_m", "box", "height_m", "material", "z0_m"},
    "remove_obstacle": {"name"},
}
_COMMON = {"type", "who", "note"}
POWER_RANGE_DBM = (-30.0, 80.0)
MAX_OBSTACLE_HEIGHT_M = 300.0
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def _vec(ev, key, n, what=None) -> tuple[float, ...]:
    v = ev.get(key)
    try:
        out = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        out = ()
    if len(out) != n or not all(math.isfinite(x) for x in out):
        raise InvalidEvent(f"'{key}' must be {n} numbers{' (' + what + ')' if what else ''}, got {v!r}")
    return out


def _num(d: dict, key: str, default: float, what: str) -> float:
    v = d.get(key, default)
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x):
        raise InvalidEvent(f"'{key}' must be a number ({what}), got {v!r}")
    return x


def obstacle_polygon(ev: dict) -> Polygon:
    """The footprint (local metres) of an ``add_obstacle`` event: its polygon or its rotated box."""
    if ("polygon_m" in ev) == ("box" in ev):
        raise InvalidEvent("add_obstacle needs exactly one of 'polygon_m' or 'box'")
    if "box" in ev:
        b = ev["box"]
        if not isinstance(b, dict):
            raise InvalidEvent("'box' must be an object {center_m, size_m, yaw_deg}")
        cx, cy = _vec(b, "center_m", 2, "box centre x, y in metres")
        w, d, _h = _vec(b, "size_m", 3, "box width, depth, height in metres")
        if w <= 0 or d <= 0:
            raise InvalidEvent(f"box size {w:g} x {d:g} m must be positive")
        yaw = math.radians(_num(b, "yaw_deg", 0.0, "box rotation in degrees"))
        c, s = math.cos(yaw), math.sin(yaw)
        pts = [(cx + c * x - s * y, cy + s * x + c * y) for x, y in
               ((-w / 2, -d / 2), (w / 2, -d / 2), (w / 2, d / 2), (-w / 2, d / 2))]
    else:
        pts = ev["polygon_m"]
        try:
            pts = [(float(p[0]), float(p[1])) for p in pts]
        except (TypeError, ValueError, IndexError):
            raise InvalidEvent("'polygon_m' must be a list of [x, y] points in metres") from None
        if len(pts) < 3:
            raise InvalidEvent("'polygon_m' needs at least 3 points")
    poly = Polygon(pts)
    if not poly.is_valid or poly.area <= 0:
        raise InvalidEvent("the obstacle polygon is not a simple polygon with positive area")
    return shapely.geometry.polygon.orient(poly, 1.0)


def obstacle_height(ev: dict) -> float:
    h = ev["box"]["size_m"][2] if "box" in ev and "height_m" not in ev else ev.get("height_m")
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise InvalidEvent(f"obstacle height must be a number of metres, got {h!r}") from None
    if not (0 < h <= MAX_OBSTACLE_HEIGHT_M):
        raise InvalidEvent(f"obstacle height {h:g} m must be positive and at most {MAX_OBSTACLE_HEIGHT_M:g} m")
    return h


def validate_event(twin: Twin, ev, obstacles: list[str] | None = None) -> dict:
    """Check an event against the twin; return it normalised. Raise :class:`InvalidEvent` otherwise.

    ``obstacles``: the names of the obstacles the event will meet (default: the twin's own), for
    events of a batch validated against the state that the events before them make."""
    if obstacles is None:
        obstacles = [o["name"] for o in twin.manifest.get("obstacles", [])]
    if not isinstance(ev, dict):
        raise InvalidEvent(f"an event must be a JSON object, got {type(ev).__name__}")
    kind = ev.get("type")
    if kind not in EVENT_TYPES:
        raise InvalidEvent(f"unknown event type {kind!r}; one of {', '.join(EVENT_TYPES)}")
    extra = set(ev) - _FIELDS[kind] - _COMMON
    if extra:
        raise InvalidEvent(f"{kind} does not take {', '.join(sorted(extra))}; fields: {', '.join(sorted(_FIELDS[kind]))}")
    out = {"type": kind}
    W, H = twin.nx * twin.cell_size, twin.ny * twin.cell_size
    if kind in ("set_power", "disable_bs", "enable_bs", "move_bs"):
        out["bs"] = twin.base_stations[twin.bs_index(ev.get("bs"), InvalidEvent)].name
    if kind == "set_power":
        try:
            p = float(ev.get("power_dbm"))
        except (TypeError, ValueError):
            raise InvalidEvent(f"'power_dbm' must be a number, got {ev.get('power_dbm')!r}") from None
        if not (POWER_RANGE_DBM[0] <= p <= POWER_RANGE_DBM[1]):
            raise InvalidEvent(f"power {p:g} dBm is out of range {POWER_RANGE_DBM[0]:g}..{POWER_RANGE_DBM[1]:g} dBm")
        out["power_dbm"] = p
    elif kind == "move_bs":
        x, y, z = _vec(ev, "position_m", 3, "x, y, z in metres")
        if not (0 <= x <= W and 0 <= y <= H):
            raise InvalidEvent(f"position ({x:g}, {y:g}) m is outside the {W:g} x {H:g} m map")
        if z <= 0:
            raise InvalidEvent(f"BS height {z:g} m must be above ground")
        out["position_m"] = [x, y, z]
        if ev.get("look_at_m") is not None and ev.get("orientation_deg") is not None:
            raise InvalidEvent("give look_at_m or orientation_deg, not both")
        if ev.get("look_at_m") is not None:
            la = _vec(ev, "look_at_m", 3, "x, y, z in metres")
            if np.allclose(la, (x, y, z)):
                raise InvalidEvent("look_at_m coincides with the BS position")
            out["look_at_m"] = list(la)
        if ev.get("orientation_deg") is not None:
            out["orientation_deg"] = list(_vec(ev, "orientation_deg", 3, "yaw, pitch, roll in degrees"))
    elif kind == "add_obstacle":
        name = ev.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise InvalidEvent("obstacle 'name' must be 1-64 letters, digits, '_', '-' or '.'")
        if name in obstacles:
            raise InvalidEvent(f"an obstacle named {name!r} exists already; remove it first or choose another name")
        poly = obstacle_polygon(ev)
        if not poly.intersects(shapely.geometry.box(0, 0, W, H)):
            raise InvalidEvent(f"the obstacle lies outside the {W:g} x {H:g} m map")
        h = obstacle_height(ev)
        mat = ev.get("material", "metal")
        try:
            check_material_frequency(str(mat), twin.frequency_hz)
        except InvalidInput as e:
            raise InvalidEvent(e.message) from None
        out.update({"name": name, "polygon_m": [list(p) for p in list(poly.exterior.coords)[:-1]], "height_m": h,
                    "material": str(mat), "z0_m": _num(ev, "z0_m", 0.0, "base height in metres")})
        if "box" in ev:
            out["box"] = ev["box"]
    elif kind == "remove_obstacle":
        name = ev.get("name")
        if name not in obstacles:
            have = ", ".join(obstacles) or "none"
            raise InvalidEvent(f"no obstacle named {name!r} (obstacles: {have})")
        out["name"] = name
    for k in ("who", "note"):
        if k in ev:
            out[k] = str(ev[k])
    return out


def prevalidate(twin: Twin, events: list) -> list[dict]:
    """Validate a batch in order against the state each event will meet (names of BS and obstacles
    evolve along the batch), without computing anything; raise :class:`InvalidEvent` on the first bad one."""
    return [e for e, _ in timed_validation(twin, events)]


def timed_validation(twin: Twin, events: list) -> list[tuple[dict, float]]:
    """:func:`prevalidate`, with the seconds each event's validation took: ``[(event, seconds), ...]``."""
    obstacles = [o["name"] for o in twin.manifest.get("obstacles", [])]
    out = []
    for k, ev in enumerate(events):
        t = time.perf_counter()
        try:
            e = validate_event(twin, ev, obstacles)
        except InvalidEvent as err:
            raise InvalidEvent(f"event #{k + 1}: {err.message}" if len(events) > 1 else err.message) from None
        if e["type"] == "add_obstacle":
            obstacles.append(e["name"])
        elif e["type"] == "remove_obstacle":
            obstacles = [o for o in obstacles if o != e["name"]]
        out.append((e, time.perf_counter() - t))
    return out


# --------------------------------------------------------------------------- obstacle cells
def obstacle_mask(twin: Twin, obstacles: list[dict]) -> np.ndarray:
    """Cells whose centre lies inside any obstacle footprint."""
    if not obstacles:
        return np.zeros((twin.ny, twin.nx), bool)
    H = rasterize_heights([Polygon(o["polygon_m"]) for o in obstacles], [1.0] * len(obstacles), twin.nx, twin.ny,
                          twin.cell_size)
    return H > 0


def base_walkable(twin: Twin) -> np.ndarray:
    """Walkable mask of the build's layers (buildings, water, rail, barriers: ``blocked_by`` == 0),
    without obstacles; a twin built before the layers: its buildings alone."""
    bb = twin.extra_arrays.get("blocked_by")
    if bb is not None:
        return bb == 0
    h = twin.extra_arrays.get("building_height_m")
    if h is not None:
        return h <= 0
    return twin.walkable | obstacle_mask(twin, twin.manifest.get("obstacles", []))
