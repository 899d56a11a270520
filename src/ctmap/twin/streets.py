"""The OSM walking network of a twin's area: read, projected to the local frame, stored with the twin.

Source: the same map file the twin's footprints come from.

- ``.osm.pbf`` through :meth:`pyrosm.OSM.get_network` (``network_type="walking"``, ``nodes=True``):
  pyrosm splits every way at each of its OSM nodes, so an edge is one straight segment between two
  OSM nodes and shared nodes are the junctions;
- ``.osm`` XML through :func:`osmnx.features_from_xml` (ways with a ``highway`` tag that pedestrians
  may use, split at their vertices the same way);
- GeoJSON footprints, bounding boxes, Mitsuba and Sionna scenes carry no ways: such a twin has no
  network, and network requests are refused with :class:`ctmap.errors.NoNetwork`.

Kept: segments with both ends inside the window (cell centres exist under them), parallel segments
between the same two nodes once, and only the largest connected part of the network (a route can join
any two of its points; small islands -- a courtyard path, a piece cut by the window -- are counted in
``network.dropped``). The network is stored with the twin as arrays (``street_nodes`` ``[N, 2]``
float64 metres, ``street_edges`` ``[E, 2]`` int32 node indices, ``street_meta`` ``[E, 2]`` int32 indices
into ``network.names`` and ``network.kinds``, ``street_ways`` ``[E]`` int64 OSM way ids) and the
manifest's ``network`` record, so that it follows the twin through every version.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..errors import InvalidInput

#: ``highway=*`` values a pedestrian may walk along (``.osm`` XML sources; pyrosm's filter for PBF).
WALKING_HIGHWAYS = ("footway", "path", "pedestrian", "steps", "living_street", "residential", "service",
                    "unclassified", "tertiary", "tertiary_link", "secondary", "secondary_link", "primary",
                    "primary_link", "track", "cycleway", "crossing", "corridor", "trail", "road")
#: Array names of the stored network (``Twin.extra_arrays``).
ARRAYS = ("street_nodes", "street_edges", "street_meta", "street_ways")


def _kind(tags: dict) -> str:
    """What a way is when it has no name: ``sidewalk``/``crossing`` (``footway=*``), else ``highway``."""
    fw = tags.get("footway")
    if isinstance(fw, str) and fw in ("sidewalk", "crossing"):
        return fw
    hw = tags.get("highway")
    return hw if isinstance(hw, str) and hw else "way"


def _text(v) -> str:
    return v.strip() if isinstance(v, str) else ""


def read_segments_pbf(path):
    """``(u_ids, v_ids, lonlat_u, lonlat_v, names, kinds, way_ids)`` of a PBF's walking segments
    (read once per file and modification time in a process: builds of several windows share it)."""
    p = Path(path)
    return _segments_pbf(str(p.resolve()), p.stat().st_mtime_ns)


@functools.lru_cache(maxsize=4)
def _segments_pbf(path: str, mtime_ns: int):
    import pyrosm  # lazy: only this reader needs it

    try:
        _, edges = pyrosm.OSM(str(path)).get_network(network_type="walking", nodes=True)
    except Exception as e:  # pyrosm raises bare exceptions on corrupt files
        raise InvalidInput(f"cannot read the walking network of '{path}' ({type(e).__name__}: {e})") from None
    if edges is None or len(edges) == 0:
        return None
    coords = np.array([np.asarray(g.coords)[[0, -1]] for g in edges.geometry], dtype=np.float64)
    recs = edges.drop(columns="geometry").to_dict("records")
    return (edges["u"].to_numpy(np.int64), edges["v"].to_numpy(np.int64), coords[:, 0], coords[:, 1],
            [_text(r.get("name")) for r in recs], [_kind(r) for r in recs],
            edges["id"].to_numpy(np.int64))


def read_segments_xml(path):
    """The same tuple as :func:`read_segments_pbf` for an ``.osm`` XML file (via osmnx)."""
    import osmnx as ox  # lazy: pulls geopandas and networkx

    try:
        ways = ox.features_from_xml(str(path), tags={"highway": list(WALKING_HIGHWAYS)})
    except ox._errors.InsufficientResponseError:
        return None
    except Exception as e:
        raise InvalidInput(f"cannot read the ways of '{path}' ({type(e).__name__}: {e})") from None
    us, vs, a, b, names, kinds, wids = [], [], [], [], [], [], []
    ids: dict[tuple, int] = {}  # a vertex is a node: ways that share a coordinate share the junction
    for row in ways.reset_index().to_dict("records"):
        g = row.get("geometry")
        if g is None or g.geom_type != "LineString" or _text(row.get("foot")) == "no":
            continue
        pts = np.asarray(g.coords, dtype=np.float64)
        for p, q in zip(pts[:-1], pts[1:]):
            us.append(ids.setdefault(tuple(p), len(ids)))
            vs.append(ids.setdefault(tuple(q), len(ids)))
            a.append(p)
            b.append(q)
            names.append(_text(row.get("name")))
            kinds.append(_kind(row))
            wids.append(int(row.get("id", row.get("osmid", 0)) or 0))
    if not us:
        return None
    return (np.array(us, np.int64), np.array(vs, np.int64), np.array(a), np.array(b), names, kinds,
            np.array(wids, np.int64))


def _largest_component(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    """Boolean mask of the nodes of the largest connected component."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes))
    _, lab = connected_components(m, directed=False)
    return lab == np.bincount(lab).argmax()


def build_network(segments, window, *, source: str = "") -> tuple[dict, dict] | None:
    """Arrays (:data:`ARRAYS`) and manifest record of the walking network inside ``window``.

    ``segments`` is the tuple of :func:`read_segments_pbf`; ``window`` a :class:`ctmap.twin.osm.Window`
    (UTM origin and size, metres). Returns ``None`` when no segment lies inside the window.
    """
    from pyproj import Transformer

    if segments is None:
        return None
    u, v, a, b, names, kinds, wids = segments
    tr = Transformer.from_crs("EPSG:4326", window.epsg, always_xy=True)
    ax, ay = tr.transform(a[:, 0], a[:, 1])
    bx, by = tr.transform(b[:, 0], b[:, 1])
    pa = np.stack([ax - window.x0, ay - window.y0], 1)
    pb = np.stack([bx - window.x0, by - window.y0], 1)

    def inside(p):
        return (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] < window.width_m) & (p[:, 1] < window.height_m)

    keep = inside(pa) & inside(pb) & (u != v) & (np.hypot(*(pb - pa).T) > 1e-6)
    if not keep.any():
        return None
    u, v, pa, pb, wids = u[keep], v[keep], pa[keep], pb[keep], wids[keep]
    names = [n for n, k in zip(names, keep) if k]
    kinds = [n for n, k in zip(kinds, keep) if k]
    osm_ids, inv = np.unique(np.concatenate([u, v]), return_inverse=True)
    xy = np.zeros((len(osm_ids), 2))
    xy[inv[: len(u)]] = pa
    xy[inv[len(u):]] = pb
    e = np.stack([inv[: len(u)], inv[len(u):]], 1)
    key = np.sort(e, 1)
    _, first = np.unique(key, axis=0, return_index=True)  # one segment per node pair
    first = np.sort(first)
    e, wids = e[first], wids[first]
    names = [names[i] for i in first]
    kinds = [kinds[i] for i in first]
    main = _largest_component(len(xy), e)
    ek = main[e[:, 0]]
    dropped = {"segments": int((~ek).sum()), "nodes": int((~main).sum())}
    renum = -np.ones(len(xy), np.int64)
    renum[main] = np.arange(int(main.sum()))
    e = renum[e[ek]]
    xy = xy[main]
    wids = wids[ek]
    names = [n for n, k in zip(names, ek) if k]
    kinds = [n for n, k in zip(kinds, ek) if k]
    name_list = sorted(set(names))
    kind_list = sorted(set(kinds))
    meta = np.stack([np.searchsorted(name_list, names), np.searchsorted(kind_list, kinds)], 1).astype(np.int32)
    lengths = np.hypot(*(xy[e[:, 1]] - xy[e[:, 0]]).T)
    arrays = {"street_nodes": xy.astype(np.float64), "street_edges": e.astype(np.int32), "street_meta": meta,
              "street_ways": wids.astype(np.int64)}
    record = {"nodes": int(len(xy)), "edges": int(len(e)), "length_m": round(float(lengths.sum()), 1),
              "source": source, "names": name_list, "kinds": kind_list, "dropped": dropped,
              "rule": "OSM walking ways (pyrosm 'walking' filter / highway tags for XML), split at every OSM "
                      "node, both ends inside the window, largest connected part"}
    return arrays, record


def read_network(path, window) -> tuple[dict, dict] | None:
    """The walking network of map file ``path`` inside ``window`` (see :func:`build_network`), or
    ``None`` when the file has no ways there (GeoJSON footprints have none)."""
    p = Path(path)
    name = p.name.lower()
    if name.endswith(".pbf"):
        segs = read_segments_pbf(p)
    elif name.endswith((".osm", ".xml")):
        segs = read_segments_xml(p)
    else:
        return None
    return build_network(segs, window, source=str(p.name))


def streets_geojson(arrays: dict, record: dict) -> dict:
    """The stored network as GeoJSON (local metres): one MultiLineString feature per OSM way, with its
    ``name`` (may be empty), ``kind`` and ``osm_id``."""
    xy, e, meta, ways = (arrays[k] for k in ARRAYS)
    names, kinds = record.get("names", []), record.get("kinds", [])
    by_way: dict[int, list] = {}
    for i in range(len(e)):
        by_way.setdefault(int(ways[i]), []).append(i)
    feats = []
    for wid, idx in by_way.items():
        m = meta[idx[0]]
        lines = [[[round(float(v), 2) for v in xy[e[i, 0]]], [round(float(v), 2) for v in xy[e[i, 1]]]] for i in idx]
        feats.append({"type": "Feature", "geometry": {"type": "MultiLineString", "coordinates": lines},
                      "properties": {"name": names[m[0]] if m[0] < len(names) else "",
                                     "kind": kinds[m[1]] if m[1] < len(kinds) else "way", "osm_id": wid}})
    return {"type": "FeatureCollection", "frame": "local", "features": feats}
