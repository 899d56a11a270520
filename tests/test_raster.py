"""ctmap.raster against brute force on small grids."""

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from ctmap.raster import cell_centres, rasterize_heights


def test_rasterize_heights_equals_every_cell_centre_tested_against_every_polygon():
    rng = np.random.default_rng(1)
    polys = [box(x, y, x + w, y + h) for x, y, w, h in rng.uniform([-5, -5, 1, 1], [40, 30, 12, 9], (25, 4))]
    polys.append(Polygon([(3.2, 2.1), (17.9, 4.4), (9.5, 19.7)]))  # not axis-aligned
    heights = rng.uniform(3, 30, len(polys))
    nx, ny, cell = 41, 29, 1.5
    X, Y = cell_centres(nx, ny, cell)
    expect = np.zeros((ny, nx), np.float32)
    for poly, h in zip(polys, heights):
        inside = shapely.contains_xy(poly, X, Y)
        expect[inside] = np.maximum(expect[inside], h)
    got = rasterize_heights(polys, heights, nx, ny, cell)
    assert got.dtype == np.float32 and expect.any()
    np.testing.assert_array_equal(got, expect)
