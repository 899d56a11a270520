"""Base stations: the default four-BS rule, BS files, site planning over a whole area, and the window
each base station is traced over.

:func:`default_base_stations` (the default twin's rule), :func:`read_bs_toml` and
:func:`check_base_stations` were in :mod:`ctmap.twin.build` (still importable from there).

**Site rule** (:func:`plan_sites`; ``ctmap twin build --scenario town`` or ``--site-spacing M``): the
area is covered by a square grid of nominal pitch ``spacing_m`` (``round(W / spacing)`` columns x
``round(H / spacing)`` rows, at least one, grid points at the centres of equal tiles, so the real pitch
is within a few per cent of the nominal one and the grid is centred on the area). At each grid
point the site is the tallest *roof-edge* cell (a building cell next to the street network, the
largest connected walkable area, so the antenna overlooks a street rather than a closed courtyard)
within ``SEARCH_FACTOR x spacing`` of the point, ties to the nearest; the antenna stands
:data:`MAST_ABOVE_ROOF_M` above that roof. Without a roof there, a stand-alone
mast of :data:`FREE_MAST_HEIGHT_M` stands on the walkable cell nearest the point.
A search radius below half the pitch keeps two grid points from choosing the same roof.
Sectors: with ``sectors=1`` each site is one TR 38.901 sector (65 deg beam) pointing at the area's
centre (a site at the centre points north); with ``sectors=3`` each site carries three sectors at
azimuths 0, 120 and 240 deg clockwise from north (named ``S<k>a``, ``S<k>b``, ``S<k>c``). Every
sector is down-tilted so its boresight meets the ground ``TILT_GROUND_DISTANCE_M`` away, as the
default rule does.

**Trace radius** (:func:`trace_radius_m`): a BS is traced only over the square window of half-width
``R`` around it, clipped to the area (:func:`window_cells`); outside it its layer is 0 (no ray), so
the twin's floor applies there. ``R`` is the smaller of

- the free-space reach: the distance where transmit power + the 8 dBi peak gain - free-space path
  loss falls to the RSS floor (beyond it the BS could not be received even without any obstacle);
- ``radius_factor x spacing`` (default 1.5): every point of the area lies within about
  ``(1/sqrt(2) + SEARCH_FACTOR) x spacing`` (1.0 x spacing) of some site, so beyond 1.5 x spacing a
  BS is at least 1.5 times farther than another site (3.5 dB in free space, far more through the
  buildings in between) and is very rarely the best server; its interference there is dropped,
  which makes SINR slightly optimistic far from a site. The build measures the claim instead of
  assuming it: ``trace_windows.edge_best_share`` in the manifest is, per BS, the share of its
  window's border cells (inside the area) where it is the best server; values near 0 say the
  truncation did not cut off a service area.

At 40 dBm and 3.9 GHz the free-space reach to the -150 dBm floor is thousands of kilometres, so in
practice the spacing cap sets ``R``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from ..errors import InvalidInput
from ..raster import cell_centres, largest_component
from .model import BaseStation
from .validate import fspl_db

DEFAULT_POWER_DBM = 40.0  # 10 W per BS: a typical urban small-cell / micro-cell transmit power
SEARCH_RADIUS_M = 80.0  # roof search radius of the default rule
MAST_ABOVE_ROOF_M = 3.0  # antenna height above the roof it stands on
FREE_MAST_HEIGHT_M = 25.0  # stand-alone mast where no roof is near
TILT_GROUND_DISTANCE_M = 120.0  # boresight meets the ground this far away (sets the down-tilt)
SEARCH_FACTOR = 0.3  # roof search radius, times the grid pitch (< 0.5: two points never share a roof)
RADIUS_FACTOR = 1.5  # trace radius cap, times the grid pitch
PEAK_GAIN_DBI = 8.0  # TR 38.901 element peak gain
MIN_SPACING_M, MAX_SPACING_M = 50.0, 5000.0


def rule_text() -> str:
    """The site rule and the trace radius rule of the module doc, as one line each (for the manifest)."""
    paras = [" ".join(p.split()) for p in __doc__.split("\n\n")]
    return " ".join(p for p in paras if p.startswith(("**Site rule**", "**Trace radius**", "- ")))


def look_at(pos, target_xy, ground_distance=TILT_GROUND_DISTANCE_M, rx_h=1.5):
    """Look-at point along the horizontal direction to ``target_xy`` so boresight hits the ground at
    ``ground_distance`` metres (mechanical down-tilt = atan((z - rx_h) / ground_distance))."""
    d = np.array(target_xy, float) - np.array(pos[:2], float)
    n = float(np.hypot(*d))
    d = d / n if n > 1e-6 else np.array([1.0, 0.0])
    p = np.array(pos[:2]) + d * ground_distance
    return (float(p[0]), float(p[1]), rx_h)


def _nearest_walkable(walk: np.ndarray):
    """(iy, ix) index arrays of the nearest walkable cell of every cell."""
    if not walk.any():
        raise InvalidInput("the window has no walkable cell (it lies inside buildings)")
    from scipy import ndimage  # lazy: scipy.ndimage costs about 0.6 s at import; `import ctmap` stays cheap

    _, (iy, ix) = ndimage.distance_transform_edt(~walk, return_indices=True)
    return iy, ix


# --------------------------------------------------------------------------- the default rule (4 BS) and files
def default_base_stations(height_m: np.ndarray, cell: float, n: int = 4, power_dbm: float = DEFAULT_POWER_DBM):
    """Place ``n`` BS on rooftops by a fixed rule (documented in the manifest).

    The window is split into a 2 x ceil(n/2) layout of sub-areas; in each, the anchor is the
    sub-area's centre. Within :data:`SEARCH_RADIUS_M` of the anchor the tallest *roof-edge* cell
    (a building cell next to the street network, the largest connected walkable area, so the
    antenna overlooks a street rather than a closed courtyard) is chosen, ties to
    the nearest; the antenna stands :data:`MAST_ABOVE_ROOF_M` above the roof. Without a roof
    nearby a :data:`FREE_MAST_HEIGHT_M` mast stands at the walkable cell nearest the anchor. Each
    BS points horizontally at the window centre with a down-tilt such that its boresight meets the
    ground :data:`TILT_GROUND_DISTANCE_M` away.
    """
    ny, nx = height_m.shape
    W, H = nx * cell, ny * cell
    from scipy import ndimage  # lazy: as in nearest_walkable_index

    walk = height_m <= 0
    streets = largest_component(walk)  # the street network (courtyards are not)
    edge = (~walk) & ndimage.binary_dilation(streets, structure=np.ones((3, 3), bool))
    X, Y = cell_centres(nx, ny, cell)
    cols = max(1, math.ceil(n / 2))
    rows = 1 if n == 1 else 2
    anchors = [((c + 0.5) * W / cols, (r + 0.5) * H / rows) for r in range(rows) for c in range(cols)][:n]
    centre = (W / 2, H / 2)
    iy_w, ix_w = _nearest_walkable(walk)
    out = []
    for k, (ax, ay) in enumerate(anchors):
        d = np.hypot(X - ax, Y - ay)
        cand = edge & (d <= SEARCH_RADIUS_M)
        if cand.any():
            score = np.where(cand, height_m - 1e-3 * d, -np.inf)
            j, i = np.unravel_index(np.argmax(score), score.shape)
            z = float(height_m[j, i]) + MAST_ABOVE_ROOF_M
            mount = f"rooftop edge, roof {height_m[j, i]:.1f} m, mast {MAST_ABOVE_ROOF_M:g} m"
        else:
            j0, i0 = min(ny - 1, int(ay // cell)), min(nx - 1, int(ax // cell))
            j, i = iy_w[j0, i0], ix_w[j0, i0]
            z = FREE_MAST_HEIGHT_M
            mount = f"free-standing {FREE_MAST_HEIGHT_M:g} m mast"
        pos = (float((i + 0.5) * cell), float((j + 0.5) * cell), z)
        out.append(BaseStation(f"BS{k + 1}", pos, power_dbm=power_dbm, look_at_m=look_at(pos, centre), mount=mount))
    return out


def read_bs_toml(path) -> list[BaseStation]:
    """Base stations from a TOML file: ``[[bs]]`` tables with ``name``, ``position_m = [x, y, z]``
    (local metres; or ``[x, y]`` plus ``height_m``), optional ``power_dbm``, ``look_at_m`` or
    ``orientation_deg = [yaw, pitch, roll]``, ``enabled``, ``mount``, ``trace_radius_m`` (traced over
    the window within that many metres only, :func:`window_cells`; default the whole area)."""
    p = Path(path)
    if not p.is_file():
        raise InvalidInput(f"base-station file '{path}' does not exist")
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InvalidInput(f"base-station file '{path}' is not valid TOML ({e})") from None
    items = data.get("bs") or data.get("base_stations")
    if not isinstance(items, list) or not items:
        raise InvalidInput(f"'{path}' has no [[bs]] tables; see 'ctmap twin build --help'")
    out = []
    for k, d in enumerate(items):
        try:
            pos = [float(v) for v in d["position_m"]]
            if len(pos) == 2:
                pos.append(float(d["height_m"]))
            if len(pos) != 3:
                raise ValueError("position_m needs [x, y, z] or [x, y] with height_m")
            bs = BaseStation(str(d.get("name", f"BS{k + 1}")), tuple(pos), power_dbm=float(d.get("power_dbm", DEFAULT_POWER_DBM)),
                             orientation_deg=tuple(float(v) for v in d["orientation_deg"]) if "orientation_deg" in d else None,
                             look_at_m=tuple(float(v) for v in d["look_at_m"]) if "look_at_m" in d else None,
                             enabled=bool(d.get("enabled", True)), mount=str(d.get("mount", "")),
                             trace_radius_m=float(d["trace_radius_m"]) if "trace_radius_m" in d else None)
            if bs.trace_radius_m is not None and not bs.trace_radius_m > 0:
                raise ValueError(f"trace_radius_m {bs.trace_radius_m:g} must be positive")
        except (KeyError, TypeError, ValueError) as e:
            raise InvalidInput(f"base station #{k + 1} in '{path}' is malformed ({e})") from None
        out.append(bs)
    if len({b.name for b in out}) != len(out):
        raise InvalidInput(f"base-station names in '{path}' are not unique")
    return out


def check_base_stations(bss: list[BaseStation], width_m: float, height_m: float) -> None:
    """Refuse BS outside the window, below ground, or with an absurd power."""
    for b in bss:
        x, y, z = b.position_m
        if not (0 <= x <= width_m and 0 <= y <= height_m):
            raise InvalidInput(f"base station {b.name} at ({x:g}, {y:g}) m is outside the {width_m:g} x {height_m:g} m window")
        if z <= 0:
            raise InvalidInput(f"base station {b.name} height {z:g} m must be above ground")
        if not (-30 <= b.power_dbm <= 80):
            raise InvalidInput(f"base station {b.name} power {b.power_dbm:g} dBm is outside -30..80 dBm")


# --------------------------------------------------------------------------- the site grid
def check_spacing(spacing_m: float, sectors: int = 1) -> None:
    if not (MIN_SPACING_M <= float(spacing_m) <= MAX_SPACING_M) or not math.isfinite(float(spacing_m)):
        raise InvalidInput(f"site spacing {spacing_m:g} m must be between {MIN_SPACING_M:g} and {MAX_SPACING_M:g} m "
                           f"(e.g. --site-spacing 300)")
    if sectors not in (1, 3):
        raise InvalidInput(f"--sectors {sectors} must be 1 or 3 (one sector or three at 120 deg)")


def free_space_reach_m(power_dbm: float, frequency_hz: float, floor_dbm: float) -> float:
    """Distance (m) where power + peak gain + free-space path gain equals the floor."""
    budget = power_dbm + PEAK_GAIN_DBI - floor_dbm  # dB of path loss the link can afford
    at_1m = -float(fspl_db(1.0, frequency_hz))
    return float(10 ** ((budget - at_1m) / 20))


def trace_radius_m(spacing_m: float, power_dbm: float, frequency_hz: float, floor_dbm: float,
                   radius_factor: float = RADIUS_FACTOR) -> float:
    """The trace radius rule of the module doc: min(free-space reach to the floor, factor x spacing)."""
    return min(free_space_reach_m(power_dbm, frequency_hz, floor_dbm), radius_factor * float(spacing_m))


def window_cells(bs: BaseStation, nx: int, ny: int, cell: float) -> tuple[int, int, int, int]:
    """``(iy0, ix0, wy, wx)``: the cells a BS is traced over (its whole area when it has no radius).

    The window is the square ``position +- trace_radius_m`` snapped outward to whole cells and
    clipped to the area; it follows the BS when it moves."""
    r = bs.trace_radius_m
    if r is None:
        return 0, 0, ny, nx
    x, y = float(bs.position_m[0]), float(bs.position_m[1])
    ix0 = max(0, int(math.floor((x - r) / cell)))
    iy0 = max(0, int(math.floor((y - r) / cell)))
    ix1 = min(nx, int(math.ceil((x + r) / cell)))
    iy1 = min(ny, int(math.ceil((y + r) / cell)))
    if ix1 <= ix0 or iy1 <= iy0:
        raise InvalidInput(f"base station {bs.name}'s trace window is empty (radius {r:g} m)")
    return iy0, ix0, iy1 - iy0, ix1 - ix0


def window_record(bss: list[BaseStation], nx: int, ny: int, cell: float) -> dict:
    """The manifest's ``trace_windows``: per BS its window as offset and size (cells and metres)."""
    out = {}
    for b in bss:
        iy0, ix0, wy, wx = window_cells(b, nx, ny, cell)
        out[b.name] = {"offset_cells": [ix0, iy0], "size_cells": [wx, wy],
                       "offset_m": [ix0 * cell, iy0 * cell], "size_m": [wx * cell, wy * cell],
                       "radius_m": b.trace_radius_m}
    return out


def affected_by(bss: list[BaseStation], polygon_m, margin_m: float = 0.0) -> list[int]:
    """Indices of the BS whose layer an obstacle ``polygon_m`` ([[x, y], ...] metres) can change:
    every BS without a trace radius, and each windowed BS whose window (the square of half-width
    ``trace_radius_m`` around it, grown by ``margin_m``, the smoothing reach) meets the obstacle. A
    windowed BS farther away keeps its layer: it is 0 around the obstacle, and the obstacle could reach
    its window only by rays that leave the window and are scattered back, which the trace radius rule
    already neglects."""
    from shapely.geometry import Polygon, box

    poly = Polygon(polygon_m)
    out = []
    for k, b in enumerate(bss):
        r = b.trace_radius_m
        if r is None or poly.intersects(box(b.position_m[0] - r - margin_m, b.position_m[1] - r - margin_m,
                                            b.position_m[0] + r + margin_m, b.position_m[1] + r + margin_m)):
            out.append(k)
    return out


def edge_best_share(serving: np.ndarray, bss: list[BaseStation], cell: float) -> dict:
    """Per windowed BS: the share of its window's border cells (inside the area, not on the area's
    edge) where it is the best server (``serving`` = index per cell, -1 none)."""
    ny, nx = serving.shape
    out = {}
    for k, b in enumerate(bss):
        if b.trace_radius_m is None:
            continue
        iy0, ix0, wy, wx = window_cells(b, nx, ny, cell)
        ring = []
        if iy0 > 0:
            ring.append(serving[iy0, ix0:ix0 + wx])
        if iy0 + wy < ny:
            ring.append(serving[iy0 + wy - 1, ix0:ix0 + wx])
        if ix0 > 0:
            ring.append(serving[iy0:iy0 + wy, ix0])
        if ix0 + wx < nx:
            ring.append(serving[iy0:iy0 + wy, ix0 + wx - 1])
        cells = np.concatenate(ring) if ring else np.zeros(0, int)
        out[b.name] = float((cells == k).mean()) if cells.size else 0.0
    return out


def grid_points(width_m: float, height_m: float, spacing_m: float) -> list[tuple[float, float]]:
    """Grid points of the site rule: tile centres of a ``round(W/s) x round(H/s)`` split of the area."""
    cols = max(1, int(round(width_m / spacing_m)))
    rows = max(1, int(round(height_m / spacing_m)))
    return [((c + 0.5) * width_m / cols, (r + 0.5) * height_m / rows) for r in range(rows) for c in range(cols)]


def plan_sites(height_m: np.ndarray, cell: float, spacing_m: float, *, sectors: int = 1, power_dbm: float = 40.0,
               frequency_hz: float = 3.9e9, floor_dbm: float = -150.0,
               radius_factor: float = RADIUS_FACTOR) -> list[BaseStation]:
    """Base stations by the site rule of the module doc, each with its trace radius."""
    from scipy import ndimage  # lazy: scipy.ndimage costs about 0.6 s at import; `import ctmap` stays cheap

    check_spacing(spacing_m, sectors)
    ny, nx = height_m.shape
    W, H = nx * cell, ny * cell
    walk = height_m <= 0
    streets = largest_component(walk)
    edge = (~walk) & ndimage.binary_dilation(streets, structure=np.ones((3, 3), bool))
    X, Y = cell_centres(nx, ny, cell)
    iy_w, ix_w = _nearest_walkable(walk)
    radius = trace_radius_m(spacing_m, power_dbm, frequency_hz, floor_dbm, radius_factor)
    search = SEARCH_FACTOR * spacing_m
    centre = (W / 2, H / 2)
    out = []
    for k, (ax, ay) in enumerate(grid_points(W, H, spacing_m), start=1):
        # only the box around the grid point is searched (the area may have millions of cells)
        j0, j1 = max(0, int((ay - search) // cell)), min(ny, int((ay + search) // cell) + 1)
        i0, i1 = max(0, int((ax - search) // cell)), min(nx, int((ax + search) // cell) + 1)
        d = np.hypot(X[j0:j1, i0:i1] - ax, Y[j0:j1, i0:i1] - ay)
        cand = edge[j0:j1, i0:i1] & (d <= search)
        if cand.any():
            score = np.where(cand, height_m[j0:j1, i0:i1] - 1e-3 * d, -np.inf)
            j, i = np.unravel_index(np.argmax(score), score.shape)
            j, i = j + j0, i + i0
            z = float(height_m[j, i]) + MAST_ABOVE_ROOF_M
            mount = f"site {k}: rooftop edge, roof {height_m[j, i]:.1f} m, mast {MAST_ABOVE_ROOF_M:g} m"
        else:
            jj, ii = min(ny - 1, int(ay // cell)), min(nx - 1, int(ax // cell))
            j, i = int(iy_w[jj, ii]), int(ix_w[jj, ii])
            z = FREE_MAST_HEIGHT_M
            mount = f"site {k}: free-standing {FREE_MAST_HEIGHT_M:g} m mast"
        pos = (float((i + 0.5) * cell), float((j + 0.5) * cell), z)
        if sectors == 1:
            tgt = centre if math.hypot(pos[0] - centre[0], pos[1] - centre[1]) > 1e-6 else (pos[0], pos[1] + 1.0)
            out.append(BaseStation(f"S{k}", pos, power_dbm=power_dbm, look_at_m=look_at(pos, tgt), mount=mount,
                                   trace_radius_m=radius))
            continue
        for s, az in zip("abc", (0.0, 120.0, 240.0)):  # clockwise from north
            a = math.radians(az)
            tgt = (pos[0] + math.sin(a), pos[1] + math.cos(a))
            out.append(BaseStation(f"S{k}{s}", pos, power_dbm=power_dbm, look_at_m=look_at(pos, tgt),
                                   mount=f"{mount}, sector azimuth {az:g} deg", trace_radius_m=radius))
    return out
