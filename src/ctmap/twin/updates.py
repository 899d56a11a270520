"""Live twin updates: events, incremental recomputation, versions with an event log, rollback, re-planning.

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

Every applied event makes a new version. ``DIR/versions/v<k>.json`` logs the event that created
version k (who, what, when, what was recomputed, timings) with the *previous* base stations and
obstacles, and ``DIR/versions/v<k>.npz`` holds only the arrays the event changed, as they were before
(a moved BS: one layer; an obstacle: the path gains and the packed mask; a power change: nothing).
:func:`rollback` walks these reverse deltas back and records the restore as a new version, so the
log stays linear and complete. Updates are atomic: the new state is computed on a copy, written
with the twin directory's atomic replace, and only then adopted; a failed or killed update leaves
the previous version intact.
"""

from __future__ import annotations

import getpass
import json
import math
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..errors import CTMapError, InvalidEvent
from ..raster import rasterize_heights
from .model import BaseStation, Twin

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


# --------------------------------------------------------------------------- validation
def _vec(ev, key, n, what=None) -> tuple[float, ...]:
    v = ev.get(key)
    try:
        out = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        out = ()
    if len(out) != n or not all(math.isfinite(x) for x in out):
        raise InvalidEvent(f"'{key}' must be {n} numbers{' (' + what + ')' if what else ''}, got {v!r}")
    return out


def _bs(twin: Twin, ev) -> int:
    name = ev.get("bs")
    try:
        return twin.bs_index(name)
    except KeyError:
        names = ", ".join(b.name for b in twin.base_stations)
        raise InvalidEvent(f"unknown base station {name!r}; this twin has {names}") from None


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
        yaw = math.radians(float(b.get("yaw_deg", 0.0)))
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


def validate_event(twin: Twin, ev) -> dict:
    """Check an event against the twin; return it normalised. Raise :class:`InvalidEvent` otherwise."""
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
        out["bs"] = twin.base_stations[_bs(twin, ev)].name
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
        if any(o["name"] == name for o in twin.manifest.get("obstacles", [])):
            raise InvalidEvent(f"an obstacle named {name!r} exists already; remove it first or choose another name")
        poly = obstacle_polygon(ev)
        if not poly.intersects(shapely.geometry.box(0, 0, W, H)):
            raise InvalidEvent(f"the obstacle lies outside the {W:g} x {H:g} m map")
        h = obstacle_height(ev)
        mat = ev.get("material", "metal")
        from ..errors import InvalidInput
        from .scene import check_material_frequency

        try:
            check_material_frequency(str(mat), twin.frequency_hz)
        except InvalidInput as e:
            raise InvalidEvent(e.message) from None
        out.update({"name": name, "polygon_m": [list(p) for p in list(poly.exterior.coords)[:-1]], "height_m": h,
                    "material": str(mat), "z0_m": float(ev.get("z0_m", 0.0))})
        if "box" in ev:
            out["box"] = ev["box"]
    elif kind == "remove_obstacle":
        name = ev.get("name")
        if not any(o["name"] == name for o in twin.manifest.get("obstacles", [])):
            have = ", ".join(o["name"] for o in twin.manifest.get("obstacles", [])) or "none"
            raise InvalidEvent(f"no obstacle named {name!r} (obstacles: {have})")
        out["name"] = name
    for k in ("who", "note"):
        if k in ev:
            out[k] = str(ev[k])
    return out


# --------------------------------------------------------------------------- scene and masks
def rt_settings(twin: Twin):
    from .radio import RTSettings

    return RTSettings.from_dict(twin.manifest.get("raytracing", {}))


def scene_xml_path(twin: Twin) -> str:
    """The base scene (without obstacles) of the twin: DIR/scene/scene.xml or the bundled scene."""
    if twin.path is not None and (Path(twin.path) / "scene" / "scene.xml").is_file():
        return str(Path(twin.path) / "scene" / "scene.xml")
    src = twin.manifest.get("source", {})
    if src.get("kind") == "sionna_scene":
        import sionna.rt.scene as srs

        return getattr(srs, src["name"])
    if src.get("kind") == "mitsuba_xml" and Path(src["file"]).is_file():
        return src["file"]
    raise InvalidEvent("this twin has no ray-tracing scene on disk (scene/scene.xml); rebuild it to allow re-tracing")


def _obstacle_object(ob: dict, tmpdir: Path):
    from sionna.rt import ITURadioMaterial, SceneObject

    from .mesh import extrude, write_ply
    from .scene import WALL_THICKNESS_M

    v, f = extrude(Polygon(ob["polygon_m"]), float(ob["height_m"]), float(ob.get("z0_m", 0.0)))
    path = Path(tmpdir) / f"obs-{ob['name']}.ply"
    write_ply(path, v, f)
    mat = ITURadioMaterial(f"obsmat-{ob['name']}", ob["material"], thickness=WALL_THICKNESS_M)
    return SceneObject(fname=str(path), name=f"obs-{ob['name']}", radio_material=mat)


def rt_scene(twin: Twin):
    """The twin's Sionna scene with its obstacles, loaded once and cached on the twin (``_rt_scene``)."""
    sc = getattr(twin, "_rt_scene", None)
    if sc is not None:
        return sc
    import tempfile

    from .radio import configure_arrays
    from .scene import load

    sc = load(scene_xml_path(twin), twin.frequency_hz)
    configure_arrays(sc)
    twin._rt_tmp = Path(tempfile.mkdtemp(prefix="ctmap-obs-"))
    obs = twin.manifest.get("obstacles", [])
    if obs:
        sc.edit(add=[_obstacle_object(o, twin._rt_tmp) for o in obs])
    twin._rt_scene = sc
    return sc


def drop_scene(twin: Twin) -> None:
    twin._rt_scene = None


def obstacle_mask(twin: Twin, obstacles: list[dict]) -> np.ndarray:
    """Cells whose centre lies inside any obstacle footprint."""
    if not obstacles:
        return np.zeros((twin.ny, twin.nx), bool)
    H = rasterize_heights([Polygon(o["polygon_m"]) for o in obstacles], [1.0] * len(obstacles), twin.nx, twin.ny,
                          twin.cell_size)
    return H > 0


def base_walkable(twin: Twin) -> np.ndarray:
    """Walkable mask of the buildings alone (without obstacles)."""
    h = twin.extra_arrays.get("building_height_m")
    if h is not None:
        return h <= 0
    return twin.walkable | obstacle_mask(twin, twin.manifest.get("obstacles", []))


def _retrace(twin: Twin, new: Twin, indices: list[int], walkable: np.ndarray) -> tuple[dict, dict]:
    """Re-trace BS ``indices`` of ``new`` on the cached scene; store raw hits and post-processed gains."""
    from .radio import post_process, trace_bs

    s = rt_settings(twin)
    t = time.perf_counter()
    cached = getattr(twin, "_rt_scene", None) is not None
    sc = rt_scene(twin)
    load_s = 0.0 if cached else time.perf_counter() - t
    off = tuple(twin.manifest.get("scene_offset_m", (0.0, 0.0, 0.0)))
    W, H = twin.nx * twin.cell_size, twin.ny * twin.cell_size
    times, raws = {}, {}
    for i in indices:
        t = time.perf_counter()
        raws[i] = trace_bs(sc, new.base_stations[i], size_m=(W, H), cell_size=twin.cell_size, settings=s,
                           seed=s.seed + i, offset_m=off)
        times[new.base_stations[i].name] = time.perf_counter() - t
    t = time.perf_counter()
    hit = new.extra_arrays.get("ray_hit")
    for i, raw in raws.items():
        new.path_gain[i] = post_process(raw, walkable, s.smoothing_radii, s.smoothing_min_hits).astype(np.float32)
        if hit is not None:
            hit[i] = raw > 0
    return times, {"post_process_s": time.perf_counter() - t, "scene_load_s": load_s}


# --------------------------------------------------------------------------- applying
def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def _who(ev: dict, who: str | None) -> str:
    if who:
        return who
    if ev.get("who"):
        return ev["who"]
    try:
        return f"{getpass.getuser()} (cli/api)"
    except Exception:
        return "unknown"


def _successor(twin: Twin, copy_arrays: bool) -> Twin:
    """The next version's Twin object: base stations and manifest copied; arrays copied only when the
    event rewrites them (``copy_arrays``), else shared with the current version (they stay unchanged)."""
    if copy_arrays:
        return twin.copy()
    import copy as _copy

    new = Twin(twin.path_gain, twin.walkable, [_copy.deepcopy(b) for b in twin.base_stations],
               cell_size=twin.cell_size, frequency_hz=twin.frequency_hz, landmarks=twin.landmarks,
               manifest=twin.manifest, extra_arrays=dict(twin.extra_arrays), path=twin.path)
    if getattr(twin, "_buildings_geojson", None) is not None:
        new._buildings_geojson = twin._buildings_geojson
    return new


def _compute(twin: Twin, ev: dict) -> tuple[Twin, dict, dict, dict]:
    """New state for a validated event: (new twin, reverse-delta arrays, recomputed record, timings)."""
    kind = ev["type"]
    new = _successor(twin, copy_arrays=kind not in ("set_power", "disable_bs", "enable_bs"))
    before: dict[str, np.ndarray] = {}
    timings: dict = {}
    if kind in ("set_power", "disable_bs", "enable_bs"):
        bs = new.base_stations[new.bs_index(ev["bs"])]
        if kind == "set_power":
            bs.power_dbm = ev["power_dbm"]
        else:
            bs.enabled = kind == "enable_bs"
        rec = {"traced_bs": [], "rescaled": [bs.name], "mask": False, "what": "rescaled stored path gain (no ray tracing)"}
    elif kind == "move_bs":
        i = new.bs_index(ev["bs"])
        bs = new.base_stations[i]
        old_pos = np.array(bs.position_m)
        bs.position_m = tuple(ev["position_m"])
        if "look_at_m" in ev:
            bs.look_at_m, bs.orientation_deg = tuple(ev["look_at_m"]), None
        elif "orientation_deg" in ev:
            bs.orientation_deg, bs.look_at_m = tuple(ev["orientation_deg"]), None
        elif bs.look_at_m is not None:  # keep the pointing direction: shift the look-at point along
            bs.look_at_m = tuple(float(v) for v in np.array(bs.look_at_m) + (np.array(bs.position_m) - old_pos))
        before[f"path_gain_{i}"] = twin.path_gain[i].copy()
        if "ray_hit" in twin.extra_arrays:
            before[f"ray_hit_{i}"] = twin.extra_arrays["ray_hit"][i].copy()
        tr, pp = _retrace(twin, new, [i], new.walkable)
        timings.update({"trace_s": sum(tr.values()), "trace_per_bs_s": tr, **pp})
        rec = {"traced_bs": [bs.name], "rescaled": [], "mask": False, "what": f"re-traced {bs.name} only"}
    else:
        obs = list(new.manifest.get("obstacles", []))
        if kind == "add_obstacle":
            ob = {k: ev[k] for k in ("name", "polygon_m", "height_m", "material", "z0_m")}
            obs.append(ob)
        else:
            obs = [o for o in obs if o["name"] != ev["name"]]
        new.manifest["obstacles"] = obs
        t = time.perf_counter()
        walk = base_walkable(twin) & ~obstacle_mask(twin, obs)
        timings["mask_s"] = time.perf_counter() - t
        before["path_gain"] = twin.path_gain.copy()
        before["walkable"] = np.packbits(twin.walkable)
        if "ray_hit" in twin.extra_arrays:
            before["ray_hit"] = np.packbits(twin.extra_arrays["ray_hit"])
        t = time.perf_counter()
        sc = rt_scene(twin)
        if kind == "add_obstacle":
            sc.edit(add=[_obstacle_object(ob, twin._rt_tmp)])
        else:
            sc.edit(remove=[f"obs-{ev['name']}"])
        timings["scene_edit_s"] = time.perf_counter() - t
        new.walkable = walk
        try:
            tr, pp = _retrace(twin, new, list(range(new.n_bs)), walk)
        except BaseException:
            drop_scene(twin)  # the cached scene no longer matches the twin: reload on next use
            raise
        timings.update({"trace_s": sum(tr.values()), "trace_per_bs_s": tr, **pp})
        changed = int((walk != twin.walkable).sum())
        rec = {"traced_bs": [b.name for b in new.base_stations], "rescaled": [], "mask": True,
               "mask_cells_changed": changed, "what": "scene edited, all BS re-traced, walkable mask updated"}
    new.invalidate()
    return new, before, rec, timings


def _version_record(twin: Twin, ev: dict, who: str, rec: dict, timings: dict, arrays: list[str]) -> dict:
    return {"version": twin.version + 1, "parent": twin.version, "time": _now(), "who": who, "event": ev,
            "recomputed": rec, "timings_s": timings, "delta_arrays": arrays,
            "previous": {"base_stations": [b.to_dict() for b in twin.base_stations],
                         "obstacles": list(twin.manifest.get("obstacles", []))}}


def _commit(twin: Twin, new: Twin, record: dict, before: dict, save) -> dict:
    """Write the new version (atomically when saving) and adopt it into ``twin``."""
    new.manifest["version"] = record["version"]
    events = list(new.manifest.get("events", []))
    events.append({k: record[k] for k in ("version", "time", "who", "event")})
    new.manifest["events"] = events
    t = time.perf_counter()
    if save:
        from .store import save_twin

        target = twin.path if save is True else Path(save)
        if target is None:
            raise InvalidEvent("this twin has no directory to save the update into; pass save=DIR")

        def extra(tmp: Path):
            vd = tmp / "versions"
            vd.mkdir(exist_ok=True)
            if before:
                np.savez_compressed(vd / f"v{record['version']}.npz", **before)
            (vd / f"v{record['version']}.json").write_text(json.dumps(record, indent=1, default=_jd))

        save_twin(new, target, extra_files=extra)
        record["timings_s"]["save_s"] = time.perf_counter() - t
    else:
        twin._pending_versions = getattr(twin, "_pending_versions", []) + [(record, before)]
        new._pending_versions = twin._pending_versions
    # adopt: the caller's twin object becomes the new version (cached scene kept); the maps of the
    # version before are remembered so that replan() can prove which routes stay optimal
    previous = {"version": twin.version, "rss_dbm": twin.rss_dbm, "walkable": twin.walkable}
    scene, tmpd = getattr(twin, "_rt_scene", None), getattr(twin, "_rt_tmp", None)
    old_grid = twin._cache.get("grid", twin.__dict__.get("_prev_grid"))
    twin.__dict__.update(new.__dict__)
    twin._rt_scene, twin._rt_tmp = scene, tmpd
    if old_grid is not None:
        twin._prev_grid = old_grid  # its prepared bounds may be inherited by the next grid
    twin._previous = previous
    twin._cache.pop("grid", None)  # the derived layers in the cache are the new version's own: kept
    return record


def _jd(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def apply_event(twin: Twin, event: dict, *, who: str | None = None, save=None) -> dict:
    """Apply one event to ``twin`` (in place); return ``{version, event, recomputed, timings_s, ...}``.

    ``save``: ``True`` writes the new version into ``twin.path`` (atomically), a path writes there,
    ``None``/``False`` keeps it in memory (the reverse delta is kept in memory for rollback).
    On any error the twin (object and directory) stays at its previous version.
    """
    t0 = time.perf_counter()
    ev = validate_event(twin, event)
    t1 = time.perf_counter()
    try:
        new, before, rec, timings = _compute(twin, ev)
        timings["validate_s"] = t1 - t0
        t = time.perf_counter()
        _ = new.rss_dbm, new.serving_bs  # derive the signal layers now so the timing includes them
        timings["derive_s"] = time.perf_counter() - t
        record = _version_record(twin, ev, _who(ev, who), rec, timings, sorted(before))
        _commit(twin, new, record, before, save)
    except BaseException:
        if ev["type"] in ("add_obstacle", "remove_obstacle"):
            drop_scene(twin)  # the cached scene may hold the edit; the twin does not
        raise
    timings["total_s"] = time.perf_counter() - t0
    return {"version": record["version"], "event": ev, "recomputed": rec, "timings_s": timings,
            "coverage_fraction": twin.coverage_fraction, "walkable_fraction": twin.walkable_fraction}


def prevalidate(twin: Twin, events: list) -> list[dict]:
    """Validate a batch in order against the state each event will meet (names of BS and obstacles
    evolve along the batch), without computing anything; raise :class:`InvalidEvent` on the first bad one."""
    shadow = _successor(twin, copy_arrays=False)
    out = []
    for k, ev in enumerate(events):
        try:
            e = validate_event(shadow, ev)
        except InvalidEvent as err:
            raise InvalidEvent(f"event #{k + 1}: {err.message}" if len(events) > 1 else err.message) from None
        obs = shadow.manifest.setdefault("obstacles", [])
        if e["type"] == "add_obstacle":
            obs.append({"name": e["name"], "polygon_m": e["polygon_m"]})
        elif e["type"] == "remove_obstacle":
            shadow.manifest["obstacles"] = [o for o in obs if o["name"] != e["name"]]
        out.append(e)
    return out


def apply_events(twin: Twin, events: list, *, who: str | None = None, save=None) -> list[dict]:
    """Apply a batch of events in order, all or nothing.

    The whole batch is validated first (:func:`prevalidate`), so a bad event anywhere changes nothing.
    Should a later step fail anyway (e.g. the ray tracer), the events already applied are undone by a
    rollback to the version before the batch (logged as such) and the error is raised.
    """
    if not isinstance(events, list) or not events:
        raise InvalidEvent("expected an event object or a non-empty list of events")
    prevalidate(twin, events)
    start = twin.version
    out = []
    try:
        for ev in events:
            out.append(apply_event(twin, ev, who=who, save=save))
    except BaseException:
        if twin.version > start:
            rollback(twin, start, who="(failed batch)", save=save)
        raise
    return out


def refresh_figures(twin: Twin) -> None:
    """Redraw the figures of a saved twin for its current version (atomic directory replace)."""
    from .figures import write_figures
    from .store import save_twin

    if twin.path is None:
        return
    save_twin(twin, twin.path, extra_files=lambda tmp: write_figures(twin, Path(tmp) / "figures"))


# --------------------------------------------------------------------------- versions and rollback
def _records(twin: Twin) -> dict[int, tuple[dict, dict]]:
    """Version records with their reverse-delta arrays: {version: (record, arrays)}."""
    out: dict[int, tuple[dict, dict]] = {}
    if twin.path is not None and (Path(twin.path) / "versions").is_dir():
        vd = Path(twin.path) / "versions"
        for f in vd.glob("v*.json"):
            rec = json.loads(f.read_text())
            npz = vd / f"v{rec['version']}.npz"
            out[rec["version"]] = (rec, npz if npz.is_file() else {})
    for rec, before in getattr(twin, "_pending_versions", []):
        out[rec["version"]] = (rec, before)
    return out


def list_versions(twin: Twin) -> list[dict]:
    """Every version of the twin: the build (1) and one row per applied event, oldest first."""
    rows = [{"version": 1, "time": twin.manifest.get("built_at", ""), "who": "build", "event": None}]
    for v, (rec, _) in sorted(_records(twin).items()):
        rows.append({k: rec.get(k) for k in ("version", "parent", "time", "who", "event", "recomputed")})
    return rows


def _arrays(a) -> dict:
    if isinstance(a, dict):
        return a
    with np.load(a, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def state_at(twin: Twin, version: int) -> Twin:
    """A copy of the twin as it was at ``version`` (walking the reverse deltas back)."""
    if not (1 <= version <= twin.version):
        raise InvalidEvent(f"version {version} does not exist (this twin has versions 1..{twin.version})")
    recs = _records(twin)
    t = twin.copy()
    for v in range(twin.version, version, -1):
        if v not in recs:
            raise InvalidEvent(f"the log of version {v} is missing; cannot roll back past it")
        rec, arr = recs[v]
        a = _arrays(arr)
        for k, val in a.items():
            if k == "path_gain":
                t.path_gain = val.astype(np.float32)
            elif k.startswith("path_gain_"):
                t.path_gain[int(k.rsplit("_", 1)[1])] = val
            elif k == "walkable":
                t.walkable = np.unpackbits(val, count=t.walkable.size).reshape(t.walkable.shape).astype(bool)
            elif k == "ray_hit":
                hit = t.extra_arrays["ray_hit"]
                t.extra_arrays["ray_hit"] = np.unpackbits(val, count=hit.size).reshape(hit.shape).astype(bool)
            elif k.startswith("ray_hit_"):
                t.extra_arrays["ray_hit"][int(k.rsplit("_", 1)[1])] = val
        t.base_stations = [BaseStation.from_dict(d) for d in rec["previous"]["base_stations"]]
        t.manifest["obstacles"] = list(rec["previous"]["obstacles"])
    t.invalidate()
    return t


def rollback(twin: Twin, version: int, *, who: str | None = None, save=None) -> dict:
    """Restore the maps, base stations and obstacles of ``version`` exactly, as a new version."""
    t0 = time.perf_counter()
    old = state_at(twin, version)
    changed = {}
    if not np.array_equal(old.path_gain, twin.path_gain):
        changed["path_gain"] = twin.path_gain.copy()
    if not np.array_equal(old.walkable, twin.walkable):
        changed["walkable"] = np.packbits(twin.walkable)
    if "ray_hit" in twin.extra_arrays and not np.array_equal(old.extra_arrays["ray_hit"], twin.extra_arrays["ray_hit"]):
        changed["ray_hit"] = np.packbits(twin.extra_arrays["ray_hit"])
    new = twin.copy()
    new.path_gain, new.walkable = old.path_gain, old.walkable
    new.extra_arrays = old.extra_arrays
    new.base_stations = old.base_stations
    new.manifest["obstacles"] = list(old.manifest.get("obstacles", []))
    new.invalidate()
    ev = {"type": "rollback", "to_version": int(version)}
    rec = {"traced_bs": [], "rescaled": [], "mask": "walkable" in changed, "what": f"restored version {version}"}
    timings = {"restore_s": time.perf_counter() - t0}
    record = _version_record(twin, ev, _who(ev, who), rec, timings, sorted(changed))
    scene_changed = old.manifest.get("obstacles", []) != twin.manifest.get("obstacles", [])
    _commit(twin, new, record, changed, save)
    if scene_changed:
        drop_scene(twin)
    timings["total_s"] = time.perf_counter() - t0
    return {"version": record["version"], "event": ev, "recomputed": rec, "timings_s": timings}


# --------------------------------------------------------------------------- re-planning
def _route_request(r) -> dict:
    """Normalise an active route: a Route, or {"start": [x, y], "end": [x, y], "objective", options...}."""
    if hasattr(r, "cells") and hasattr(r, "objective"):
        return {"start": tuple(r.path_m[0]), "end": tuple(r.path_m[-1]), "objective": r.objective,
                "options": {k: v for k, v in r.options.items() if k in ("threshold_dbm", "lam", "max_detour")},
                "old_cells": np.asarray(r.cells), "id": getattr(r, "id", None), "version": r.twin_version}
    if isinstance(r, dict) and "start" in r and "end" in r:
        opts = {k: r[k] for k in ("threshold_dbm", "lam", "max_detour", "snap") if k in r}
        opts.update(r.get("options", {}))
        old = r.get("cells") if r.get("cells") is not None else r.get("route")
        if hasattr(old, "cells"):
            old = old.cells
        return {"start": tuple(r["start"]), "end": tuple(r["end"]), "objective": r.get("objective", "inverse-signal"),
                "options": opts, "old_cells": None if old is None else np.asarray(old), "id": r.get("id"),
                "version": r.get("twin_version", getattr(r.get("route"), "twin_version", None))}
    raise InvalidEvent("an active route must be a Route or {start: [x, y], end: [x, y], objective, ...}")


#: Objectives whose optimum provably survives an update that only *weakens* cells off the route
#: (every cost minimiser with per-cell costs that cannot fall); ``paper`` is a tree-growing rule, not a
#: cost minimiser, so it is always re-planned.
SKIPPABLE = ("shortest", "inverse-signal", "widest", "coverage", "balanced")


class _Change:
    """What changed between the previous version and the current one (computed once per replan)."""

    def __init__(self, twin: Twin):
        prev = getattr(twin, "_previous", None)
        self.prev_version = prev["version"] if prev else None
        if prev is None:
            return
        w0, w1 = prev["walkable"], twin.walkable
        s0, s1 = prev["rss_dbm"], twin.rss_dbm
        self.opened = bool((w1 & ~w0).any())  # cells that became walkable: new paths exist
        self.signal_changed = w1 & (s1 != s0)
        self.only_weaker = bool((s1[self.signal_changed] <= s0[self.signal_changed]).all())
        self.smax_same = bool(w1.any() and s1[w1].max() == s0[w0].max()) if w0.any() else False
        self.walkable = w1
        self.s0, self.s1 = s0, s1

    def none_rose_to(self, threshold_dbm: float) -> bool:
        """No walkable cell went from below ``threshold_dbm`` to at or above it."""
        return not bool((self.walkable & (self.s0 < threshold_dbm) & (self.s1 >= threshold_dbm)).any())


def _unaffected(ch: _Change, q: dict) -> str | None:
    """Why the old route is provably still optimal on the new version, or None (then re-plan).

    The old route was optimal on the previous version. If no cell became walkable and every old
    cell is still walkable, it stays optimal whenever no route's cost fell and its own cost is the
    same: every other route can only have become worse (also for the tie-breaks by length of
    ``widest`` and ``coverage``). Per objective that holds when

    - ``inverse-signal``, ``balanced``: signals only fell, none on the route, and the normalising
      strongest signal ``S_max`` is unchanged (their costs depend on ``S - S_max``);
    - ``widest`` (which uses ``S`` in dBm, no normalisation): signals only fell and the route's own
      weakest cell is as strong as before (no path's bottleneck rose, the route's did not fall);
    - ``coverage`` (which sees only which cells lie below the threshold ``T``): no cell rose from
      below ``T`` to ``T`` or above, and no cell of the route changed sides of ``T``.
    """
    old = q["old_cells"]
    if ch.prev_version is None or old is None or not len(old) or q.get("version") != ch.prev_version:
        return None
    if q["objective"] not in SKIPPABLE or q["options"].get("max_detour") is not None or ch.opened:
        return None
    if not ch.walkable[old[:, 1], old[:, 0]].all():
        return None
    if q["objective"] == "shortest":
        return "mask only shrank off the route; lengths do not depend on the signal"
    ox, oy = old[:, 0], old[:, 1]
    if q["objective"] == "widest":
        if ch.only_weaker and ch.s1[oy, ox].min() == ch.s0[oy, ox].min():
            return "signals only fell and the route's weakest cell did not: the old route is still optimal"
        return None
    if q["objective"] == "coverage":
        t = float(q["options"].get("threshold_dbm", -100.0))
        if ch.none_rose_to(t) and np.array_equal(ch.s1[oy, ox] < t, ch.s0[oy, ox] < t):
            return "no cell rose above the threshold and none of the route crossed it: the old route is still optimal"
        return None
    if not ch.only_weaker or not ch.smax_same or ch.signal_changed[oy, ox].any():
        return None
    return "signals only fell, none on the route, S_max unchanged: the old route is still optimal"


#: Rough search effort per objective, largest first: the parallel re-plan starts the longest searches
#: first so that the threads finish together (the order of the results never depends on it).
_EFFORT = {"widest": 0, "coverage": 1, "balanced": 2, "inverse-signal": 3, "paper": 4, "shortest": 5}
_POOL: dict = {}
_POOL_LOCK = threading.Lock()


def _executor(n: int) -> ThreadPoolExecutor:
    """The process's re-plan thread pool of ``n`` workers (made on first use, kept)."""
    with _POOL_LOCK:
        ex = _POOL.get(n)
        if ex is None:
            ex = _POOL[n] = ThreadPoolExecutor(n, thread_name_prefix="ctmap-replan")
        return ex


def replan(twin: Twin, routes: list, *, threads: int | None = None) -> dict:
    """Re-plan active routes on the twin's current version and report what changed.

    Per route: ``changed`` (cell sequence differs), ``blocked_cells`` (cells of the old route that are
    no longer walkable), length and signal deltas (new minus old, where the old route is scored on the
    *current* maps), the new route's dict, or an ``error`` (e.g. NoRoute) when none exists now.
    A route planned on the version just before the last update is kept without a search when the
    update provably cannot have changed its optimum (:func:`_unaffected`; ``kept`` gives the reason).
    The routing grid is the twin's grid of the current version (built now, after an update, from the
    new maps; a twin changed by hand must be ``invalidate()``-d first, as always).

    Routes are searched in ``threads`` parallel threads (default
    :func:`ctmap.routing.grid.search_threads`: ``CTMAP_THREADS``, else up to 2), each search in its
    own workspace of the shared grid with the GIL released; every route's search is the same
    deterministic search as in a serial re-plan, and the rows keep the order of ``routes``, so the
    report equals the serial one (``threads=1``) apart from the timings.
    """
    from ..routing.grid import search_threads

    t0 = time.perf_counter()
    grid = twin.grid()
    ch = _Change(twin)
    t_grid = time.perf_counter() - t0
    qs = [_route_request(r) for r in routes]
    whys = [_unaffected(ch, q) for q in qs]
    n = search_threads() if threads is None else max(1, int(threads))
    todo = sum(w is None for w in whys)
    if n <= 1 or todo <= 1:
        rows = [_replan_row(twin, grid, k, q, why) for k, (q, why) in enumerate(zip(qs, whys))]
    else:
        order = sorted(range(len(qs)), key=lambda k: (whys[k] is not None, _EFFORT.get(qs[k]["objective"], 9), k))
        ex = _executor(n)
        futs = {k: ex.submit(_replan_row, twin, grid, k, qs[k], whys[k]) for k in order}
        rows = [futs[k].result() for k in range(len(qs))]  # the first failure in route order is raised
    return {"twin_version": twin.version, "routes": rows, "changed": sum(bool(r.get("changed")) for r in rows),
            "timings_s": {"grid_s": t_grid, "total_s": time.perf_counter() - t0}}


def _replan_row(twin: Twin, grid, k: int, q: dict, why: str | None) -> dict:
    """One route's row of :func:`replan` (kept when ``why`` says so, else searched again)."""
    from ..routing import route_stats

    if why is not None:
        return {"index": k, "id": q["id"], "objective": q["objective"], "start": list(q["start"]),
                "end": list(q["end"]), "changed": False, "blocked_cells": 0, "kept": why,
                "route": _kept_route(grid, q, twin.version).to_dict()}
    row: dict = {"index": k, "id": q["id"], "objective": q["objective"], "start": list(q["start"]),
                 "end": list(q["end"])}
    old = q["old_cells"]
    if old is not None and len(old):
        row["blocked_cells"] = int((~twin.walkable[old[:, 1], old[:, 0]]).sum())
        old_now = route_stats(grid, old)
    else:
        old_now = None
    try:
        new = grid.route(q["start"], q["end"], objective=q["objective"], **q["options"])
        new.twin_version = twin.version
    except CTMapError as e:
        row.update({"changed": True, "error": e.to_dict()})
        return row
    row["route"] = new.to_dict()
    if old is not None:
        row["changed"] = not (len(old) == len(new.cells) and np.array_equal(old, new.cells))
    if old_now is not None:
        ns = new.stats
        row["delta"] = {"length_m": ns["length_m"] - old_now["length_m"],
                        "mean_rss_db": _d(ns["mean_rss_dbm"], old_now["mean_rss_dbm"]),
                        "min_rss_db": _d(ns["min_rss_dbm"], old_now["min_rss_dbm"])}
        row["old_route_now"] = {k: old_now[k] for k in ("length_m", "mean_rss_dbm", "min_rss_dbm", "outage_m")}
    return row


def _kept_route(grid, q: dict, version: int):
    """The old route re-stamped on the current grid (same cells, cost and statistics recomputed)."""
    from ..routing import Route

    cells = np.asarray(q["old_cells"])
    opts = {k: v for k, v in q["options"].items() if k in ("threshold_dbm", "lam")}
    r = Route(grid, q["objective"], cells, grid.path_cost(cells, q["objective"], **opts), options=opts)
    r.twin_version = version
    return r


def _d(a, b):
    return None if a is None or b is None else float(a) - float(b)
