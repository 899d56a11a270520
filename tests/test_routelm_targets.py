"""Compact training targets and sub-route augmentation of the route model (ctmap.routelm.targets)."""

from __future__ import annotations

import numpy as np
import pytest

from ctmap.routelm.targets import Compactor, recovery_routes, training_routes
from ctmap.routing import rasterize_polyline, validate_cells
from ctmap.routing.objectives import path_cost


def _pairs(grid, n, seed=0, min_dist=25):
    iy, ix = np.nonzero(grid.main_component)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a, b = rng.integers(0, len(ix), 2)
        if np.hypot(ix[a] - ix[b], iy[a] - iy[b]) >= min_dist:
            out.append(((int(ix[a]), int(iy[a])), (int(ix[b]), int(iy[b]))))
    return out


@pytest.mark.parametrize("objective", ["inverse-signal", "shortest", "balanced"])
@pytest.mark.parametrize("spacing", [4.0, 10.0])
def test_compact_route_is_valid_short_and_within_tolerance(synthetic, objective, spacing):
    grid = synthetic.grid()
    comp = Compactor(grid, objective, tol=0.005, max_segment=spacing)
    fewer = 0
    for s, d in _pairs(grid, 12):
        cells = grid.route_cells(s, d, objective).cells
        wp = comp(cells)
        route = rasterize_polyline(wp)
        assert validate_cells(grid, route) is None
        assert tuple(route[0]) == s and tuple(route[-1]) == d
        seg = np.hypot(*np.diff(wp, axis=0).T)
        assert seg.max() <= spacing + 1e-9
        j0, j1 = path_cost(grid, cells, objective), path_cost(grid, route, objective)
        assert j1 <= 1.005 * j0 + 1e-9
        fewer += len(wp) < len(cells)
    assert fewer >= 10  # compaction actually drops vertices


def test_zero_tolerance_keeps_the_cost(synthetic):
    grid = synthetic.grid()
    comp = Compactor(grid, "inverse-signal", tol=0.0, max_segment=10.0)
    for s, d in _pairs(grid, 8, seed=3):
        cells = grid.route_cells(s, d, "inverse-signal").cells
        route = rasterize_polyline(comp(cells))
        assert path_cost(grid, route, "inverse-signal") <= path_cost(grid, cells, "inverse-signal") * (1 + 1e-12)


def test_non_additive_objective_is_left_lossless(synthetic):
    grid = synthetic.grid()
    s, d = _pairs(grid, 1, seed=5)[0]
    cells = grid.route_cells(s, d, "widest").cells
    assert np.array_equal(Compactor(grid, "widest")(cells), cells)


@pytest.mark.parametrize("objective", ["inverse-signal", "shortest"])
def test_sub_routes_and_reversal_are_optimal_for_their_ends(synthetic, objective):
    """The claim augmentation rests on, checked against fresh exact searches."""
    grid = synthetic.grid()
    rng = np.random.default_rng(1)
    n = 0
    for s, d in _pairs(grid, 6, seed=7, min_dist=40):
        cells = grid.route_cells(s, d, objective).cells
        parts = training_routes(cells, 4, rng, min_cells=10)
        assert np.array_equal(parts[1], cells[::-1])
        for part in parts:
            best = grid.route_cells(tuple(part[0]), tuple(part[-1]), objective).cells
            assert path_cost(grid, part, objective) == pytest.approx(path_cost(grid, best, objective), rel=1e-9)
            n += 1
    assert n >= 30


@pytest.mark.parametrize("objective", ["inverse-signal", "shortest"])
def test_recovery_routes_start_off_the_route_and_are_optimal_prefixes(synthetic, objective):
    """Recovery examples: near the training route, heading for its end or start, optimal for their own ends."""
    grid = synthetic.grid()
    rng = np.random.default_rng(2)
    starts_off, n = 0, 0
    for s, d in _pairs(grid, 5, seed=11, min_dist=40):
        cells = grid.route_cells(s, d, objective).cells
        on_route = {tuple(c) for c in cells.tolist()}
        parts = recovery_routes(grid, cells, 6, rng, objective, max_offset=15.0, horizon=30)
        assert len(parts) == 6
        for k, (part, goal) in enumerate(parts):
            assert goal == (d if k % 2 == 0 else s)
            assert validate_cells(grid, part) is None and len(part) <= 30
            assert np.hypot(*(cells - part[0]).T).min() <= 15.0 + 1
            if len(part) < 30:
                assert tuple(part[-1]) == goal  # a short one is the whole route
            best = grid.route_cells(tuple(part[0]), tuple(part[-1]), objective).cells
            assert path_cost(grid, part, objective) == pytest.approx(path_cost(grid, best, objective), rel=1e-9)
            starts_off += tuple(part[0]) not in on_route
            n += 1
    assert starts_off >= n // 2  # most start off the route: states the plain targets never show
