"""Landmark bounds inherited across a live update stay exact (Grid.inherit_bounds)."""

import numpy as np
import pytest
from ctmap.routing import Grid
from ctmap.routing.objectives import inverse_signal_costs

from test_routing import explicit_edges, sp_dist


def random_grid(seed, n=40):
    rng = np.random.default_rng(seed)
    walk = rng.random((n, n)) > 0.22
    rss = -60 - 40 * rng.random((n, n))
    return walk, rss.astype(np.float32)


def scipy_inverse_signal(walk, rss, s, d):
    """Exact reference: scipy Dijkstra on the explicit graph with entering costs (test_routing's edges)."""
    ny, nx = walk.shape
    A = inverse_signal_costs(rss, walk).ravel()
    us, vs, _ = explicit_edges(walk)
    return sp_dist(nx * ny, us, vs, A[vs], s[1] * nx + s[0])[d[1] * nx + d[0]]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inherited_bounds_are_exact_after_signal_and_mask_changes(seed):
    walk, rss = random_grid(seed)
    old = Grid(walk, rss)
    old.prepare(("inverse-signal", "shortest"), n_landmarks=4)
    rng = np.random.default_rng(100 + seed)
    # an update: one region much weaker, another stronger (P_max changes too), some cells blocked
    rss2 = rss.copy()
    rss2[:20, :20] -= 25
    rss2[25:, 25:] += 15
    walk2 = walk & (rng.random(walk.shape) > 0.03)
    new = Grid(walk2, rss2)
    got = new.inherit_bounds(old)
    assert set(got) == {"inverse-signal", "shortest"} and 0 < got["inverse-signal"] <= 1
    cells = np.argwhere(walk2)
    checked = 0
    for _ in range(25):
        (sy, sx), (dy, dx) = cells[rng.integers(len(cells), size=2)]
        ref = scipy_inverse_signal(walk2, rss2, (sx, sy), (dx, dy))
        if not np.isfinite(ref):
            continue
        r = new.route_cells((sx, sy), (dx, dy), "inverse-signal")
        assert r.cost == pytest.approx(ref, rel=1e-9)
        short = new.route_cells((sx, sy), (dx, dy), "shortest").cost
        assert short == pytest.approx(Grid(walk2).route_cells((sx, sy), (dx, dy), "shortest").cost, rel=1e-12)
        checked += 1
    assert checked >= 10


def test_no_inheritance_when_a_cell_became_walkable():
    walk, rss = random_grid(5)
    old = Grid(walk, rss)
    old.prepare(("inverse-signal",), n_landmarks=2)
    walk2 = walk.copy()
    walk2[np.argwhere(~walk)[0][0], np.argwhere(~walk)[0][1]] = True  # an obstacle removed
    assert Grid(walk2, rss).inherit_bounds(old) == {}
