"""The Twin: the radio digital twin of an area, as arrays plus a manifest.

A twin directory holds ``twin.json`` (the manifest) and ``arrays/*.npy``. The local frame is metres,
x east, y north, origin at the south-west corner of the radio-map window; arrays are ``[iy, ix]``
with row 0 the southmost row. Cell ``(ix, iy)`` covers ``[ix*c, (ix+1)*c) x [iy*c, (iy+1)*c)``.

Signal layers are derived, never stored twice: per-BS path gain (linear, dimensionless, 0 where no
ray arrived) times each enabled BS's transmit power gives per-BS RSS; the best server's RSS is
``rss_dbm``; cells with no ray from any enabled BS get ``rss_floor_dbm`` (recorded in the manifest).

This module owns the Twin as data (arrays, manifest, base stations, landmarks, derived layers, facts,
geo conversions, routing through :mod:`ctmap.routing`); the files are :mod:`ctmap.twin.store`'s and
live updates :class:`ctmap.twin.live.LiveTwin`'s.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer

from ..errors import InvalidQuery, NoNetwork
from . import streets
from .facts import twin_info
from .places import merge_landmarks
from .stack import LayerStack
from .store import (  # noqa: F401  (FORMAT_VERSION, manifest_json: also importable from here, as before)
    FORMAT_VERSION,
    check_grid,
    corrupt_as_invalid,
    manifest_json,
    read_arrays,
    read_landmarks,
    read_manifest,
    save_twin,
)

DEFAULT_RSS_FLOOR_DBM = -150.0  # value written for cells that no ray reached (never NaN)
BOLTZMANN_DBM_PER_HZ = -174.0  # thermal noise density at 290 K


@dataclass
class BaseStation:
    """One base station (transmitter). Positions are metres in the local frame, z above ground."""

    name: str
    position_m: tuple[float, float, float]
    power_dbm: float = 40.0
    orientation_deg: tuple[float, float, float] | None = None  # (yaw, pitch, roll) in degrees
    look_at_m: tuple[float, float, float] | None = None
    enabled: bool = True
    mount: str = ""  # documentation: "rooftop of ...", "mast at ..."
    trace_radius_m: float | None = None  # traced only within this distance (a window; ctmap.twin.sites); None = whole area

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if self.trace_radius_m is None:
            d.pop("trace_radius_m")  # manifests of whole-area BS stay as before
        d["position_m"] = [float(v) for v in self.position_m]
        if self.orientation_deg is not None:
            d["orientation_deg"] = [float(v) for v in self.orientation_deg]
        if self.look_at_m is not None:
            d["look_at_m"] = [float(v) for v in self.look_at_m]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "BaseStation":
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["position_m"] = tuple(float(v) for v in kw["position_m"])
        for key in ("orientation_deg", "look_at_m"):
            if kw.get(key) is not None:
                kw[key] = tuple(float(v) for v in kw[key])
        return cls(**kw)


@dataclass
class Landmark:
    """A named place: a building, amenity or area (``area_m``), with its nearest walkable cell centre (metres)."""

    name: str
    kind: str
    position_m: tuple[float, float]  # representative point of the feature
    cell_m: tuple[float, float]  # centre of the nearest walkable cell
    aliases: list[str] = field(default_factory=list)
    area_m: list | None = None  # an area's outline: polygons of (x, y) metres (ctmap.twin.areas); None: a point place

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "position_m": [float(v) for v in self.position_m],
            "cell_m": [float(v) for v in self.cell_m],
            "aliases": list(self.aliases),
        } | ({"area_m": [[[float(x), float(y)] for x, y in ring] for ring in self.area_m]} if self.area_m else {})

    @classmethod
    def from_dict(cls, d: dict) -> "Landmark":
        return cls(
            name=d["name"],
            kind=d.get("kind", ""),
            position_m=tuple(d["position_m"]),
            cell_m=tuple(d["cell_m"]),
            aliases=list(d.get("aliases", [])),
            area_m=[[(float(x), float(y)) for x, y in ring] for ring in d["area_m"]] if d.get("area_m") else None,
        )


def dbm_to_mw(dbm):
    return np.power(10.0, np.asarray(dbm, dtype=np.float64) / 10.0)


def mw_to_dbm(mw):
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(mw)


class Twin:
    """A radio digital twin: walkable mask, per-BS path gain, base stations, landmarks, manifest.

    Build one with ``ctmap twin build`` (:func:`ctmap.twin.build.build_twin`) and load it with
    :meth:`Twin.load`. Attributes:

    - ``path_gain``: linear path gain per BS (post-processed; 0 = no ray), a
      :class:`ctmap.twin.stack.LayerStack` that reads like float32 ``[n_bs, ny, nx]`` and holds each
      layer as the window where it is non-zero (a BS traced over its own range)
    - ``walkable``: bool ``[ny, nx]``
    - ``cell_size``: metres; ``frequency_hz``; ``base_stations``: list of :class:`BaseStation`
    - ``landmarks``: list of :class:`Landmark`; ``manifest``: the parsed ``twin.json``
    - derived: ``rss_dbm`` ``[ny, nx]`` (best server), ``rss_bs_dbm`` ``[n_bs, ny, nx]``,
      ``serving_bs`` ``[ny, nx]`` (-1 none), ``sinr_db`` ``[ny, nx]``

    Live updates are :class:`ctmap.twin.live.LiveTwin`'s (new Twin values); the in-place
    ``twin.apply(event)``, ``twin.rollback(version)`` and ``twin.versions()`` of earlier releases are
    added to this class by :mod:`ctmap.twin.updates` (imported with :mod:`ctmap.twin`).
    """

    def __init__(
        self,
        path_gain: np.ndarray,
        walkable: np.ndarray,
        base_stations: list[BaseStation],
        *,
        cell_size: float = 1.0,
        frequency_hz: float = 3.9e9,
        landmarks: list[Landmark] | None = None,
        manifest: dict | None = None,
        extra_arrays: dict[str, np.ndarray] | None = None,
        path: str | Path | None = None,
    ):
        self.path_gain = path_gain if isinstance(path_gain, LayerStack) else LayerStack.from_dense(path_gain)
        self.walkable = np.asarray(walkable, dtype=bool)
        if self.path_gain.ndim != 3 or self.path_gain.shape[1:] != self.walkable.shape:
            raise ValueError(
                f"path_gain {self.path_gain.shape} must be [n_bs, ny, nx] matching walkable {self.walkable.shape}"
            )
        if len(base_stations) != self.path_gain.shape[0]:
            raise ValueError("one base station per path-gain layer is required")
        self.base_stations = list(base_stations)
        self.cell_size = float(cell_size)
        self.frequency_hz = float(frequency_hz)
        self.landmarks = list(landmarks or [])
        self.manifest = copy.deepcopy(manifest) if manifest else {}
        self.manifest.setdefault("format_version", FORMAT_VERSION)
        self.manifest.setdefault("version", 1)
        self.manifest.setdefault("rss_floor_dbm", DEFAULT_RSS_FLOOR_DBM)
        self.manifest.setdefault("noise", {"bandwidth_hz": 100e6, "noise_figure_db": 7.0})
        self.extra_arrays = dict(extra_arrays or {})
        self.path = Path(path) if path else None
        self._cache: dict[str, Any] = {}

    # ----------------------------------------------------------------- geometry
    @property
    def ny(self) -> int:
        return self.walkable.shape[0]

    @property
    def nx(self) -> int:
        return self.walkable.shape[1]

    @property
    def n_bs(self) -> int:
        return len(self.base_stations)

    @property
    def version(self) -> int:
        return int(self.manifest.get("version", 1))

    @property
    def crs(self) -> str | None:
        return self.manifest.get("crs", {}).get("epsg")

    @property
    def rss_floor_dbm(self) -> float:
        return float(self.manifest["rss_floor_dbm"])

    def bs_index(self, name: str, error: type[Exception] | None = None) -> int:
        """Index of the base station called ``name``.

        Unknown names raise ``KeyError(name)``, or, when ``error`` is an exception class (e.g.
        :class:`ctmap.errors.InvalidEvent`), ``error("unknown base station 'X'; this twin has BS1, BS2")``."""
        for i, bs in enumerate(self.base_stations):
            if bs.name == name:
                return i
        if error is None:
            raise KeyError(name)
        names = ", ".join(b.name for b in self.base_stations)
        raise error(f"unknown base station {name!r}; this twin has {names}")

    # ----------------------------------------------------------------- signal layers
    def invalidate(self) -> None:
        """Forget derived layers (after path gain, power, enabled flags or mask changed).

        The routing grid of the forgotten state is remembered once, so that the next :meth:`grid`
        can inherit its prepared bounds and scratch space where they stay exact (:meth:`Grid.inherit`)."""
        if "grid" in self._cache:
            self._prev_grid = self._cache["grid"]
        self._cache.clear()

    def _enabled_power_mw(self) -> np.ndarray:
        return np.array(
            [dbm_to_mw(bs.power_dbm) if bs.enabled else 0.0 for bs in self.base_stations], dtype=np.float64
        )

    @property
    def rss_bs_mw(self) -> np.ndarray:
        """Per-BS received power in mW, dense float32 ``[n_bs, ny, nx]`` (0 for disabled BS or no ray);
        :meth:`bs_layer` gives one BS's without the whole stack."""
        return np.stack([self.bs_layer(k)[0] for k in range(self.n_bs)]) if self.n_bs else \
            np.zeros((0, *self.walkable.shape), np.float32)

    def bs_layer(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """BS ``k``'s received power (mW, float32 ``[ny, nx]``) and RSS (dBm, the floor where it gives no signal)."""
        mw = self.path_gain.layer(k) * np.float32(self._enabled_power_mw()[k])
        return mw, np.where(mw > 0, mw_to_dbm(np.where(mw > 0, mw, 1.0)), self.rss_floor_dbm).astype(np.float32)

    def bs_rss_at(self, iy: int, ix: int) -> list[float]:
        """Each BS's RSS (dBm) at cell ``(iy, ix)``, the floor where it gives no signal."""
        p = self._enabled_power_mw().astype(np.float32)
        mw = [float(self.path_gain.at(k, iy, ix) * p[k]) for k in range(self.n_bs)]
        return [float(mw_to_dbm(v)) if v > 0 else self.rss_floor_dbm for v in mw]

    def _best(self) -> tuple[np.ndarray, np.ndarray]:
        """Best-server power (mW, float32 ``[ny, nx]``) and its BS index (-1 where none), one pass over
        the BS windows (:meth:`_windows_mw`)."""
        if "best_mw" not in self._cache:
            best = np.zeros(self.walkable.shape, np.float32)
            idx = np.full(self.walkable.shape, -1, np.int16)
            for k, (sl, mw) in enumerate(self._windows_mw()):  # a loop over the BS beats argmax over axis 0
                sub = best[sl]
                better = mw > sub
                idx[sl][better] = k
                np.maximum(sub, mw, out=sub)
            self._cache["best_mw"], self._cache["serving_bs"] = best, idx
        return self._cache["best_mw"], self._cache["serving_bs"]

    def _windows_mw(self):
        """Each BS's received power (mW, float32) on its window in turn, ``(slices, array)``: the
        best-server and SINR layers of a twin with many BS need no ``[n_bs, ny, nx]`` array, and each
        BS costs its window only (outside it the power is 0, which changes no maximum and no sum)."""
        p = self._enabled_power_mw().astype(np.float32)
        for k in range(self.n_bs):
            y, x, a = self.path_gain.window(k)
            yield (slice(y, y + a.shape[0]), slice(x, x + a.shape[1])), a * p[k]

    @property
    def rss_bs_dbm(self) -> np.ndarray:
        """Per-BS RSS in dBm, dense ``[n_bs, ny, nx]``, floor where that BS gives no signal (one BS:
        :meth:`bs_layer`; one cell: :meth:`bs_rss_at`)."""
        return np.stack([self.bs_layer(k)[1] for k in range(self.n_bs)]) if self.n_bs else \
            np.zeros((0, *self.walkable.shape), np.float32)

    @property
    def rss_dbm(self) -> np.ndarray:
        """Best-server RSS in dBm ``[ny, nx]``; ``rss_floor_dbm`` where no enabled BS reaches."""
        if "rss_dbm" not in self._cache:
            best, _ = self._best()
            self._cache["rss_dbm"] = np.where(
                best > 0, mw_to_dbm(np.where(best > 0, best, 1.0)), self.rss_floor_dbm
            ).astype(np.float32)
        return self._cache["rss_dbm"]

    @property
    def covered(self) -> np.ndarray:
        """Cells that receive a signal from at least one enabled BS."""
        return self._best()[0] > 0

    @property
    def serving_bs(self) -> np.ndarray:
        """Index of the best-serving BS per cell (int16), -1 where none."""
        return self._best()[1]

    @property
    def noise_dbm(self) -> float:
        n = self.manifest["noise"]
        return BOLTZMANN_DBM_PER_HZ + 10 * np.log10(n["bandwidth_hz"]) + n["noise_figure_db"]

    @property
    def sinr_db(self) -> np.ndarray:
        """SINR of the best server against all other enabled BS plus thermal noise, dB."""
        if "sinr_db" not in self._cache:
            best, _ = self._best()
            interf = np.zeros(self.walkable.shape, np.float32)
            for sl, mw in self._windows_mw():  # the sum over BS in order, as rss_bs_mw.sum(axis=0) adds them
                interf[sl] += mw
            interf -= best           # 10 log10(max(best, 1e-38) / (max(sum - best, 0) + noise)),
            np.maximum(interf, 0, out=interf)  # in place (no temporaries of the map's size)
            interf += np.float32(dbm_to_mw(self.noise_dbm))
            s = np.maximum(best, np.float32(1e-38))
            s /= interf
            with np.errstate(divide="ignore"):
                np.log10(s, out=s)
            s *= 10
            s[~(best > 0)] = -50.0
            self._cache["sinr_db"] = s
        return self._cache["sinr_db"]

    @property
    def walkable_layers(self) -> dict[str, int]:
        """Blocked cells per walkability layer, ``{layer: cells}`` (layers may share cells), from the
        manifest's ``walkable_layers`` (:mod:`ctmap.twin.layers`); a twin built before the layers
        has buildings only, counted from its height map (else from its mask)."""
        rec = self.manifest.get("walkable_layers")
        if rec:
            return {k: int(v["cells"]) for k, v in rec.items()}
        h = self.extra_arrays.get("building_height_m")
        return {"buildings": int((h > 0).sum()) if h is not None else int((~self.walkable).sum())}

    @property
    def walkable_fraction(self) -> float:
        return float(self.walkable.mean())

    @property
    def coverage_fraction(self) -> float:
        """Share of walkable cells with a ray-traced signal from an enabled BS."""
        w = self.walkable
        return float((self.covered & w).sum() / max(1, w.sum()))

    # ----------------------------------------------------------------- routing
    def grid(self):
        """The routing :class:`ctmap.routing.Grid` over this twin (cached until invalidated).

        A twin with a directory routes prepared from its first query on: the grid loads the landmark
        tables and bottleneck tree stored beside it for exactly these costs, or prepares them and
        stores them for the next process (:func:`ctmap.routing.tablefile.load_or_prepare`). A grid
        that follows a live update inherits from the previous version's grid instead."""
        if "grid" not in self._cache:
            from ..routing import Grid, tablefile  # lazy: routing compiles numba kernels (about 1 s at import); `import ctmap` stays cheap

            grid = Grid.from_twin(self)
            prev = self.__dict__.pop("_prev_grid", None)
            if prev is not None:
                grid.inherit(prev)
            elif self.path is not None and Path(self.path).is_dir():
                grid.tables = tablefile.load_or_prepare(grid, self.path)
            self._cache["grid"] = grid
        return self._cache["grid"]

    def cached_grid(self):
        """The routing grid built for this twin so far, else the one it will inherit from; never builds one."""
        return self._cache.get("grid", self.__dict__.get("_prev_grid"))

    def remember_grid(self, grid) -> None:
        """Let the next :meth:`grid` take over what stays exact from ``grid``, the grid of an earlier
        version of this twin (:meth:`ctmap.routing.Grid.inherit`); ``None`` forgets it."""
        self._prev_grid = grid

    @property
    def has_network(self) -> bool:
        """Whether the twin stores a street network (:mod:`ctmap.twin.streets`)."""
        return bool(self.manifest.get("network")) and all(k in self.extra_arrays for k in streets.ARRAYS)

    def network(self):
        """The street :class:`ctmap.routing.network.Network` over :meth:`grid` (cached like it);
        :class:`ctmap.errors.NoNetwork` when the twin has none."""
        if "network" not in self._cache:
            if not self.has_network:
                raise NoNetwork("this twin has no street network (it was built from a scene, GeoJSON footprints "
                                "or before networks were stored); use --mode grid, or rebuild it from an OSM file")
            from ..routing.network import Network  # lazy: routing compiles numba kernels

            closed = [shapely.Polygon(o["polygon_m"]) for o in self.manifest.get("obstacles", [])]
            self._cache["network"] = Network.from_arrays(self.extra_arrays, self.manifest["network"], self.grid(),
                                                         version=self.version, closed=closed)
        return self._cache["network"]

    def route(self, start, end, objective: str = "inverse-signal", **options):
        """Plan a route over any walkable cell (metres, local frame); see :meth:`ctmap.routing.Grid.route`.
        Along the streets, or either way by a request's ``mode``: :func:`ctmap.twin.planner.plan_routes`."""
        r = self.grid().route(start, end, objective=objective, **options)
        r.twin_version = self.version
        return r

    # ----------------------------------------------------------------- facts
    def info(self) -> dict:
        """The facts printed by ``ctmap twin info --json`` and served at ``GET /api/twin``
        (:func:`ctmap.twin.facts.twin_info`)."""
        return twin_info(self)

    def buildings_geojson(self) -> dict:
        """GeoJSON FeatureCollection of building footprints in the local frame (metres).

        Read from ``buildings.geojson`` of the twin directory (written by every build), else the
        footprints held in memory by a fresh build, else an empty collection. Obstacles added by
        live updates are appended as features with ``"kind": "obstacle"``.
        """
        gj = getattr(self, "_buildings_geojson", None)
        if gj is None and self.path is not None and (Path(self.path) / "buildings.geojson").exists():
            gj = json.loads((Path(self.path) / "buildings.geojson").read_text())
            self._buildings_geojson = gj
        gj = copy.deepcopy(gj) if gj else {"type": "FeatureCollection", "features": []}
        for ob in self.manifest.get("obstacles", []):
            ring = [list(map(float, p)) for p in ob["polygon_m"]]
            gj["features"].append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]},
                                   "properties": {"name": ob["name"], "kind": "obstacle", "height_m": ob["height_m"],
                                                  "material": ob.get("material", "")}})
        return gj

    def local_to_wgs84(self, xy_m) -> np.ndarray:
        """Convert local-frame metres ``[..., 2]`` to ``[..., 2]`` (lon, lat) in WGS84."""
        return _transform(self.manifest, xy_m, to_wgs84=True)

    def wgs84_to_local(self, lonlat) -> np.ndarray:
        """Convert (lon, lat) ``[..., 2]`` to local-frame metres."""
        return _transform(self.manifest, lonlat, to_wgs84=False)

    # ----------------------------------------------------------------- storage
    @classmethod
    def load(cls, path) -> "Twin":
        """Load a twin directory; raise :class:`ctmap.errors.InvalidTwin` with a clear message when unusable."""
        path = Path(path)
        m = read_manifest(path)
        with corrupt_as_invalid(path):
            pg, wk, extra = read_arrays(path, m)
            bss = [BaseStation.from_dict(d) for d in m["base_stations"]]
            lms = merge_landmarks([Landmark.from_dict(d) for d in read_landmarks(path)])
            check_grid(path, m, pg, wk, len(bss))
            g = m["grid"]
            return cls(
                pg, wk, bss, cell_size=g["cell_size_m"], frequency_hz=m["frequency_hz"], landmarks=lms,
                manifest=m, extra_arrays=extra, path=path,
            )

    def save(self, path) -> Path:
        """Save to directory ``path`` atomically (:func:`ctmap.twin.store.save_twin`); returns it."""
        return save_twin(self, path)

    def copy(self, *, share_arrays: bool = False) -> "Twin":
        """An independent copy: base stations, landmarks and manifest are always copied; the arrays too,
        unless ``share_arrays`` (a successor version that leaves them unchanged shares them, read-only)."""
        arr = (lambda a: a) if share_arrays else (lambda a: a.copy())
        t = Twin(
            arr(self.path_gain),
            arr(self.walkable),
            [copy.deepcopy(b) for b in self.base_stations],
            cell_size=self.cell_size,
            frequency_hz=self.frequency_hz,
            landmarks=[copy.deepcopy(lm) for lm in self.landmarks],
            manifest=self.manifest,
            extra_arrays={k: arr(v) for k, v in self.extra_arrays.items()},
            path=self.path,
        )
        if getattr(self, "_buildings_geojson", None) is not None:
            t._buildings_geojson = self._buildings_geojson  # read-only; buildings_geojson() returns copies
        return t

    def __repr__(self) -> str:
        return (
            f"Twin({self.manifest.get('name', '')!r}, {self.nx}x{self.ny} cells at {self.cell_size} m, "
            f"{self.n_bs} BS at {self.frequency_hz/1e9:.2f} GHz, version {self.version})"
        )


def _transform(manifest: dict, pts, *, to_wgs84: bool) -> np.ndarray:
    """Local metres <-> WGS84 (lon, lat) through the twin's recorded UTM zone and origin."""
    crs = manifest.get("crs") or {}
    if not crs.get("epsg") or crs.get("origin_utm_m") is None:
        raise InvalidQuery("this twin is not georeferenced (no CRS recorded); use local metres")
    a = np.asarray(pts, dtype=float)
    ox, oy = crs["origin_utm_m"]
    if to_wgs84:
        u, v = Transformer.from_crs(crs["epsg"], "EPSG:4326", always_xy=True).transform(a[..., 0] + ox, a[..., 1] + oy)
        return np.stack([u, v], axis=-1)
    x, y = Transformer.from_crs("EPSG:4326", crs["epsg"], always_xy=True).transform(a[..., 0], a[..., 1])
    return np.stack([x - ox, y - oy], axis=-1)
