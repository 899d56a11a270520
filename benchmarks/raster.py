"""Footprints to a height map: ``ctmap.raster.rasterize_heights`` against a named peer on the same polygons.

The peer is the direct rule: shapely's ``contains_xy`` of every polygon at every cell centre of the
grid, the tallest kept (what the twin builder and obstacle events mean by a footprint's cells).
Prints both times, the ratio and whether the two height maps are identical (they must be).

    .venv/bin/python benchmarks/raster.py                      # 486 boxes (central Helsinki's count) on 700 x 600 m
    .venv/bin/python benchmarks/raster.py --polygons 2208 --nx 2200 --ny 2200   # the town's size
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import box

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
from ctmap.raster import cell_centres, rasterize_heights  # noqa: E402


def peer(polygons, heights, nx, ny, cell):
    X, Y = cell_centres(nx, ny, cell)
    H = np.zeros((ny, nx), np.float32)
    for poly, h in zip(polygons, heights):
        inside = shapely.contains_xy(poly, X, Y)
        H[inside] = np.maximum(H[inside], h)
    return H


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--polygons", type=int, default=486)
    ap.add_argument("--nx", type=int, default=700)
    ap.add_argument("--ny", type=int, default=600)
    ap.add_argument("--cell", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if a.polygons < 1 or a.nx < 1 or a.ny < 1 or not a.cell > 0:
        sys.exit("raster.py: --polygons, --nx and --ny must be positive whole numbers and --cell a positive size in metres")
    rng = np.random.default_rng(a.seed)
    W, H = a.nx * a.cell, a.ny * a.cell
    corners = rng.uniform([0, 0], [W, H], (a.polygons, 2))
    sizes = rng.uniform(5, 30, (a.polygons, 2))
    polys = [box(x, y, x + w, y + h) for (x, y), (w, h) in zip(corners, sizes)]
    heights = rng.uniform(5, 40, a.polygons)
    t0 = time.perf_counter()
    ours = rasterize_heights(polys, heights, a.nx, a.ny, a.cell)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = peer(polys, heights, a.nx, a.ny, a.cell)
    t_peer = time.perf_counter() - t0
    print(f"{a.polygons} boxes on {a.nx} x {a.ny} cells of {a.cell} m")
    print(f"rasterize_heights {t_ours:.3f} s, peer (every centre against every polygon) {t_peer:.3f} s, "
          f"ratio {t_peer / t_ours:.1f}x, identical: {np.array_equal(ours, ref)}")


if __name__ == "__main__":
    main()
