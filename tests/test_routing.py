"""Exactness and validity of the routing engine against independent references.

References: ``scipy.sparse.csgraph.dijkstra`` on an explicit graph built here from the movement rule
(edges listed by plain Python loops, not by the engine), brute-force enumeration of simple paths on
tiny grids, and a plain-Python heapq transcription of the paper's Algorithm 1.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from ctmap.errors import InsideBuilding, InvalidQuery, NoRoute, OutOfBounds
from ctmap.routing import (
    OBJECTIVES,
    STAT_KEYS,
    Grid,
    rasterize_polyline,
    route_stats,
    validate_cells,
)

REL = 1e-9


# ----------------------------------------------------------------------------- references
def explicit_edges(walk: np.ndarray):
    """All allowed moves (u, v, length in cells) of the 8-connected no-corner-cutting rule."""
    ny, nx = walk.shape
    us, vs, ls = [], [], []
    for y in range(ny):
        for x in range(nx):
            if not walk[y, x]:
                continue
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    if dx == dy == 0:
                        continue
                    x2, y2 = x + dx, y + dy
                    if not (0 <= x2 < nx and 0 <= y2 < ny) or not walk[y2, x2]:
                        continue
                    if dx and dy and not (walk[y, x2] and walk[y2, x]):
                        continue
                    us.append(y * nx + x)
                    vs.append(y2 * nx + x2)
                    ls.append(math.sqrt(2) if dx and dy else 1.0)
    return np.array(us), np.array(vs), np.array(ls)


def sp_dist(n, us, vs, w, src, mask=None):
    """scipy Dijkstra distances from ``src`` over edges with weights ``w`` (zeros are real edges)."""
    keep = np.ones(len(us), bool) if mask is None else mask
    m = sp.csr_matrix((w[keep].astype(np.float64), (us[keep], vs[keep])), shape=(n, n))
    return dijkstra(m, directed=True, indices=src)


def brute_force_paths(walk, s, d, limit=200000):
    """Every simple path s -> d on a tiny grid (cells as (ix, iy)), by depth-first enumeration."""
    ny, nx = walk.shape
    out, stack = [], [(s, [s], {s})]
    while stack:
        c, path, seen = stack.pop()
        if c == d:
            out.append(path)
            continue
        x, y = c
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                n = (x + dx, y + dy)
                if (dx or dy) and 0 <= n[0] < nx and 0 <= n[1] < ny and walk[n[1], n[0]] and n not in seen:
                    if dx and dy and not (walk[y, x + dx] and walk[y + dy, x]):
                        continue
                    stack.append((n, path + [n], seen | {n}))
        assert len(out) < limit
    return out


def paper_reference(walk, S, s, d):
    """Algorithm 1 of the paper transcribed line by line with heapq (tie: smaller row-major index)."""
    ny, nx = walk.shape
    key = lambda c: c[1] * nx + c[0]  # noqa: E731
    Q = [(-S[s[1], s[0]], key(s), s)]
    V = {s: S[s[1], s[0]]}
    pi = {}
    while Q:
        _, _, u = heapq.heappop(Q)
        if u == d:
            break
        x, y = u
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            v = (x + dx, y + dy)
            if not (0 <= v[0] < nx and 0 <= v[1] < ny) or not walk[v[1], v[0]]:
                continue
            if dx and dy and not (walk[y, x + dx] and walk[y + dy, x]):
                continue
            if v not in V or S[v[1], v[0]] > V[v]:
                V[v] = S[v[1], v[0]]
                heapq.heappush(Q, (-S[v[1], v[0]], key(v), v))
                pi[v] = u
    path = [d]
    while path[-1] != s:
        path.append(pi[path[-1]])
    return path[::-1]


def random_grid(seed, nx=24, ny=18, p_block=0.25, cell=1.0):
    rng = np.random.default_rng(seed)
    walk = rng.random((ny, nx)) > p_block
    rss = rng.uniform(-120, -50, (ny, nx)).astype(np.float32)
    return Grid(walk, rss, cell, floor_dbm=-130.0)


def pairs_in_big_component(grid, k, seed):
    """``k`` random (start, end) cell pairs inside the largest 4-connected component."""
    from scipy import ndimage

    lab, _ = ndimage.label(grid.walkable)
    counts = np.bincount(lab.ravel())
    counts[0] = 0
    ys, xs = np.nonzero(lab == counts.argmax())
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(xs), (k, 2))
    return [((int(xs[a]), int(ys[a])), (int(xs[b]), int(ys[b]))) for a, b in idx]


# ----------------------------------------------------------------------------- exactness vs scipy
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("cell", [1.0, 2.5])
@pytest.mark.parametrize("prepared", [False, True])
def test_costs_equal_scipy_dijkstra(seed, cell, prepared):
    g = random_grid(seed, cell=cell)
    if prepared:  # landmark bounds (quantised potentials), several components on these grids
        g.prepare(n_landmarks=5, seed=seed)
    ny, nx = g.walkable.shape
    n = nx * ny
    us, vs, L = explicit_edges(g.walkable)
    L = L * cell
    S = g.rss_dbm.astype(np.float64).ravel()
    walk = g.walkable.ravel()
    p = 10 ** (S / 10)
    A = 1.0 / (p / p[walk].max() + 1e-3)
    smax, sfloor = S[walk].max(), -130.0
    gw = np.clip((smax - S) / (smax - sfloor), 0, 1)
    for (s, d) in pairs_in_big_component(g, 6, seed):
        if s == d:
            continue
        si, di = s[1] * nx + s[0], d[1] * nx + d[0]
        checks = {
            ("shortest", 1.0): L,
            ("inverse-signal", 1.0): A[vs],
            ("balanced", 0.5): L * (1 + 0.5 * gw[vs]),
            ("balanced", 3.0): L * (1 + 3.0 * gw[vs]),
        }
        for (obj, lam), w in checks.items():
            r = g.route_cells(s, d, obj, lam=lam)
            ref = sp_dist(n, us, vs, w, si)[di]
            assert r.cost == pytest.approx(ref, rel=REL), obj
            assert validate_cells(g, r.cells) is None
            assert tuple(r.cells[0]) == s and tuple(r.cells[-1]) == d
        # coverage: lexicographic (metres below threshold, then length), threshold in the middle
        T = -85.0
        out_w = L * (S[vs] < T)
        r = g.route_cells(s, d, "coverage", threshold_dbm=T)
        best_out = sp_dist(n, us, vs, out_w, si)[di]
        assert r.cost == pytest.approx(best_out, rel=REL, abs=1e-12)
        big = 1e5  # exceeds any length here; the smallest nonzero outage difference is >= 0.05 c
        lex = sp_dist(n, us, vs, out_w * big + L, si)[di]
        assert r.stats["length_m"] == pytest.approx(lex - big * best_out, rel=1e-7)
        assert validate_cells(g, r.cells) is None


@pytest.mark.parametrize("seed", [3, 4, 5, 6])
def test_widest_and_paper_against_references(seed):
    g = random_grid(seed, nx=20, ny=16, p_block=0.2)
    ny, nx = g.walkable.shape
    n = nx * ny
    us, vs, L = explicit_edges(g.walkable)
    S = g.rss_dbm.astype(np.float64)
    Sf = S.ravel()
    for s, d in pairs_in_big_component(g, 5, seed):
        if s == d:
            continue
        si, di = s[1] * nx + s[0], d[1] * nx + d[0]
        # brute force bottleneck: the largest b for which s and d stay connected over cells with S >= b
        best_b = None
        for b in np.sort(np.unique(Sf))[::-1]:
            keep = (Sf[us] >= b) & (Sf[vs] >= b)
            m = sp.csr_matrix((np.ones(keep.sum()), (us[keep], vs[keep])), shape=(n, n))
            _, lab = connected_components(m, directed=False)
            if Sf[si] >= b and Sf[di] >= b and lab[si] == lab[di]:
                best_b = b
                break
        keep = (Sf[us] >= best_b) & (Sf[vs] >= best_b)
        for prepared in (False, True):  # b* from the Prim search, then from the bottleneck tree
            if prepared:
                g.prepare(("widest",))
            w = g.route_cells(s, d, "widest")
            assert w.cost == pytest.approx(-best_b, rel=REL)
            assert w.stats["length_m"] == pytest.approx(sp_dist(n, us, vs, L, si, keep)[di], rel=REL)
            assert validate_cells(g, w.cells) is None
        g._cache.pop("bottleneck_tree")
        pa = g.route_cells(s, d, "paper")
        ref = paper_reference(g.walkable, S, s, d)
        assert [tuple(c) for c in pa.cells] == ref
        assert pa.cost == pytest.approx(-best_b, rel=REL)  # a Prim tree path is a bottleneck path
        for r in (w, pa):
            assert validate_cells(g, r.cells) is None


@pytest.mark.parametrize("seed", range(4))
def test_tiny_grids_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    walk = rng.random((4, 4)) > 0.2
    walk[0, 0] = walk[3, 3] = True
    rss = rng.uniform(-110, -60, (4, 4)).astype(np.float32)
    g = Grid(walk, rss)
    s, d = (0, 0), (3, 3)
    paths = brute_force_paths(walk, s, d)
    if not paths:
        with pytest.raises(NoRoute):
            g.route_cells(s, d, "widest")
        return
    S = rss.astype(np.float64)
    mins = [min(S[y, x] for x, y in p) for p in paths]
    b = max(mins)
    from ctmap.routing import path_length

    best_len = min(path_length(p) for p, m in zip(paths, mins) if m == b)
    w = g.route_cells(s, d, "widest")
    assert w.cost == pytest.approx(-b) and w.stats["length_m"] == pytest.approx(best_len, rel=REL)
    g.prepare(("widest",))
    w = g.route_cells(s, d, "widest")
    assert w.cost == pytest.approx(-b) and w.stats["length_m"] == pytest.approx(best_len, rel=REL)
    assert g.route_cells(s, d, "paper").cost == pytest.approx(-b)
    # every objective's optimum equals the brute-force minimum of its path_cost over all simple paths
    for obj in ("shortest", "inverse-signal", "balanced", "coverage"):
        r = g.route_cells(s, d, obj, threshold_dbm=-90.0, lam=2.0)
        brute = min(g.path_cost(p, obj, threshold_dbm=-90.0, lam=2.0) for p in paths)
        assert r.cost == pytest.approx(brute, rel=REL, abs=1e-12), obj


def test_alt_landmarks_keep_exactness_and_prune(synthetic):
    g = Grid.from_twin(synthetic)
    pairs = pairs_in_big_component(g, 12, 7)
    objs = ("inverse-signal", "shortest")
    before = {o: [g.route_cells(s, d, o) for s, d in pairs] for o in objs}
    g.prepare(objs, n_landmarks=6)
    for o in objs:
        after = [g.route_cells(s, d, o) for s, d in pairs]
        for a, b in zip(before[o], after):
            assert b.cost == pytest.approx(a.cost, rel=REL)
            assert validate_cells(g, b.cells) is None
        assert sum(b.info["settled"] for b in after) <= sum(a.info["settled"] for a in before[o])
    # balanced: landmarks at lambda = 1 (forward and reverse potentials) serve every lambda, scaled
    lams = (0.3, 1.0, 5.0)
    bal_before = {lam: [g.route_cells(s, d, "balanced", lam=lam) for s, d in pairs] for lam in lams}
    g.prepare(("balanced",), n_landmarks=6, lam=1.0)
    for lam in lams:
        for a, (s, d) in zip(bal_before[lam], pairs):
            b = g.route_cells(s, d, "balanced", lam=lam)
            assert b.cost == pytest.approx(a.cost, rel=REL)
            assert b.info["settled"] <= a.info["settled"]
    inv = [g.route_cells(s, d, "inverse-signal") for s, d in pairs]
    assert sum(b.info["settled"] for b in inv) < 0.5 * sum(a.info["settled"] for a in before["inverse-signal"])


@pytest.mark.parametrize("prepared", [False, True])
def test_route_many_shares_trees_and_matches_single_queries(synthetic, prepared):
    g = Grid.from_twin(synthetic)
    if prepared:
        g.prepare(n_landmarks=4)
    pairs = pairs_in_big_component(g, 9, 11)
    src = pairs[0][0]
    cells_pairs = [(src, d) for _, d in pairs] + pairs[1:4]
    metres = [((a[0] + 0.5, a[1] + 0.5), (b[0] + 0.5, b[1] + 0.5)) for a, b in cells_pairs]
    for obj in OBJECTIVES:
        many = g.route_many(metres, objective=obj, threshold_dbm=-37.0)
        for (a, b), r in zip(cells_pairs, many):
            one = g.route_cells(a, b, obj, threshold_dbm=-37.0)
            assert r.cost == pytest.approx(one.cost, rel=REL, abs=1e-12), obj
            if obj == "paper":  # the same Prim tree, so the same path
                assert np.array_equal(r.cells, one.cells)
            if obj == "widest":
                assert r.stats["length_m"] == pytest.approx(one.stats["length_m"], rel=REL)
            assert validate_cells(g, r.cells) is None
            assert tuple(r.cells[0]) == a and tuple(r.cells[-1]) == b
        if not (prepared and obj == "widest"):
            assert any(r.info.get("shared") for r in many)


# ----------------------------------------------------------------------------- detour, pareto
def test_max_detour_and_pareto(synthetic):
    g = Grid.from_twin(synthetic)
    s, d = (2.5, 2.5), (115.5, 85.5)
    short = g.route(s, d, "shortest").stats["length_m"]
    for x in (0.0, 0.05, 0.3):
        r = g.route(s, d, "inverse-signal", max_detour=x)
        assert r.stats["length_m"] <= (1 + x) * short + 1e-9
        assert validate_cells(g, r.cells) is None
    front = g.pareto(s, d)
    lens = [r.stats["length_m"] for r in front]
    sig = [r.info["signal_cost"] for r in front]
    assert lens == sorted(lens) and lens[0] == pytest.approx(short)
    assert all(b < a for a, b in zip(sig, sig[1:]))  # longer routes on the front are better for signal
    assert len({r.cells.tobytes() for r in front}) == len(front)


# ----------------------------------------------------------------------------- validity, rasterisation
def test_validate_cells_reasons():
    walk = np.ones((5, 5), bool)
    walk[2, 2] = False
    walk[0, 3] = False
    g = Grid(walk)
    assert validate_cells(g, [(0, 0), (1, 1), (2, 1)]) is None
    assert validate_cells(g, [(0, 0), (-1, 0)]) == "out_of_bounds"
    assert validate_cells(g, [(1, 2), (2, 2)]) == "through_building"
    assert validate_cells(g, [(0, 0), (2, 0)]) == "jump"
    assert validate_cells(g, [(2, 1), (3, 2)]) == "corner_cut"  # passes the corner of (2, 2)
    assert validate_cells(g, [(0, 0), (1, 0), (0, 0)]) == "loop"
    assert validate_cells(g, [(0, 0), (0, 0)]) == "loop"
    assert validate_cells(g, []) == "jump"


def test_rasterize_polyline():
    cells = rasterize_polyline([(0, 0), (4, 2), (4, 2), (1, 5)])
    assert tuple(cells[0]) == (0, 0) and tuple(cells[-1]) == (1, 5)
    assert (4, 2) in [tuple(c) for c in cells]
    steps = np.abs(np.diff(cells, axis=0)).max(axis=1)
    assert np.all(steps == 1)
    assert len({tuple(c) for c in cells}) == len(cells)
    assert len(rasterize_polyline([(3, 3)])) == 1


# ----------------------------------------------------------------------------- statistics
def test_route_stats_by_hand():
    walk = np.ones((3, 4), bool)
    rss = np.array([[-60, -70, -110, -80], [-90, -95, -105, -65], [-50, -50, -50, -50]], np.float32)
    serving = np.array([[0, 0, 1, 1], [0, -1, 1, 2], [2, 2, 2, 2]], np.int16)
    sinr = np.full((3, 4), 7.0, np.float32)
    g = Grid(walk, rss, 2.0, serving=serving, sinr_db=sinr)
    cells = [(0, 0), (1, 0), (2, 1), (3, 1)]  # S: -60, -70, -105, -65
    st = route_stats(g, cells, threshold_dbm=-100.0, reference_cells=[(0, 0), (1, 0)])
    assert set(st) == set(STAT_KEYS)
    s = np.array([-60, -70, -105, -65.0])
    assert st["length_m"] == pytest.approx(2 + 2 * math.sqrt(2) + 2)
    assert st["cells"] == 4
    assert st["mean_rss_dbm"] == pytest.approx(s.mean()) and st["std_rss_dbm"] == pytest.approx(s.std())
    assert st["min_rss_dbm"] == -105 and st["p10_rss_dbm"] == pytest.approx(np.percentile(s, 10))
    cum = (10 ** (s / 10)).sum()
    assert st["cum_power_mw"] == pytest.approx(cum)
    assert st["cum_power_ratio"] == pytest.approx(cum / (1e-6 + 1e-7))
    assert st["outage_m"] == pytest.approx(2 * math.sqrt(2))  # only the move into (2, 1) is below -100
    assert st["outage_share"] == pytest.approx(2 * math.sqrt(2) / st["length_m"])
    assert st["handovers"] == 2  # servers along the path: 0, 0, 1, 2
    assert st["mean_sinr_db"] == pytest.approx(7.0)


# ----------------------------------------------------------------------------- errors, snapping, JSON
def test_bad_points_name_the_nearest_walkable_cell():
    walk = np.ones((20, 30), bool)
    walk[5:15, 10:20] = False
    g = Grid(walk, np.full((20, 30), -70.0, np.float32))
    with pytest.raises(InsideBuilding) as e:
        g.route((14.2, 10.5), (2.5, 2.5), "shortest")
    assert e.value.details["nearest_cell"] == [9, 10]
    assert e.value.details["distance_m"] == pytest.approx(4.7)
    assert "(9, 10)" in str(e.value) and "m away" in str(e.value)
    with pytest.raises(OutOfBounds) as e:
        g.route((2.5, 2.5), (35.0, 3.5), "shortest")
    assert e.value.details["nearest_cell"] == [29, 3]
    assert e.value.details["distance_m"] == pytest.approx(5.5)
    r = g.route((14.2, 10.5), (35.0, 3.5), "shortest", snap=True)
    assert r.snap["start_m"] == pytest.approx(4.7) and r.snap["end_m"] == pytest.approx(5.5)
    assert tuple(r.cells[0]) == (9, 10) and tuple(r.cells[-1]) == (29, 3)
    with pytest.raises(InsideBuilding, match="beyond the snap radius"):
        g.route((14.2, 10.5), (2.5, 2.5), "shortest", snap=True, snap_radius=3.0)
    with pytest.raises(InvalidQuery):
        g.route((2.5, 2.5), (4.5, 4.5), "fastest")
    with pytest.raises(InvalidQuery):
        g.route((2.5, 2.5), (4.5, 4.5), "balanced", lam=-1)
    with pytest.raises(InvalidQuery):
        Grid(walk).route((2.5, 2.5), (4.5, 4.5), "inverse-signal")  # no signal layer


def test_no_route_between_separate_areas():
    walk = np.ones((10, 10), bool)
    walk[:, 5] = False
    g = Grid(walk, np.full((10, 10), -70.0, np.float32))
    for obj in OBJECTIVES:
        with pytest.raises(NoRoute):
            g.route((1.5, 1.5), (8.5, 8.5), obj)
    # diagonal contact only: a corner cut would be the only way through
    walk = np.zeros((2, 2), bool)
    walk[0, 0] = walk[1, 1] = True
    with pytest.raises(NoRoute):
        Grid(walk).route((0.5, 0.5), (1.5, 1.5), "shortest")


def test_route_dict_and_geojson(synthetic):
    r = synthetic.route((2.5, 2.5), (61.5, 40.5), objective="coverage", threshold_dbm=-37.0)
    d = r.to_dict()
    assert list(d) == ["objective", "path", "cost", "stats", "snap", "twin_version"]
    assert d["path"][0] == [2.5, 2.5] and d["path"][-1] == [61.5, 40.5]
    assert set(d["stats"]) == set(STAT_KEYS) and set(d["snap"]) == {"start_m", "end_m"}
    assert d["twin_version"] == synthetic.version
    import json

    json.dumps(d, allow_nan=False)
    gj = r.to_geojson(synthetic)
    assert gj["type"] == "FeatureCollection" and gj["features"][0]["properties"]["frame"] == "local"
    assert gj["features"][0]["geometry"]["coordinates"][0] == [2.5, 2.5]
    assert r.path_m.shape == (len(r.cells), 2) and r.rss_dbm.shape == (len(r.cells),)


def test_compare_has_every_objective(synthetic):
    routes = Grid.from_twin(synthetic).compare((2.5, 2.5), (100.5, 70.5))
    assert list(routes) == list(OBJECTIVES)
    lens = {k: r.stats["length_m"] for k, r in routes.items()}
    assert all(v >= lens["shortest"] - 1e-9 for v in lens.values())
    assert routes["widest"].cost <= routes["shortest"].cost + 1e-12  # -min S: widest is at least as strong
    assert routes["paper"].cost == pytest.approx(routes["widest"].cost)


def test_bresenham_is_a_king_move_line_within_half_a_cell():
    """The one segment rule (numba ``line_cells`` behind ``geometry.bresenham``): ends included, one
    step along the major axis per cell, and every cell within half a cell of the true line."""
    from ctmap.routing.geometry import bresenham

    rng = np.random.default_rng(3)
    for _ in range(300):
        x0, y0, x1, y1 = (int(v) for v in rng.integers(-20, 21, 4))
        line = bresenham(x0, y0, x1, y1)
        assert tuple(line[0]) == (x0, y0) and tuple(line[-1]) == (x1, y1)
        assert len(line) == max(abs(x1 - x0), abs(y1 - y0)) + 1
        d = np.diff(line, axis=0)
        assert np.abs(d).max(initial=1) == 1
        major = 0 if abs(x1 - x0) >= abs(y1 - y0) else 1
        assert np.all(np.abs(d[:, major]) == 1) or len(line) == 1
        if len(line) > 1:
            t = (line[:, major] - (x0, y0)[major]) / ((x1, y1)[major] - (x0, y0)[major])
            ideal = (x0, y0)[1 - major] + t * ((x1, y1)[1 - major] - (x0, y0)[1 - major])
            assert np.all(np.abs(line[:, 1 - major] - ideal) <= 0.5 + 1e-9)
