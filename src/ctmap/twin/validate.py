"""Physics checks of a twin against independent references (no Sionna code involved).

:func:`los_fspl_check` compares, on line-of-sight walkable cells at 20-150 m from each BS, the
twin's path gain with free-space path loss plus the BS antenna gain toward the cell, computed
here from the 3GPP TR 38.901 element formula (Table 7.3-1) and the BS orientation.
"""

from __future__ import annotations

import numpy as np

C = 299_792_458.0


def fspl_db(d_m, frequency_hz):
    """Free-space path gain in dB at 3-D distance ``d_m`` metres: 20 log10(lambda / (4 pi d))."""
    return 20 * np.log10(C / frequency_hz / (4 * np.pi * np.asarray(d_m, dtype=float)))


def gain_38901_dbi(theta, phi):
    """TR 38.901 Table 7.3-1 element gain (dBi): zenith ``theta`` and azimuth ``phi`` in radians in
    the antenna frame (boresight theta = 90 deg, phi = 0): 8 dBi peak, 65 deg HPBW, 30 dB limits."""
    phi = (np.asarray(phi) + np.pi) % (2 * np.pi) - np.pi
    a_v = -np.minimum(12 * ((np.asarray(theta) - np.pi / 2) / np.radians(65)) ** 2, 30)
    a_h = -np.minimum(12 * (phi / np.radians(65)) ** 2, 30)
    return 8.0 - np.minimum(-(a_v + a_h), 30)


def antenna_frame(bs) -> np.ndarray:
    """Rows: boresight x', y', z' (world frame) of a BS from its look-at point or (yaw, pitch, roll)."""
    if bs.look_at_m is not None:
        x = np.asarray(bs.look_at_m, float) - np.asarray(bs.position_m, float)
        x /= np.linalg.norm(x)
        roll = 0.0
    else:
        yaw, pitch, roll = np.radians(bs.orientation_deg or (0.0, 0.0, 0.0))
        x = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    y = np.cross([0.0, 0.0, 1.0], x)
    y = y / np.linalg.norm(y) if np.linalg.norm(y) > 1e-9 else np.array([0.0, 1.0, 0.0])
    z = np.cross(x, y)
    if roll:
        y, z = np.cos(roll) * y + np.sin(roll) * z, -np.sin(roll) * y + np.cos(roll) * z
    return np.stack([x, y, z])


def bs_gain_toward(bs, points) -> np.ndarray:
    """38.901 gain (dBi) of ``bs`` toward world points ``[N, 3]``."""
    d = np.asarray(points, float) - np.asarray(bs.position_m, float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    f = antenna_frame(bs)
    lx, ly, lz = d @ f[0], d @ f[1], d @ f[2]
    return gain_38901_dbi(np.arccos(np.clip(lz, -1, 1)), np.arctan2(ly, lx))


def los_mask(height_m: np.ndarray, cell: float, bs_pos, cells_xy: np.ndarray, rx_h: float = 1.5,
             step_m: float = 0.5) -> np.ndarray:
    """True for cells whose straight 3-D line from the BS to the receiver clears every building.

    The line is sampled every ``step_m``; a sample is blocked where the height map over it is at
    or above the line's height. Samples within 1.5 m (horizontal) of the BS are skipped: the mast
    stands on its own roof edge.
    """
    bx, by, bz = bs_pos
    ny, nx = height_m.shape
    out = np.ones(len(cells_xy), bool)
    for s in range(0, len(cells_xy), 4096):
        p = cells_xy[s:s + 4096]
        dh = np.hypot(p[:, 0] - bx, p[:, 1] - by)
        n = int(np.ceil(dh.max() / step_m)) + 1
        t = np.linspace(0, 1, n)[None, :]
        X = bx + t * (p[:, :1] - bx)
        Y = by + t * (p[:, 1:2] - by)
        Z = bz + t * (rx_h - bz)
        ix = np.clip((X // cell).astype(int), 0, nx - 1)
        iy = np.clip((Y // cell).astype(int), 0, ny - 1)
        near = (t * dh[:, None]) < 1.5
        blocked = (height_m[iy, ix] >= Z) & ~near
        out[s:s + 4096] = ~blocked.any(axis=1)
    return out


def los_fspl_check(twin, d_min: float = 20.0, d_max: float = 150.0, rx_h: float = 1.5) -> dict:
    """Median of (twin path gain dB - (FSPL dB + BS gain dBi)) over LOS walkable cells at ``d_min``
    to ``d_max`` metres (horizontal) from each enabled BS; per BS and overall, with cell counts."""
    h = twin.extra_arrays.get("building_height_m")
    if h is None:
        h = np.where(twin.walkable, 0.0, 1e4)  # no height map: every building blocks
    c = twin.cell_size
    iy, ix = np.nonzero(twin.walkable)
    xy = np.column_stack([(ix + 0.5) * c, (iy + 0.5) * c])
    per, diffs = {}, []
    for i, bs in enumerate(twin.base_stations):
        dh = np.hypot(xy[:, 0] - bs.position_m[0], xy[:, 1] - bs.position_m[1])
        sel = (dh >= d_min) & (dh <= d_max)
        pts = xy[sel]
        los = los_mask(h, c, bs.position_m, pts, rx_h)
        pts, cy, cx = pts[los], iy[sel][los], ix[sel][los]
        pg = twin.path_gain[i, cy, cx].astype(float)
        ok = pg > 0
        p3 = np.column_stack([pts, np.full(len(pts), rx_h)])
        d3 = np.linalg.norm(p3 - np.asarray(bs.position_m), axis=1)
        ref = fspl_db(d3, twin.frequency_hz) + bs_gain_toward(bs, p3)
        d = 10 * np.log10(pg[ok]) - ref[ok]
        per[bs.name] = {"cells": int(ok.sum()), "no_ray": int((~ok).sum()),
                        "median_diff_db": float(np.median(d)) if d.size else None,
                        "p25_db": float(np.percentile(d, 25)) if d.size else None,
                        "p75_db": float(np.percentile(d, 75)) if d.size else None}
        diffs.append(d)
    alld = np.concatenate(diffs) if diffs else np.zeros(0)
    return {"per_bs": per, "median_diff_db": float(np.median(alld)) if alld.size else None,
            "cells": int(alld.size), "range_m": [d_min, d_max]}
