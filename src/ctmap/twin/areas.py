"""Named areas of the map: parks, squares, pedestrian streets, the railway yard, water, cemeteries.

A route query names areas as often as buildings ("avoid Esplanadi", "via the park", "keep away from
the railway yard"). This module reads them from the twin's OpenStreetMap source and turns them into
landmarks with an outline (:attr:`ctmap.twin.model.Landmark.area_m`), so the reader matches their
names like any other place and "avoid <area>" keeps the route out of the area's own outline.

Reading (:func:`read_area_features`): ``.osm.pbf`` through pyrosm, ``.osm`` XML through osmnx, with
the tags of :data:`AREA_TAGS`; a GeoJSON source or an online bbox has none (the twin then has no
areas, as before). Polygons only; features below ground (``layer`` < 0: station levels, underground
platforms) and railway platforms are left out.

Kinds (:func:`area_kind`): ``park`` (leisure=park), ``garden``, ``playground``, ``square``
(place=square, or a pedestrian area whose Finnish name ends in -aukio / -tori), ``pedestrian_street``
(a pedestrian area named -katu / -kuja), ``pedestrian_area`` (any other named pedestrian area),
``railway`` (landuse=railway, railway=station polygons), ``water`` (natural=water), ``cemetery``.

Names: an area needs a name, except the railway land: unnamed ``landuse=railway`` polygons are one
area named :data:`RAILWAY_NAME` ("the railway yard", with aliases "the tracks", ...). Unnamed parks and
squares are left out, so "the park" names the one named park of the window (and is refused as
ambiguous, naming them, when there are several). Parts with the same name are one area (several
polygons). Aliases: the ``name:en/fi/sv``, ``alt_name``, ``loc_name``, ``short_name`` tags, and for a
Finnish park name ``<X>n puisto`` / ``<X>npuisto`` the forms "X" and "X park" (Esplanadinpuisto ->
Esplanadi, Esplanadi park).

Into the twin (:func:`with_areas`): projected to the local frame, clipped to the window, parts under
:data:`MIN_AREA_M2` dropped, holes removed (a hole in a park is a building, unwalkable anyway). An area
sharing a name with a landmark within :data:`ATTACH_RADIUS_M` of it (the Rautatientori square and the
Rautatientori metro station) gives that landmark its outline, kind and aliases instead of becoming a
second place of that name; any other area is a new landmark at its representative point, with the
nearest cell of the largest walkable area as its ``cell_m``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, box

from ..raster import largest_component
from .model import Landmark
from .osm import Feature, Window, _frame_features, map_file, pbf_features, project
from .places import _key, merge_landmarks

#: the OSM tags read as areas (key -> values)
AREA_TAGS = {"leisure": ["park", "garden", "playground"], "place": ["square"], "highway": ["pedestrian"],
             "landuse": ["railway", "cemetery"], "railway": ["station"], "natural": ["water"],
             "amenity": ["grave_yard"]}
MIN_AREA_M2 = 50.0
ATTACH_RADIUS_M = 300.0
RAILWAY_NAME = "the railway yard"
RAILWAY_ALIASES = ["railway yard", "rail yard", "railyard", "the tracks", "railway tracks", "the railway tracks",
                   "train tracks", "the train tracks", "railway area", "the railway area", "railway land"]
_ALIAS_TAGS = ("name:en", "name:fi", "name:sv", "alt_name", "official_name", "loc_name", "short_name")


def area_kind(tags: dict) -> str | None:
    """The kind of an area from its OSM tags (see the module docstring), or None when it is none."""
    name = str(tags.get("name") or "").lower()
    if tags.get("leisure") in ("park", "garden", "playground"):
        return str(tags["leisure"])
    if tags.get("place") == "square":
        return "square"
    if tags.get("landuse") == "railway" or tags.get("railway") == "station":
        return "railway"
    if tags.get("natural") == "water":
        return "water"
    if tags.get("landuse") == "cemetery" or tags.get("amenity") == "grave_yard":
        return "cemetery"
    if tags.get("highway") == "pedestrian":
        if re.search(r"(aukio|tori)$", name):
            return "square"
        if re.search(r"(katu|kuja)$", name):
            return "pedestrian_street"
        return "pedestrian_area"
    return None


def read_area_features(path) -> list[Feature]:
    """The area features (WGS84) of an OSM file: ``.pbf`` via pyrosm, ``.osm``/``.xml`` via osmnx; else none."""
    name = Path(path).name.lower()
    if name.endswith(".pbf"):
        return pbf_features(path, AREA_TAGS, filter_type="keep", keep_nodes=False, keep_ways=True, keep_relations=True)
    if name.endswith((".osm", ".xml")):
        import osmnx as ox  # lazy: pulls geopandas and networkx

        try:
            return _frame_features(ox.features_from_xml(str(path), tags=AREA_TAGS))
        except ox._errors.InsufficientResponseError:
            return []
    return []


def _below_ground(tags: dict) -> bool:
    try:
        return float(str(tags.get("layer", "0")).split(";")[0]) < 0
    except ValueError:
        return False


def _park_aliases(name: str) -> list[str]:
    m = re.fullmatch(r"(.+?)n ?puisto", name, flags=re.IGNORECASE)
    if not m or len(m.group(1)) < 3:
        return []
    stem = m.group(1)
    return [stem, f"{stem} park"]


def areas_in_window(features: list[Feature], window: Window) -> list[dict]:
    """Named areas inside ``window``: ``{name, kind, aliases, polygons}`` (polygons: exterior vertices, local metres)."""
    if not features:
        return []
    geoms = project(features, window.epsg)
    frame = box(0.0, 0.0, window.width_m, window.height_m)
    groups: dict[str, dict] = {}
    for f, g in zip(features, geoms):
        tags = f.tags
        kind = area_kind(tags)
        if kind is None or _below_ground(tags) or tags.get("railway") == "platform":
            continue
        if g.geom_type not in ("Polygon", "MultiPolygon"):
            continue
        local = shapely.affinity.translate(shapely.make_valid(g), -window.x0, -window.y0).intersection(frame)
        parts = [p for p in getattr(local, "geoms", [local]) if isinstance(p, Polygon) and p.area >= MIN_AREA_M2]
        if not parts:
            continue
        name = tags.get("name") if isinstance(tags.get("name"), str) else ""
        if not name and kind != "railway":
            continue
        name = name or RAILWAY_NAME
        key = _key(name)
        grp = groups.setdefault(key, {"name": name, "kind": kind, "aliases": [], "parts": []})
        grp["parts"] += [Polygon(p.exterior) for p in parts]
        extra = [tags[k] for k in _ALIAS_TAGS if isinstance(tags.get(k), str)]
        extra += _park_aliases(name) if kind in ("park", "garden") else []
        extra += RAILWAY_ALIASES if name == RAILWAY_NAME else []
        grp["aliases"] += [a for a in extra if _key(a) != key and a not in grp["aliases"]]
    out = []
    for grp in groups.values():
        u = shapely.union_all(grp["parts"])
        polys = sorted((p for p in getattr(u, "geoms", [u]) if isinstance(p, Polygon)), key=lambda p: -p.area)
        if not polys:
            continue
        rings = [[(round(float(x), 2), round(float(y), 2)) for x, y in list(p.exterior.coords)[:-1]] for p in polys]
        out.append({"name": grp["name"], "kind": grp["kind"], "aliases": grp["aliases"], "polygons": rings})
    return sorted(out, key=lambda a: _key(a["name"]))


def outline(area_m) -> Polygon | MultiPolygon:
    """The shapely outline of a landmark's ``area_m`` (one polygon per ring)."""
    polys = [Polygon(r) for r in area_m if len(r) >= 3]
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def with_areas(landmarks, areas: list[dict], walkable: np.ndarray, cell: float) -> list[Landmark]:
    """``landmarks`` with the ``areas`` of :func:`areas_in_window` added (see the module docstring)."""
    lms = list(landmarks)
    if not areas:
        return lms
    ny, nx = walkable.shape
    main = largest_component(walkable) if walkable.any() else walkable
    from scipy import ndimage  # lazy: scipy.ndimage costs about 0.6 s at import; `import ctmap` stays cheap

    _, (iy_w, ix_w) = ndimage.distance_transform_edt(~main, return_indices=True)
    for a in areas:
        shape = outline(a["polygons"])
        names = {_key(n) for n in [a["name"], *a["aliases"]]}
        host = None
        for k, lm in enumerate(lms):
            if getattr(lm, "area_m", None) is None and names & {_key(n) for n in [lm.name, *lm.aliases]}:
                d = shape.distance(shapely.geometry.Point(*lm.position_m[:2]))
                if d <= ATTACH_RADIUS_M:
                    host = k
                    break
        rings = [list(r) for r in a["polygons"]]
        if host is not None:
            lm = lms[host]
            extra = [n for n in [a["name"], *a["aliases"]] if _key(n) not in {_key(x) for x in [lm.name, *lm.aliases]}]
            lms[host] = Landmark(lm.name, f"{lm.kind};{a['kind']}" if lm.kind else a["kind"], lm.position_m, lm.cell_m,
                                 [*lm.aliases, *extra], area_m=rings)
            continue
        p = shape.representative_point() if shape.geom_type == "Polygon" else max(shape.geoms, key=lambda q: q.area).representative_point()
        j, i = min(ny - 1, max(0, int(p.y // cell))), min(nx - 1, max(0, int(p.x // cell)))
        jj, ii = int(iy_w[j, i]), int(ix_w[j, i])
        lms.append(Landmark(a["name"], a["kind"], (float(p.x), float(p.y)),
                            (float((ii + 0.5) * cell), float((jj + 0.5) * cell)), list(a["aliases"]), area_m=rings))
    return merge_landmarks(lms)


def area_source(src: dict, osm=None):
    """The OSM file a build's areas are read from (its ``--osm`` file or the scenario's extract), or None."""
    if osm is not None:
        return map_file(None, osm)
    return map_file(src.get("scenario")) if src.get("kind") == "scenario" else None


def add_source_areas(landmarks, src: dict, osm, window: Window, walkable: np.ndarray, cell: float) -> list[Landmark]:
    """A build's landmarks with the named areas of its OSM source (unchanged when the source has none).

    Records how many areas were read in ``src["areas"]``. Areas are optional: a source whose areas
    cannot be read (the buildings were) keeps its landmarks, with the reason in ``src["areas_note"]``.
    """
    path = area_source(src, osm)
    if path is None or not window.epsg:
        return list(landmarks)
    try:
        areas = areas_in_window(read_area_features(path), window)
    except Exception as e:  # noqa: BLE001  (pyrosm/osmnx raise bare exceptions; areas are optional)
        src["areas_note"] = f"areas not read ({type(e).__name__}: {str(e)[:120]})"
        return list(landmarks)
    src["areas"] = len(areas)
    return with_areas(landmarks, areas, walkable, cell)


def areas_for_twin(twin) -> list[Landmark]:
    """The landmarks of a built ``twin`` with the areas of its OSM source (for twins built before areas).

    The source and window come from its manifest (``source``, ``crs``); a twin whose source has no
    areas (GeoJSON, a scene, a bbox) keeps its landmarks. The caller saves them (``twin.save``).
    """
    m = twin.manifest or {}
    crs, src = m.get("crs") or {}, dict(m.get("source") or {})
    if not crs.get("epsg") or crs.get("origin_utm_m") is None:
        return list(twin.landmarks)
    w, h = crs.get("window_size_m") or (twin.nx * twin.cell_size, twin.ny * twin.cell_size)
    window = Window(crs["epsg"], *crs["origin_utm_m"], float(w), float(h))
    osm = src.get("file") if src.get("kind") == "osm_file" else None
    return add_source_areas([lm for lm in twin.landmarks], src, osm, window, twin.walkable, twin.cell_size)


def total_area_m2(area_m) -> float:
    """The area (m²) of a landmark's outline."""
    return float(sum(abs(Polygon(r).area) for r in area_m if len(r) >= 3)) if area_m else 0.0


__all__ = ["AREA_TAGS", "area_kind", "read_area_features", "areas_in_window", "with_areas", "outline",
           "area_source", "add_source_areas", "areas_for_twin", "total_area_m2"]
