"""Walkability layers: what blocks a pedestrian besides buildings, read from the twin's own OSM source.

The grid's walkable mask is the conjunction of layers (:data:`LAYERS`), each a boolean raster of
blocked cells ``[ny, nx]`` (row 0 southmost) built from named OSM tags (:data:`LAYER_TAGS`):

- ``buildings``: the footprints' height map > 0 (always on: routes never go through walls);
- ``water``: areas ``natural=water``, ``waterway=riverbank|dock`` and, where the extract has a
  ``natural=coastline``, the sea side of it (OSM draws coastlines with the land on the left);
  underground water (``tunnel``, ``covered=yes``, ``layer`` < 0) is skipped;
- ``rail``: tracks at grade, ``railway=rail|light_rail|narrow_gauge`` (not on a bridge, not in a
  tunnel) buffered by :data:`RAIL_HALF_WIDTH_M` either side of the centre line (the track bed:
  sleepers 2.6 m long plus ballast shoulders, about 4 m per track), plus ``landuse=railway`` areas;
  trams (``railway=tram``) run in streets and do not block;
- ``barriers``: lines ``barrier=wall|fence|retaining_wall|hedge|city_wall`` rasterised as a
  supercover (:func:`ctmap.raster.supercover_lines`), so no move, straight or diagonal, crosses
  one; a hedge mapped as an area blocks its area too.

Pedestrian ways across those features are carved back out (never out of buildings). A pedestrian
way is any ``highway=*`` except motorways and trunk roads, ``foot=no`` and ways in tunnels or
below ground; its cells are those within :data:`PATH_HALF_WIDTH_M` of its centre line plus the
supercover of the line (4-connected, so a carved way is a passage):

- bridges (``bridge=*`` other than ``no``) are carved out of water, rail and barriers along their
  whole length;
- inside water and ``landuse=railway`` areas every pedestrian way (and pedestrian area, and
  ``man_made=pier``) is carved out (piers, quays, station forecourts);
- where a pedestrian way crosses a track or a barrier line (a level crossing, a gap in a fence),
  its cells within :data:`CROSSING_RADIUS_M` of the crossing point are carved out of that layer;
- nodes ``railway=level_crossing|crossing`` open a disc of :data:`LEVEL_CROSSING_RADIUS_M` in the
  rail layer; nodes ``barrier=gate|entrance|kissing_gate|...`` (:data:`GATE_VALUES`) and
  ``entrance=*`` open a disc of :data:`GATE_RADIUS_M` in the barriers layer; platforms
  (``railway=platform``) are carved out of rail.

Radii are in metres and never smaller than two cells, so a carved opening is a passage at any
cell size. ``blocked_by`` (uint8, ``[ny, nx]``) keeps bit ``LAYERS.index(name)`` set where a layer
blocks a cell, so figures and the web page can show each layer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import box

from ..errors import InvalidInput
from ..raster import rasterize_heights, supercover_lines
from . import osm as osmmod

LAYERS = ("buildings", "water", "rail", "barriers")
LAYER_TAGS = {
    "buildings": ["building=*"],
    "water": ["natural=water", "waterway=riverbank", "waterway=dock", "natural=coastline (sea side)"],
    "rail": ["railway=rail", "railway=light_rail", "railway=narrow_gauge", "landuse=railway"],
    "barriers": ["barrier=wall", "barrier=fence", "barrier=retaining_wall", "barrier=hedge", "barrier=city_wall"],
}
CARVE_TAGS = {  # what is carved back out of each layer (highway=* means a pedestrian way, see the module doc)
    "water": ["highway=* inside water (piers, quays)", "man_made=pier", "bridge=*"],
    "rail": ["bridge=*", "highway=* crossing a track", "highway=* inside landuse=railway",
             "railway=level_crossing|crossing", "railway=platform"],
    "barriers": ["bridge=*", "highway=* crossing the line", "barrier=gate|entrance|kissing_gate|...", "entrance=*"],
}
RAIL_VALUES = ("rail", "light_rail", "narrow_gauge")
BARRIER_VALUES = ("wall", "fence", "retaining_wall", "hedge", "city_wall")
GATE_VALUES = ("gate", "entrance", "kissing_gate", "swing_gate", "lift_gate", "stile", "turnstile",
               "full-height_turnstile", "wicket_gate", "sliding_gate", "hampshire_gate", "bump_gate", "cattle_grid")
NOT_PEDESTRIAN = ("motorway", "motorway_link", "trunk", "trunk_link", "construction", "proposed", "raceway")
RAIL_HALF_WIDTH_M = 2.0  # track bed either side of a track's centre line
PATH_HALF_WIDTH_M = 1.0  # a carved pedestrian way: 2 m wide (plus its supercover)
CROSSING_RADIUS_M = 10.0  # how far from a crossing point a way is carved out of a track or barrier
LEVEL_CROSSING_RADIUS_M = 3.0
GATE_RADIUS_M = 2.0
PLATFORM_HALF_WIDTH_M = 1.5  # a platform mapped as a line
MARGIN_M = 30.0  # features read this far beyond the window, so edges are rasterised like the inside

# one query for every feature the layers and carve-outs read (pyrosm keeps a feature matching any key)
_PBF_FILTER = {"natural": ["water", "coastline"], "waterway": ["riverbank", "dock"],
               "railway": [*RAIL_VALUES, "platform", "level_crossing", "crossing"], "landuse": ["railway"],
               "barrier": [*BARRIER_VALUES, *GATE_VALUES], "highway": True, "entrance": True, "man_made": ["pier"]}
_XML_TAGS = {"natural": ["water", "coastline"], "waterway": ["riverbank", "dock"],
             "railway": [*RAIL_VALUES, "platform", "level_crossing", "crossing"], "landuse": "railway",
             "barrier": [*BARRIER_VALUES, *GATE_VALUES], "highway": True, "entrance": True, "man_made": "pier"}


def check_layer_names(names) -> tuple[str, ...]:
    """The chosen layers in :data:`LAYERS` order; ``None`` means all. ``buildings`` is always on.

    Raises :class:`InvalidInput` naming the unknown layer and the valid ones.
    """
    if names is None:
        return LAYERS
    if isinstance(names, str):
        names = [n for n in names.replace(" ", "").split(",") if n]
    names = [str(n).strip().lower() for n in names]
    bad = [n for n in names if n not in LAYERS]
    if bad:
        raise InvalidInput(f"unknown walkable layer(s) {', '.join(repr(b) for b in bad)}; valid layers: "
                           f"{', '.join(LAYERS)} (comma-separated, e.g. buildings,water,rail,barriers)")
    return tuple(n for n in LAYERS if n in names or n == "buildings")


# --------------------------------------------------------------------------- reading
def layer_source(scenario: str | None = None, osm=None, bbox=None):
    """Where the layers are read: ``("pbf", path)``, ``("xml", path)``, ``("bbox", (S, W, N, E))`` or
    ``None`` (a GeoJSON of footprints, or a scene: only the buildings layer)."""
    if bbox is not None:
        return ("bbox", tuple(bbox))
    path = osmmod.map_file(scenario, osm)
    if path is None:
        return None
    return ("pbf", str(path)) if path.name.lower().endswith(".pbf") else ("xml", str(path))


def read_features(source) -> list[osmmod.Feature]:
    """The raw features (WGS84) the layers and carve-outs use, from a :func:`layer_source`."""
    if source is None:
        return []
    kind, where = source
    try:
        if kind == "pbf":
            return osmmod.pbf_features(where, _PBF_FILTER, keep_nodes=True, keep_ways=True, keep_relations=True)
        import osmnx as ox  # lazy: pulls geopandas and networkx

        try:
            if kind == "xml":
                return osmmod._frame_features(ox.features_from_xml(str(where), tags=_XML_TAGS))
            s, w, n, e = where
            return osmmod._frame_features(ox.features_from_bbox((w, s, e, n), tags=_XML_TAGS))
        except ox._errors.InsufficientResponseError:
            return []
    except InvalidInput:
        raise
    except Exception as e:  # readers raise bare exceptions on corrupt files or no network
        raise InvalidInput(f"cannot read the walkability layers from {kind} '{where}' ({type(e).__name__}: "
                           f"{str(e)[:160]}); build with --walkable-layers buildings to skip them") from None


# --------------------------------------------------------------------------- classification
def _tag(tags: dict, key: str) -> str:
    v = tags.get(key)
    return v if isinstance(v, str) else ""


def _below_ground(tags: dict) -> bool:
    try:
        layer = float(_tag(tags, "layer").split(";")[0] or 0)
    except ValueError:
        layer = 0.0
    return _tag(tags, "tunnel") not in ("", "no") or _tag(tags, "covered") == "yes" or layer < 0


def _bridge(tags: dict) -> bool:
    return _tag(tags, "bridge") not in ("", "no")


def role(tags: dict, geom_type: str) -> str | None:
    """What a feature is for the layers: ``water``, ``coastline``, ``rail_track``, ``rail_area``,
    ``barrier_line``, ``barrier_area``, ``path``, ``bridge_path``, ``platform``, ``level_crossing``,
    ``gate``, or None (ignored)."""
    point = geom_type in ("Point", "MultiPoint")
    area = geom_type in ("Polygon", "MultiPolygon")
    if point:
        if _tag(tags, "railway") in ("level_crossing", "crossing"):
            return "level_crossing"
        if _tag(tags, "barrier") in GATE_VALUES or _tag(tags, "entrance"):
            return "gate"
        return None
    hw = _tag(tags, "highway")
    if hw:
        if hw in NOT_PEDESTRIAN or _tag(tags, "foot") == "no" or _below_ground(tags):
            return None
        return "bridge_path" if _bridge(tags) else "path"
    if _tag(tags, "man_made") == "pier":
        return "path"
    if _tag(tags, "railway") == "platform":
        return None if _below_ground(tags) else "platform"
    if _tag(tags, "natural") == "coastline":
        return "coastline"
    if area and (_tag(tags, "natural") == "water" or _tag(tags, "waterway") in ("riverbank", "dock")):
        return None if _below_ground(tags) else "water"
    if _tag(tags, "railway") in RAIL_VALUES and not area:
        return None if _below_ground(tags) or _bridge(tags) else "rail_track"
    if area and _tag(tags, "landuse") == "railway":
        return "rail_area"
    if _tag(tags, "barrier") in BARRIER_VALUES:
        if area and _tag(tags, "barrier") == "hedge" and _tag(tags, "area") != "no":
            return "barrier_area"
        return "barrier_line"
    return None


def local_features(features, window: osmmod.Window) -> dict[str, list]:
    """Features by :func:`role`, projected into the window's local frame (metres) and cropped to the
    window plus :data:`MARGIN_M`: ``{role: [(geometry, tags), ...]}``."""
    out: dict[str, list] = {}
    if not features:
        return out
    geoms = osmmod.project(features, window.epsg)
    clip = box(-MARGIN_M, -MARGIN_M, window.width_m + MARGIN_M, window.height_m + MARGIN_M)
    for f, g in zip(features, geoms):
        r = role(f.tags, g.geom_type)
        if r is None:
            continue
        g = shapely.affinity.translate(shapely.make_valid(g), -window.x0, -window.y0)
        if r == "barrier_line" and g.geom_type in ("Polygon", "MultiPolygon"):
            g = g.boundary  # a closed fence around a yard is a line, not an area
        if r in ("coastline",):  # kept whole: its side is read from its direction
            if g.intersects(clip):
                out.setdefault(r, []).append((g, f.tags))
            continue
        g = g.intersection(clip) if g.intersects(clip) else None
        if g is not None and not g.is_empty:
            out.setdefault(r, []).append((g, f.tags))
    return out


# --------------------------------------------------------------------------- rasters
def _polys(geoms) -> list:
    out = []
    for g in geoms:
        for p in getattr(g, "geoms", [g]):
            if p.geom_type == "Polygon" and p.area > 0:
                out.append(p)
            elif p.geom_type == "MultiPolygon":
                out.extend(p.geoms)
    return out


def _lines(geoms) -> list:
    out = []
    for g in geoms:
        for p in getattr(g, "geoms", [g]):
            if p.geom_type in ("LineString", "LinearRing"):
                out.append(p)
            elif p.geom_type in ("Polygon", "MultiPolygon"):
                out.extend(_lines([p.boundary]))
            elif p.geom_type == "MultiLineString":
                out.extend(p.geoms)
    return out


def area_mask(geoms, nx: int, ny: int, cell: float) -> np.ndarray:
    """Cells whose centre lies inside one of the (multi)polygons ``geoms`` (local metres)."""
    polys = _polys(geoms)
    return rasterize_heights(polys, [1.0] * len(polys), nx, ny, cell) > 0 if polys else np.zeros((ny, nx), bool)


def band_mask(lines, half_width_m: float, nx: int, ny: int, cell: float) -> np.ndarray:
    """Cells within ``half_width_m`` of the lines (centre inside the buffer) plus their supercover."""
    lines = _lines(lines)
    if not lines:
        return np.zeros((ny, nx), bool)
    buf = [shapely.buffer(ln, half_width_m, cap_style="flat") for ln in lines]
    return area_mask(buf, nx, ny, cell) | supercover_lines(lines, nx, ny, cell)


def disc_mask(points, radius_m: float, nx: int, ny: int, cell: float) -> np.ndarray:
    """Cells whose centre lies within ``max(radius_m, 2 cells)`` of one of the points (local metres)."""
    r = max(radius_m, 2.0 * cell)
    pts = [p for g in points for p in getattr(g, "geoms", [g]) if p.geom_type == "Point"]
    return area_mask([p.buffer(r, 16) for p in pts], nx, ny, cell) if pts else np.zeros((ny, nx), bool)


def sea_polygons(coastlines, width_m: float, height_m: float) -> list:
    """The sea inside the window (plus :data:`MARGIN_M`): faces of the window cut by the coastline
    that lie on its right-hand side (OSM coastlines keep the land on the left). A coastline that
    ends inside the window (a fragment cut off by the extract) leaves its face undecided: land."""
    lines = _lines(coastlines)
    if not lines:
        return []
    frame = box(-MARGIN_M, -MARGIN_M, width_m + MARGIN_M, height_m + MARGIN_M)
    lines = _lines([ln.intersection(frame.buffer(10.0)) for ln in lines])  # the side is read near the window only
    cut = shapely.union_all([frame.boundary, *[ln.intersection(frame) for ln in lines]])
    faces = list(shapely.polygonize([cut]).geoms)
    right = shapely.union_all([shapely.buffer(ln, -1.0, single_sided=True) for ln in lines])
    left = shapely.union_all([shapely.buffer(ln, 1.0, single_sided=True) for ln in lines])
    out = []
    for f in faces:  # a face the coastline bounds has one side of it only; a fragment that ends inside
        r, lft = f.intersection(right).area, f.intersection(left).area  # a face has both: it decides nothing
        if r > 0 and lft < 0.1 * r:
            out.append(f)
    return out


def crossings(ways, lines) -> list:
    """``(way, point)`` for every point where a pedestrian way crosses one of ``lines`` (a stretch
    the two share is not a crossing)."""
    if not ways or not lines:
        return []
    tree = shapely.STRtree(lines)
    out = []
    for w in ways:
        for k in tree.query(w, predicate="intersects"):
            x = w.intersection(lines[k])
            out.extend((w, p) for p in getattr(x, "geoms", [x]) if p.geom_type == "Point")
    return out


def _carve_crossings(pairs, nx, ny, cell) -> np.ndarray:
    """Cells of pedestrian ways within :data:`CROSSING_RADIUS_M` of their crossings (:func:`crossings`)."""
    r = max(CROSSING_RADIUS_M, 2 * cell)
    near = [w.intersection(p.buffer(r, 16)) for w, p in pairs]
    return band_mask(near, PATH_HALF_WIDTH_M, nx, ny, cell)


def layer_masks(features: dict[str, list], nx: int, ny: int, cell: float) -> tuple[dict[str, np.ndarray], dict]:
    """Blocked cells of the water, rail and barrier layers after carving, and facts per layer.

    ``features`` is :func:`local_features`'s ``{role: [(geometry, tags)]}``. Returns
    ``({layer: mask [ny, nx] bool}, {layer: {"features": n, "carved_cells": n}})``.
    """
    g = {r: [x for x, _ in v] for r, v in features.items()}
    paths = _lines(g.get("path", []))
    bridges = _lines(g.get("bridge_path", []))
    bridge_cells = band_mask(bridges, PATH_HALF_WIDTH_M, nx, ny, cell)
    sea = sea_polygons(g.get("coastline", []), nx * cell, ny * cell)
    areas = _polys(g.get("water", []) + sea + g.get("rail_area", []))  # where every pedestrian way is carved
    if areas:
        zone = shapely.union_all(areas).buffer(PATH_HALF_WIDTH_M + 2 * cell)
        ways = [(x, t) for r in ("path", "bridge_path") for x, t in features.get(r, []) if x.intersects(zone)]
        inside = [x.intersection(zone) for x, _ in ways]
        # an area only with area=yes or a pier: a closed footway around a pond is a loop, not a pier
        inside_areas = [x.intersection(zone) for x, t in ways
                        if _tag(t, "area") == "yes" or _tag(t, "man_made") == "pier"]
    way_cells = np.zeros((ny, nx), bool)
    if areas:  # pedestrian areas (squares, piers mapped as areas) are carved whole, ways as bands
        way_cells = band_mask(inside, PATH_HALF_WIDTH_M, nx, ny, cell) | area_mask(inside_areas, nx, ny, cell)
    platforms = area_mask(g.get("platform", []), nx, ny, cell) | band_mask(
        [x for x in g.get("platform", []) if x.geom_type.endswith("LineString")], PLATFORM_HALF_WIDTH_M, nx, ny, cell)
    masks, facts = {}, {}

    water = area_mask(g.get("water", []) + sea, nx, ny, cell)
    carve = way_cells
    masks["water"] = water & ~carve
    facts["water"] = {"features": len(g.get("water", [])), "coastlines": len(g.get("coastline", [])),
                      "sea_polygons": len(sea), "carved_cells": int((water & carve).sum())}

    tracks = _lines(g.get("rail_track", []))
    corridor = band_mask(tracks, RAIL_HALF_WIDTH_M, nx, ny, cell)
    yard = area_mask(g.get("rail_area", []), nx, ny, cell)
    at_grade = crossings(paths, tracks)
    carve_tracks = bridge_cells | platforms | _carve_crossings(at_grade, nx, ny, cell) | disc_mask(
        g.get("level_crossing", []), LEVEL_CROSSING_RADIUS_M, nx, ny, cell)
    rail = (corridor & ~carve_tracks) | (yard & ~(way_cells | platforms))
    masks["rail"] = rail
    facts["rail"] = {"features": len(tracks) + len(g.get("rail_area", [])), "tracks": len(tracks),
                     "areas": len(g.get("rail_area", [])), "level_crossing_nodes": len(g.get("level_crossing", [])),
                     "crossings": len(at_grade),
                     "carved_cells": int(((corridor | yard) & ~rail).sum()), "half_width_m": RAIL_HALF_WIDTH_M}

    blines = _lines(g.get("barrier_line", []) + g.get("barrier_area", []))
    barrier = supercover_lines(blines, nx, ny, cell) | area_mask(g.get("barrier_area", []), nx, ny, cell)
    gaps = crossings(paths, blines)
    carve_b = bridge_cells | _carve_crossings(gaps, nx, ny, cell) | disc_mask(g.get("gate", []), GATE_RADIUS_M, nx, ny, cell)
    masks["barriers"] = barrier & ~carve_b
    on_line = shapely.union_all(blines) if blines else None
    gates = [p for p in g.get("gate", []) if on_line is not None and shapely.dwithin(on_line, p, GATE_RADIUS_M)]
    facts["barriers"] = {"features": len(g.get("barrier_line", [])) + len(g.get("barrier_area", [])),
                         "gates_on_barriers": len(gates), "crossings": len(gaps),
                         "carved_cells": int((barrier & carve_b).sum())}
    return masks, facts


# --------------------------------------------------------------------------- the build's entry
def walkable_layers(height_m: np.ndarray, cell: float, layers=None, *, window=None, source=None, progress=None):
    """The walkable mask from the chosen layers, the ``blocked_by`` bitmask and the manifest record.

    ``height_m`` the footprints' height map ``[ny, nx]`` (metres; > 0 is a building); ``cell`` metres;
    ``layers`` names (``None`` = all of :data:`LAYERS`); ``window`` the :class:`ctmap.twin.osm.Window`
    and ``source`` a :func:`layer_source` (``None`` for scenes and GeoJSON: buildings only).
    Returns ``(walkable [ny, nx] bool, blocked_by [ny, nx] uint8, record)`` where ``record`` is
    ``{layer: {"tags": [...], "cells": blocked cells, ...}}`` (layers may share cells; the optional
    layers add counts of their features and carved cells, and the carve-out rules and radii).
    """
    chosen = check_layer_names(layers)
    ny, nx = height_m.shape
    masks = {"buildings": np.asarray(height_m) > 0}
    facts: dict = {"buildings": {}}
    optional = [n for n in chosen if n != "buildings"]
    if optional and window is not None and source is not None:
        feats = local_features(read_features(source), window)
        more, more_facts = layer_masks(feats, nx, ny, cell)
        for n in optional:
            masks[n], facts[n] = more[n], more_facts[n]
    elif optional and progress is not None:
        progress(f"walkable layers: this source has buildings only ({', '.join(optional)} need an OSM source)")
    blocked_by = np.zeros((ny, nx), np.uint8)
    record = {}
    radii = {"path_half_width_m": PATH_HALF_WIDTH_M, "crossing_radius_m": CROSSING_RADIUS_M,
             "gate_radius_m": GATE_RADIUS_M, "level_crossing_radius_m": LEVEL_CROSSING_RADIUS_M}
    for n, m in masks.items():
        blocked_by |= (m.astype(np.uint8) << LAYERS.index(n))
        record[n] = {"tags": LAYER_TAGS[n], "cells": int(m.sum()), **facts.get(n, {})}
        if n != "buildings":
            record[n].update(cells_outside_buildings=int((m & ~masks["buildings"]).sum()), carved_by=CARVE_TAGS[n], **radii)
    walkable = blocked_by == 0
    if progress is not None:
        progress("walkable layers: " + ", ".join(f"{n} {record[n]['cells']} cells" for n in masks))
    return walkable, blocked_by, record


def layer_cells(record: dict) -> dict[str, int]:
    """``{layer: blocked cells}`` of a manifest's ``walkable_layers`` record."""
    return {k: int(v["cells"]) for k, v in record.items()}


def layer_of(blocked_by: np.ndarray, name: str) -> np.ndarray:
    """Boolean mask of the cells layer ``name`` blocks, from a ``blocked_by`` bitmask."""
    return (np.asarray(blocked_by) >> LAYERS.index(name)) & 1 == 1


__all__ = ["LAYERS", "LAYER_TAGS", "check_layer_names", "layer_source", "read_features", "role", "local_features",
           "area_mask", "band_mask", "disc_mask", "sea_polygons", "layer_masks", "walkable_layers", "layer_cells",
           "layer_of", "crossings"]
