"""A small synthetic twin for fast tests of the layers above the twin.

Rectangular "buildings" on a grid and an analytic signal: free-space path loss from each BS with a
fixed extra loss per metre of building crossed on the straight line (a crude knife-edge stand-in).
It exists so that routing, semantic, API and model tests run in milliseconds; real results always
come from the ray-traced twin (:mod:`ctmap.twin.build`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .model import BaseStation, Landmark, Twin

C = 299_792_458.0


def fspl_gain(d_m, frequency_hz):
    """Free-space path gain (linear) at distance ``d_m`` metres: (lambda / (4 pi d))^2."""
    lam = C / frequency_hz
    return (lam / (4 * np.pi * np.maximum(d_m, 1.0))) ** 2


def synthetic_twin(nx: int = 120, ny: int = 90, n_buildings: int = 10, n_bs: int = 3, seed: int = 0,
                   cell_size: float = 1.0, frequency_hz: float = 3.9e9, loss_db_per_m: float = 1.5) -> Twin:
    rng = np.random.default_rng(seed)
    walk = np.ones((ny, nx), bool)
    lms = []
    for b in range(n_buildings):
        w, h = rng.integers(6, max(7, nx // 5)), rng.integers(6, max(7, ny // 5))
        x0, y0 = rng.integers(2, nx - w - 2), rng.integers(2, ny - h - 2)
        walk[y0:y0 + h, x0:x0 + w] = False
        lms.append((f"Building {chr(65 + b)}", x0, y0, w, h))
    xs = (np.arange(nx) + 0.5) * cell_size
    ys = (np.arange(ny) + 0.5) * cell_size
    X, Y = np.meshgrid(xs, ys)
    bss, layers = [], []
    for i in range(n_bs):
        bx, by = rng.uniform(0.1, 0.9) * nx * cell_size, rng.uniform(0.1, 0.9) * ny * cell_size
        bss.append(BaseStation(f"BS{i + 1}", (float(bx), float(by), 25.0), power_dbm=40.0, mount="synthetic mast"))
        d = np.hypot(X - bx, Y - by)
        # metres of building crossed on the straight line, sampled at 16 points
        blocked = np.zeros_like(d)
        for t in np.linspace(0.03, 0.97, 16):
            px = np.clip(((bx + t * (X - bx)) / cell_size).astype(int), 0, nx - 1)
            py = np.clip(((by + t * (Y - by)) / cell_size).astype(int), 0, ny - 1)
            blocked += ~walk[py, px]
        blocked = blocked / 16 * d
        layers.append(fspl_gain(np.hypot(d, 24.0), frequency_hz) * 10 ** (-loss_db_per_m * np.minimum(blocked, 40) / 10))
    pg = np.stack(layers).astype(np.float32)
    # a few cells with no ray, far in a corner shadow: realistic holes
    landmarks = []
    dist, (iy, ix) = ndimage.distance_transform_edt(~walk, return_indices=True)
    for name, x0, y0, w, h in lms:
        cx, cy = x0 + w // 2, y0 + h // 2
        jx, jy = ix[cy, cx], iy[cy, cx]
        landmarks.append(Landmark(name, "building", ((cx + 0.5) * cell_size, (cy + 0.5) * cell_size),
                                  ((jx + 0.5) * cell_size, (jy + 0.5) * cell_size)))
    manifest = {"name": f"synthetic-{seed}", "source": {"kind": "synthetic", "seed": seed},
                "crs": {}, "raytracing": {"method": "analytic FSPL + building loss (test stand-in)"}}
    return Twin(pg, walk, bss, cell_size=cell_size, frequency_hz=frequency_hz, landmarks=landmarks,
                manifest=manifest)
