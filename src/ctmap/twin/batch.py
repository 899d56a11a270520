"""Batch routing: a table of source-destination pairs routed on a twin, on Dask, into GeoParquet.

:func:`read_pairs` reads ``id, start_x, start_y, end_x, end_y`` (local metres) or, for a
georeferenced twin, ``id, start_lon, start_lat, end_lon, end_lat`` from CSV or Parquet; a file it
cannot read is refused with the line (or row) and column at fault. :func:`route_batch` splits the
pairs into partitions by source cell (a source never straddles two partitions, so each worker grows
one search tree per source: :meth:`ctmap.routing.Grid.route_many`), runs them on a Dask cluster
(:func:`ctmap.cluster.dask_client`), and returns one row per pair in input order. A pair with no
route (outside the map, inside a building, in another walkable area) becomes a row with its
``error_code`` and ``error_message``; it never fails the batch. :func:`write_geoparquet` writes the
rows atomically with the route as WKB ``geometry`` in the twin's local frame, whose CRS is recorded
(GeoParquet 1.0 metadata): the twin's projected CRS with its false origin moved to the twin's
south-west corner, so GIS tools place the routes correctly.

Costs equal :meth:`Twin.route`'s for every pair (both searches are exact); where several routes tie
on cost, the shared tree may return a different one of them. ``mode="network"`` (the default when the
twin stores a street network, as for ``ctmap route``) routes each pair along the streets instead
(:func:`ctmap.twin.planner.plan_routes`: one compiled A* query per pair), with the same columns; a
point beyond ``snap_radius`` of every street is an error row (``no_segment``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

import numpy as np

from ..cluster import dask_client
from ..errors import CTMapError, InvalidInput, InvalidQuery, NoNetwork
from ..fileio import write_atomic
from .model import Twin
from .planner import plan_routes
from .store import read_manifest

LOCAL_COLUMNS = ("start_x", "start_y", "end_x", "end_y")
WGS84_COLUMNS = ("start_lon", "start_lat", "end_lon", "end_lat")
PARTITIONS_PER_WORKER = 4
_WORKER_TWINS: dict = {}  # on each worker: (twin dir, manifest mtime) -> Twin, loaded once


# ------------------------------------------------------------------ input
def read_pairs(path, twin) -> tuple[list[str], np.ndarray]:
    """``(ids, xy)`` with ``xy`` ``[n, 4]`` local metres (start x, y, end x, y) from a CSV or Parquet file."""
    path = Path(path)
    if not path.is_file():
        raise InvalidInput(f"pairs file {path} does not exist; give a CSV or Parquet file with columns "
                           f"id, {', '.join(LOCAL_COLUMNS)}")
    if path.suffix.lower() in (".parquet", ".pq"):
        header, rows = _parquet_rows(path)
    else:
        header, rows = _csv_rows(path)
    if "id" not in header:
        raise InvalidInput(f"{path}: no 'id' column (found {', '.join(header) or 'none'}); columns: id, "
                           f"{', '.join(LOCAL_COLUMNS)} or id, {', '.join(WGS84_COLUMNS)}")
    cols = LOCAL_COLUMNS if all(c in header for c in LOCAL_COLUMNS) else WGS84_COLUMNS
    if not all(c in header for c in cols):
        raise InvalidInput(f"{path}: needs columns {', '.join(LOCAL_COLUMNS)} (metres) or {', '.join(WGS84_COLUMNS)} "
                           f"(degrees); found {', '.join(header)}")
    pos = [header.index(c) for c in cols]
    ids, xy = [], np.empty((len(rows), 4))
    for k, (where, row) in enumerate(rows):
        ids.append(str(row[header.index("id")]))
        for j, (c, p) in enumerate(zip(cols, pos)):
            try:
                v = float(row[p])
            except (TypeError, ValueError, IndexError):
                v = math.nan
            if not math.isfinite(v):
                raise InvalidInput(f"{path} {where}: {c} is {row[p] if p < len(row) else 'missing'!r}, not a number; "
                                   "fix or remove that line")
            xy[k, j] = v
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise InvalidInput(f"{path}: id {dup!r} appears more than once; ids must be unique")
    if cols == WGS84_COLUMNS:
        xy = np.concatenate([twin.wgs84_to_local(xy[:, :2]), twin.wgs84_to_local(xy[:, 2:])], axis=1)
    return ids, xy


def _csv_rows(path: Path):
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InvalidInput(f"{path} is not a readable CSV file ({exc})") from None
    if not lines:
        raise InvalidInput(f"{path} is empty; the first line names the columns")
    header = [h.strip() for h in lines[0]]
    return header, [(f"line {i}", r) for i, r in enumerate(lines[1:], start=2) if any(c.strip() for c in r)]


def _parquet_rows(path: Path):
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises its own error types for a damaged file
        raise InvalidInput(f"{path} is not a readable Parquet file ({exc})") from None
    header = list(table.column_names)
    cols = [table.column(c).to_pylist() for c in header]
    return header, [(f"row {i}", [c[i] for c in cols]) for i in range(table.num_rows)]


# ------------------------------------------------------------------ the work
def partitions(xy: np.ndarray, cell_size: float, n_parts: int) -> list[np.ndarray]:
    """Row indices split into at most ``n_parts`` groups of similar size, every source cell in one group."""
    src = np.floor(xy[:, :2] / cell_size).astype(np.int64)
    keys = src[:, 1] * 1_000_003 + src[:, 0]
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])  # first row of each source group
    target = max(1, math.ceil(len(order) / max(1, n_parts)))
    cuts, last = [], 0
    for s in starts[1:]:
        if s - last >= target:
            cuts.append(s)
            last = s
    return [p for p in np.split(order, cuts) if len(p)]


def route_partition(twin_dir: str, objective: str, options: dict, ids: list, xy: np.ndarray,
                    mode: str = "grid") -> list[dict]:
    """Run on a worker: route one partition's pairs; one row dict per pair (errors as rows)."""
    twin = _worker_twin(twin_dir)
    pairs = [((float(a), float(b)), (float(c), float(d))) for a, b, c, d in xy]
    if mode == "network":
        routes = [_network_route(twin, a, b, objective, options) for a, b in pairs]
        return [row(i, objective, r, twin.version) for i, r in zip(ids, routes)]
    try:
        routes = twin.grid().route_many(pairs, objective=objective, errors="return", **options)
    except CTMapError as exc:  # a bad option: every pair gets it
        routes = [exc] * len(pairs)
    return [row(i, objective, r, twin.version) for i, r in zip(ids, routes)]


def _network_route(twin, a, b, objective: str, options: dict):
    opts = {k: v for k, v in options.items() if k != "snap"}
    try:
        return plan_routes(twin, a, b, objective, mode="network", **opts)[0]
    except CTMapError as exc:
        return exc


def _worker_twin(twin_dir: str):
    key = (twin_dir, (Path(twin_dir) / "twin.json").stat().st_mtime_ns)
    if key not in _WORKER_TWINS:
        _WORKER_TWINS.clear()
        _WORKER_TWINS[key] = Twin.load(twin_dir)
    return _WORKER_TWINS[key]


def row(pair_id, objective: str, r, version) -> dict:
    """The output row of one pair: a routed pair, or an error with its code word."""
    from ..routing import STAT_KEYS  # lazy: routing compiles numba kernels; read_pairs stays cheap

    out = {"id": pair_id, "objective": objective, "twin_version": version}
    if isinstance(r, CTMapError):
        out.update(length_m=None, cost=None, **{k: None for k in STAT_KEYS if k != "length_m"}, geometry=None,
                   error_code=r.code, error_message=r.message)
        return out
    stats = r.stats
    out.update(length_m=float(stats["length_m"]), cost=float(r.cost),
               **{k: (None if stats[k] is None else float(stats[k])) for k in STAT_KEYS if k != "length_m"},
               geometry=np.asarray(r.path_m, np.float64), error_code="", error_message="")
    return out


def route_batch(twin_dir, ids, xy, objective: str = "inverse-signal", *, workers: int | None = None,
                scheduler: str | None = None, options: dict | None = None, progress=None,
                mode: str | None = None) -> list[dict]:
    """Route every pair on a Dask cluster (:func:`ctmap.cluster.dask_client`); rows in input order.
    ``mode``: ``network``, ``grid``, or None/``auto`` (network when the twin stores one)."""
    from ..routing.objectives import OBJECTIVES  # lazy: routing compiles numba kernels; read_pairs stays cheap

    if objective not in OBJECTIVES:
        raise InvalidQuery(f"unknown objective {objective!r}; choose one of {', '.join(OBJECTIVES)}")
    twin_dir = str(Path(twin_dir).resolve())
    manifest = read_manifest(Path(twin_dir))  # the workers load the arrays, not the client
    cell = float(manifest["grid"]["cell_size_m"])
    if mode in (None, "auto"):
        mode = "network" if manifest.get("network") else "grid"
    elif mode not in ("network", "grid"):
        raise InvalidQuery(f"unknown mode '{mode}'; choose network (along the streets) or grid (any walkable cell)")
    elif mode == "network" and not manifest.get("network"):
        raise NoNetwork("this twin stores no street network; use --mode grid (or rebuild it from OSM)")
    out: list = [None] * len(ids)
    t0 = time.perf_counter()
    with dask_client(workers, scheduler, progress) as client:
        from distributed import as_completed

        n_workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
        parts = partitions(xy, cell, n_workers * PARTITIONS_PER_WORKER)
        futures = {client.submit(route_partition, twin_dir, objective, dict(options or {}),
                                 [ids[i] for i in p], xy[p], mode, pure=False): p for p in parts}
        done_pairs = 0
        for k, fut in enumerate(as_completed(futures), start=1):
            p = futures[fut]
            for i, r in zip(p, fut.result()):
                out[i] = r
            done_pairs += len(p)
            if progress:
                el = time.perf_counter() - t0
                eta = el / done_pairs * (len(ids) - done_pairs)
                progress(f"route-batch: {k}/{len(parts)} partitions, {done_pairs}/{len(ids)} pairs, "
                         f"{done_pairs / max(el, 1e-9):.0f} pairs/s, ETA {eta:.0f} s")
    return out


# ------------------------------------------------------------------ output
def local_crs(twin):
    """The twin's local frame as a pyproj CRS (its projected CRS, false origin at the twin's corner),
    or None for a twin that is not georeferenced."""
    from pyproj import CRS

    crs = twin.manifest.get("crs") or {}
    if not crs.get("epsg") or crs.get("origin_utm_m") is None:
        return None
    ox, oy = crs["origin_utm_m"]
    d = CRS(crs["epsg"]).to_json_dict()  # PROJJSON of a projected CRS: shift its false origin
    shifts = {"False easting": -ox, "False northing": -oy}
    for par in d.get("conversion", {}).get("parameters", []):
        if par.get("name") in shifts:
            par["value"] = float(par["value"]) + shifts.pop(par["name"])
    if shifts:
        return None  # a CRS without a false origin to move: leave the frame undefined rather than wrong
    d["name"] = f"{d.get('name', crs['epsg'])} (CTMap local frame: origin at {ox:.3f} E, {oy:.3f} N)"
    d.pop("id", None)
    return CRS.from_json_dict(d)


def write_geoparquet(rows: list[dict], out, twin) -> Path:
    """Write ``rows`` (from :func:`route_batch`) to ``out`` as GeoParquet, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    import shapely

    def wkb(path):  # a one-cell route (start and end in one cell) is a LineString of that point twice
        return None if path is None else shapely.to_wkb(shapely.linestrings(path if len(path) > 1 else np.repeat(path, 2, 0)))

    geoms = [wkb(r["geometry"]) for r in rows]
    cols = {k: [r[k] for r in rows] for k in rows[0] if k != "geometry"} if rows else {}
    table = pa.table({**cols, "geometry": pa.array(geoms, pa.binary())})
    crs = local_crs(twin)
    geo = {"version": "1.0.0", "primary_column": "geometry",
           "columns": {"geometry": {"encoding": "WKB", "geometry_types": ["LineString"],
                                    # null: undefined (not georeferenced); a missing key would mean OGC:CRS84
                                    "crs": None if crs is None else json.loads(crs.to_json())}}}
    meta = {b"geo": json.dumps(geo).encode(),
            b"ctmap": json.dumps({"frame": "local metres, x east, y north, origin at the twin's south-west corner",
                                  "twin": twin.manifest.get("name"), "twin_version": twin.version}).encode()}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return write_atomic(out, buf.getvalue())
