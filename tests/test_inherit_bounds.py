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


def scipy_balanced(walk, rss, s, d, lam=1.0, floor_dbm=None):
    """Exact reference for ``balanced``: scipy Dijkstra with move cost L * (1 + lam g(entered cell))."""
    from ctmap.routing.objectives import weakness

    ny, nx = walk.shape
    g = weakness(rss, walk, floor_dbm).ravel()
    us, vs, ls = explicit_edges(walk)
    return sp_dist(nx * ny, us, vs, ls * (1.0 + lam * g[vs]), s[1] * nx + s[0])[d[1] * nx + d[0]]


@pytest.mark.parametrize("seed", [0, 1])
def test_inherited_balanced_and_undone_changes_are_exact(seed):
    """Balanced tables are inherited with a per-cell scale; scales are relative to the tables' own
    costs, so a change that is undone gets full-strength bounds back; results equal scipy's."""
    walk, rss = random_grid(seed)
    base = Grid(walk, rss)
    base.prepare(("inverse-signal", "shortest", "balanced"), n_landmarks=4)
    rss2 = rss.copy()
    rss2[:, :20] += 12  # a BS switched on: stronger cells, so some costs fall (scale < 1)
    mid = Grid(walk, rss2)
    got = mid.inherit(base)
    assert set(got) == {"inverse-signal", "shortest", "balanced"} and 0 < mid.bound_scale("balanced") < 1
    back = Grid(walk, rss.copy())  # and off again: the tables' own field, full strength
    assert set(back.inherit(mid)) == set(got)
    assert {o: back.bound_scale(o) for o in got} == {"inverse-signal": 1.0, "shortest": 1.0, "balanced": 1.0}
    rng = np.random.default_rng(7 + seed)
    cells = np.argwhere(walk)
    checked = 0
    for grid, r in ((mid, rss2), (back, rss)):
        for _ in range(12):
            (sy, sx), (dy, dx) = cells[rng.integers(len(cells), size=2)]
            ref_b = scipy_balanced(walk, r, (sx, sy), (dx, dy))
            if not np.isfinite(ref_b):
                continue
            for lam in (1.0, 0.3, 4.0):
                got_b = grid.route_cells((sx, sy), (dx, dy), "balanced", lam=lam).cost
                assert got_b == pytest.approx(scipy_balanced(walk, r, (sx, sy), (dx, dy), lam), rel=1e-9)
            got_i = grid.route_cells((sx, sy), (dx, dy), "inverse-signal").cost
            assert got_i == pytest.approx(scipy_inverse_signal(walk, r, (sx, sy), (dx, dy)), rel=1e-9)
            checked += 1
    assert checked >= 10


def test_inherit_keeps_mask_layers_and_remembered_shortest_routes():
    """Same mask: the new grid reuses the old one's workspace, labels and shortest routes, and they
    answer exactly what a fresh grid answers."""
    walk, rss = random_grid(3)
    old = Grid(walk, rss)
    old.prepare(("shortest",), n_landmarks=2)
    cells = np.argwhere(walk)
    rng = np.random.default_rng(0)
    pairs = [tuple(map(tuple, cells[rng.integers(len(cells), size=2)][:, ::-1])) for _ in range(10)]
    first = [old.shortest_cells(a, b) for a, b in pairs]
    new = Grid(walk, rss - 5)
    new.inherit(old)
    assert not old._pool and len(new._pool) == 1 and new._short_routes
    fresh = Grid(walk, rss - 5)
    fresh.prepare(("shortest",), n_landmarks=2)
    for (a, b), c in zip(pairs, first):
        got = new.shortest_cells(a, b)
        want = fresh.shortest_cells(a, b)
        assert (got is None) == (want is None) == (c is None)
        if got is not None:
            assert np.array_equal(got, c)
            assert new.path_cost(got, "shortest") == pytest.approx(new.path_cost(want, "shortest"), rel=1e-12)
    assert old.route_cells(pairs[0][0], pairs[0][0], "shortest").cost == 0.0  # old grid still works


@pytest.mark.parametrize("seed", range(6))
def test_widest_search_equals_the_bottleneck_tree(seed):
    """The pruned, early-stopping Prim search of ``widest`` finds the bottleneck tree's answer
    (ties in the signal included)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(8, 36))
    walk = rng.random((n, n)) > 0.3
    rss = (-60 - 40 * rng.random((n, n))).astype(np.float32)
    if seed % 2:
        rss = np.round(rss / 5) * 5
    plain, tree = Grid(walk, rss), Grid(walk, rss)
    tree.prepare(("widest",))
    cells = np.argwhere(walk)
    for _ in range(30):
        (sy, sx), (dy, dx) = cells[rng.integers(len(cells), size=2)]
        try:
            want = tree.route_cells((sx, sy), (dx, dy), "widest")
        except Exception as e:  # NoRoute: both must say so
            with pytest.raises(type(e)):
                plain.route_cells((sx, sy), (dx, dy), "widest")
            continue
        got = plain.route_cells((sx, sy), (dx, dy), "widest")
        assert got.cost == want.cost and np.array_equal(got.cells, want.cells)


@pytest.mark.parametrize("seed", [0, 1])
def test_lazy_scales_equal_the_eager_ones(seed):
    """``inherit`` defers each table's scale to the first route that needs it; the scales, the cost
    layers and the routes equal those of ``inherit_bounds`` (eager) and the old formula
    ``min(new cost / table cost)`` over walkable cells."""
    from ctmap.routing.objectives import balanced_factors, weakness

    walk, rss = random_grid(seed)
    base = Grid(walk, rss)
    base.prepare(("inverse-signal", "shortest", "balanced"), n_landmarks=3)
    rss2 = rss.copy()
    rss2[:, :15] += 9
    rss2[30:, :] -= 7
    walk2 = walk.copy()
    walk2[5:8, 5:30] = False
    lazy, eager = Grid(walk2, rss2), Grid(walk2, rss2)
    assert set(lazy.inherit(base)) == {"inverse-signal", "shortest", "balanced"}
    assert "A" not in lazy._cache and "g" not in lazy._cache  # nothing of size n computed yet
    scales = eager.inherit_bounds(base)
    w = walk2
    A2 = inverse_signal_costs(rss2, w)
    A0 = inverse_signal_costs(rss, walk)
    alpha = float(np.min(A2[w] / A0[w], initial=1.0))
    assert scales["inverse-signal"] == (1.0 if alpha >= 1 else alpha * (1 - 1e-12))
    g2, g0 = weakness(rss2, w, None), weakness(rss, walk, None)
    for lam in (1.0, 0.5, 3.0):
        beta = float(np.min((1 + lam * g2[w]) / (1 + 1.0 * g0[w]), initial=1.0))
        want = 1.0 if beta >= 1 else beta * (1 - 1e-12)
        assert lazy.bound_scale("balanced", lam) == eager.bound_scale("balanced", lam) == want
        assert np.array_equal(lazy._unpad(lazy._B(lam)), balanced_factors(g2, lam))
    assert lazy.bound_scale("inverse-signal") == scales["inverse-signal"]
    assert np.array_equal(lazy.layer_inverse(), A2) and np.array_equal(lazy.layer_weakness(), g2)
    cells = np.argwhere(walk2)
    rng = np.random.default_rng(seed)
    for _ in range(8):
        (sy, sx), (dy, dx) = cells[rng.integers(len(cells), size=2)]
        for obj in ("inverse-signal", "balanced", "shortest"):
            try:
                a = lazy.route_cells((sx, sy), (dx, dy), obj)
            except Exception as e:
                with pytest.raises(type(e)):
                    eager.route_cells((sx, sy), (dx, dy), obj)
                continue
            b = eager.route_cells((sx, sy), (dx, dy), obj)
            assert np.array_equal(a.cells, b.cells) and a.cost == b.cost


def test_searches_in_parallel_threads_equal_serial_searches():
    """Many threads routing on one grid at once (each borrowing a workspace from the grid's pool)
    find exactly the serial answers; at most ``search_threads()`` workspaces are ever made."""
    import threading

    from ctmap.routing.workspace import search_threads

    walk, rss = random_grid(11, n=48)
    cells = np.argwhere(walk)
    rng = np.random.default_rng(4)
    jobs = [(tuple(cells[a][::-1]), tuple(cells[b][::-1]), obj)
            for a, b in rng.integers(len(cells), size=(12, 2))
            for obj in ("widest", "inverse-signal", "coverage", "balanced", "shortest", "paper")]

    def run(grid, job):
        try:
            r = grid.route_cells(*job[:2], job[2])
            return r.cells.tobytes(), r.cost, r.stats["cum_power_ratio"]
        except Exception as e:
            return type(e).__name__

    ser = Grid(walk, rss)
    want = [run(ser, j) for j in jobs]
    par = Grid(walk, rss)
    got = [None] * len(jobs)
    start = threading.Barrier(4)

    def worker(i):
        start.wait()
        for k in range(i, len(jobs), 4):
            got[k] = run(par, jobs[k])

    ts = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got == want
    assert 1 <= len(par._pool) <= search_threads()


@pytest.mark.parametrize("seed", range(8))
def test_bottleneck_flood_equals_brute_force(seed):
    """The priority flood finds the brute-force best bottleneck (largest threshold at which the two
    cells are still joined), with and without a lower bound."""
    from ctmap.routing import kernels as K

    rng = np.random.default_rng(50 + seed)
    n = int(rng.integers(6, 30))
    walk = rng.random((n, n)) > 0.25
    rss = (-60 - 40 * rng.random((n, n))).astype(np.float32)
    if seed % 2:
        rss = np.round(rss / 4) * 4  # many ties
    from scipy import sparse
    from scipy.sparse import csgraph

    g = Grid(walk, rss)
    S = g._S()
    us, vs, _ = explicit_edges(walk)
    flat_s = rss.ravel()
    cells = np.argwhere(walk)
    with g._borrow() as ws:
        for _ in range(40):
            (sy, sx), (dy, dx) = cells[rng.integers(len(cells), size=2)]
            src, dst = g._flat((sx, sy)), g._flat((dx, dy))
            if src == dst:
                continue
            ws.next_gen()
            _, b_flood, _ = K.bottleneck_flood(g._walk, g.W, S, -np.inf, src, dst, ws.stamp, ws.gen, ws.hk, ws.hi,
                                               ws.stack())
            # brute force: the largest threshold t with s, d joined by moves of the grid (corners
            # judged on the mask, as in the search) between cells with S >= t
            best = -np.inf
            for t in sorted(set(rss[walk].tolist()), reverse=True):
                keep = (flat_s[us] >= t) & (flat_s[vs] >= t)
                m = sparse.coo_matrix((np.ones(keep.sum()), (us[keep], vs[keep])), shape=(n * n, n * n))
                _, lab = csgraph.connected_components(m, directed=False)
                if flat_s[sy * n + sx] >= t and flat_s[dy * n + dx] >= t and lab[sy * n + sx] == lab[dy * n + dx]:
                    best = t
                    break
            assert b_flood == best
            if best > -np.inf:  # a valid lower bound prunes weaker cells and keeps the answer
                lo = float(rss[rss <= best].min())
                ws.next_gen()
                assert K.bottleneck_flood(g._walk, g.W, S, lo, src, dst, ws.stamp, ws.gen, ws.hk, ws.hi,
                                          ws.stack())[1] == best
