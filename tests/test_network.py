"""Network mode checked against networkx on the same graph and weights, and its answers' contracts."""

import heapq
import json
import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from shapely.geometry import LineString, Polygon, box

from ctmap.errors import InvalidInput, InvalidQuery, NoRoute, NoSegment
from ctmap.routing import Grid
from ctmap.routing.network import Network
from ctmap.routing.netroute import ALT_MAX_OVERLAP, alternatives, plan

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def street_grid(synthetic):
    """A jittered street lattice over the synthetic twin's signal (20 m blocks, some streets missing)."""
    grid = Grid.from_twin(synthetic)
    rng = np.random.default_rng(3)
    xs, ys = np.arange(4, 118, 14.0), np.arange(4, 88, 12.0)
    nodes = np.array([(x + rng.uniform(-3, 3), y + rng.uniform(-3, 3)) for y in ys for x in xs])
    nx_, ny_ = len(xs), len(ys)
    edges = []
    for j in range(ny_):
        for i in range(nx_):
            k = j * nx_ + i
            if i + 1 < nx_ and rng.random() > 0.1:
                edges.append((k, k + 1))
            if j + 1 < ny_ and rng.random() > 0.1:
                edges.append((k, k + nx_))
            if i + 1 < nx_ and j + 1 < ny_ and rng.random() < 0.25:
                edges.append((k, k + nx_ + 1))
    net = Network(nodes, np.array(edges), grid, names=[f"Street {e[0] % 5}" for e in edges])
    return net


def nx_graph(net: Network, objective, snaps, **opts):
    """networkx Graph of ``net`` with each snapped point inserted as a node splitting its edge."""
    bottleneck = objective in ("widest", "paper")
    vals = net.piece_values(objective, **opts)
    ev = net.edge_values(objective, **opts)
    G = nx.Graph()
    for e, (u, v) in enumerate(net.edges):
        G.add_edge(int(u), int(v), w=float(ev[e]), e=e)
    by_edge: dict = {}
    for name, sn in snaps.items():
        by_edge.setdefault(sn.edge, []).append((sn.t, name))
    for e, pts in by_edge.items():
        u, v = (int(x) for x in net.edges[e])
        G.remove_edge(u, v)
        chain = [(0.0, u)] + sorted(pts) + [(1.0, v)]
        for (ta, a), (tb, b) in zip(chain[:-1], chain[1:]):
            G.add_edge(a, b, w=net.partial(vals, e, ta, tb, bottleneck), e=e)
    return G


def random_pairs(net, rng, n):
    lo, hi = net.xy.min(0), net.xy.max(0)
    return [(tuple(rng.uniform(lo, hi)), tuple(rng.uniform(lo, hi))) for _ in range(n)]


@pytest.mark.parametrize("objective", ["shortest", "inverse-signal"])
def test_costs_equal_networkx_dijkstra_500_pairs(street_grid, objective):
    net = street_grid
    rng = np.random.default_rng(0 if objective == "shortest" else 1)
    for a, b in random_pairs(net, rng, 500):
        r = plan(net, a, b, objective, snap_radius=50.0)
        s, d = net.snap(a, "start", 50.0), net.snap(b, "end", 50.0)
        G = nx_graph(net, objective, {"s": s, "d": d})
        ref = nx.dijkstra_path_length(G, "s", "d", weight="w")
        assert r.cost == pytest.approx(ref, rel=1e-9, abs=1e-9)
        if objective == "shortest":  # a length is a length: the statistics say the same
            assert r.stats["length_m"] == pytest.approx(ref, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("objective", ["balanced", "coverage"])
def test_other_additive_objectives_equal_networkx(street_grid, objective):
    net = street_grid
    opts = {"threshold_dbm": -62.0, "lam": 3.0}
    rng = np.random.default_rng(5)
    for a, b in random_pairs(net, rng, 100):
        r = plan(net, a, b, objective, snap_radius=50.0, **opts)
        G = nx_graph(net, objective, {"s": net.snap(a, "s", 50.0), "d": net.snap(b, "d", 50.0)}, **opts)
        assert r.cost == pytest.approx(nx.dijkstra_path_length(G, "s", "d", weight="w"), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("objective", ["shortest", "inverse-signal", "balanced", "coverage"])
def test_astar_answers_exactly_what_plain_dijkstra_answers(street_grid, objective):
    """The compiled query's A* (landmark and straight-line potentials) gives the cost and, on ties of
    the objective, the length of plain lexicographic Dijkstra (potentials off), with and without
    avoid areas and closed streets, and settles fewer nodes."""
    opts = {"threshold_dbm": -62.0, "lam": 3.0}
    rng = np.random.default_rng(11)
    closed = Network(street_grid.xy, street_grid.edges, street_grid.grid, closed=[box(50, 30, 62, 52)])
    settled = {"astar": 0, "dijkstra": 0}
    for net in (street_grid, closed):
        for i, (a, b) in enumerate(random_pairs(net, rng, 150)):
            avoid = [box(20, 20, 40, 35)] if i % 3 == 0 else None
            allowed = net.allowed_edges(avoid)
            got = net.leg_additive(a, b, objective, allowed=allowed, snap_radius=50.0, **opts)
            s, d = net.snap(a, "s", 50.0, allowed), net.snap(b, "d", 50.0, allowed)
            try:
                parts, info = net.search(s, d, objective, allowed=allowed, **opts)
            except NoRoute:
                assert got is None
                continue
            assert got is not None
            length = sum(abs(t1 - t0) * net.length[e] for e, t0, t1 in got[0])
            ref_len = sum(abs(t1 - t0) * net.length[e] for e, t0, t1 in parts)
            assert got[3]["cost"] == pytest.approx(net.parts_value(parts, objective, **opts), rel=1e-9, abs=1e-9)
            assert length == pytest.approx(ref_len, rel=1e-9, abs=1e-6)
            settled["astar"] += got[3]["settled"]
            settled["dijkstra"] += info["settled"]
    assert settled["astar"] < settled["dijkstra"]


def test_astar_potentials_are_consistent(street_grid):
    """Every arc's reduced cost is non-negative: h(u) <= w(u, v) + h(v) for the landmark bound of
    every additive objective and for the straight-line bound of the length."""
    from ctmap.routing.kernels.graph import _potential

    net = street_grid
    rng = np.random.default_rng(2)
    for objective in ("shortest", "inverse-signal", "balanced", "coverage"):
        vals, P, w1, LD, LD2, e1 = net._query_pack(objective, -62.0, 3.0)
        for _ in range(5):
            dest = int(rng.integers(len(net.xy)))
            ldt = LD[dest] + rng.uniform(0, 5)  # a destination point a little past a node
            ldt2 = LD2[dest] + rng.uniform(0, 5) if LD2.shape[1] else np.zeros(0)  # none when length is the cost
            hx, hy = net.xy[dest] + rng.uniform(-2, 2, 2)
            h = np.array([_potential.py_func(v, LD, ldt, LD2, ldt2, e1, net._xs, net._ys, hx, hy, 1.0 - 1e-9)
                          for v in range(len(net.xy))])
            for e, (u, v) in enumerate(net.edges):
                for x, y in ((u, v), (v, u)):
                    assert h[x, 0] <= w1[e] + h[y, 0] + 1e-9 * max(1.0, w1[e])
                    assert h[x, 1] <= net.length[e] + h[y, 1] + 1e-9


def test_widest_equals_the_maximum_spanning_tree_bottleneck(street_grid):
    net = street_grid
    rng = np.random.default_rng(7)
    for a, b in random_pairs(net, rng, 100):
        r = plan(net, a, b, "widest", snap_radius=50.0)
        G = nx_graph(net, "widest", {"s": net.snap(a, "s", 50.0), "d": net.snap(b, "d", 50.0)})
        T = nx.maximum_spanning_tree(G, weight="w")
        path = nx.shortest_path(T, "s", "d")
        best = min(T[u][v]["w"] for u, v in zip(path[:-1], path[1:]))
        assert -r.cost == pytest.approx(best, abs=1e-9)
        # phase 2: the shortest among the routes that keep that bottleneck
        H = nx.Graph([(u, v, {"len": net.length[dd["e"]] * 1.0}) for u, v, dd in G.edges(data=True) if dd["w"] >= best])
        sub = nx_graph(net, "shortest", {"s": net.snap(a, "s", 50.0), "d": net.snap(b, "d", 50.0)})
        Hs = nx.Graph([(u, v, dd) for u, v, dd in sub.edges(data=True) if H.has_edge(u, v)])
        assert r.stats["length_m"] == pytest.approx(nx.dijkstra_path_length(Hs, "s", "d", weight="w"), rel=1e-9)


def test_paper_is_algorithm_1_on_the_nodes(street_grid):
    """A plain heapq Algorithm 1 (best-first by node signal, predecessor at first discovery) gives the same path."""
    net = street_grid
    rss = net.grid.rss_dbm
    c = net.grid.cell_size
    S = rss[(net.xy[:, 1] // c).astype(int), (net.xy[:, 0] // c).astype(int)].astype(float)
    adj = {i: [] for i in range(len(net.xy))}
    for u, v in net.edges:
        adj[int(u)].append(int(v))
        adj[int(v)].append(int(u))
    rng = np.random.default_rng(11)
    for _ in range(50):
        i, j = rng.choice(len(net.xy), 2, replace=False)
        r = plan(net, net.xy[i], net.xy[j], "paper", snap_radius=1.0)
        s, d = net.snap(net.xy[i], "s", 1.0), net.snap(net.xy[j], "d", 1.0)
        src, tgt = set(map(int, net.edges[s.edge])), set(map(int, net.edges[d.edge]))
        pred, seen, heap, order = {}, set(src), [], 0
        for x in sorted(src):
            heapq.heappush(heap, (-S[x], order, x))
            order += 1
        while heap:
            _, _, u = heapq.heappop(heap)
            if u in tgt:
                break
            for w in adj[u]:
                if w not in seen:
                    seen.add(w)
                    pred[w] = u
                    heapq.heappush(heap, (-S[w], order, w))
                    order += 1
        chain = [u]
        while chain[-1] in pred:
            chain.append(pred[chain[-1]])
        if s.edge == d.edge:
            continue
        ours = [int(net.edges[e, 0] if b == 0.0 else net.edges[e, 1]) for e, a, b in r.parts[:-1]]
        assert ours == chain[::-1]


def test_snap_on_edge_interior_and_no_segment(street_grid):
    net = street_grid
    u, v = net.xy[net.edges[0, 0]], net.xy[net.edges[0, 1]]
    mid = (u + v) / 2
    sn = net.snap(mid + np.array([0.0, 0.0]), "start", 5.0)
    assert sn.dist_m == pytest.approx(0.0, abs=1e-9) and 0 < sn.t < 1
    far = (float(net.xy[:, 0].max()) + 500.0, float(net.xy[0, 1]))
    from shapely.geometry import MultiLineString, Point

    dist = Point(far).distance(MultiLineString([net.xy[list(e)] for e in net.edges]))
    with pytest.raises(NoSegment, match=rf"{dist:.1f} m from the nearest street"):
        plan(net, far, tuple(mid), "shortest", snap_radius=25.0)


def test_avoid_never_entered_and_cut_graph_says_so(street_grid):
    net = street_grid
    a, b = (10.0, 45.0), (110.0, 45.0)
    base = plan(net, a, b, "shortest")
    poly = LineString(base.path_m).buffer(2.0).intersection(box(40, 0, 80, 90))
    r = plan(net, a, b, "shortest", avoid=[poly])
    assert not LineString(r.path_m).intersects(poly)
    assert r.stats["length_m"] >= base.stats["length_m"] - 1e-9
    wall = box(55, -10, 65, 100)  # cuts every street between the two halves
    with pytest.raises(NoRoute, match="avoid areas cut every street route"):
        plan(net, a, b, "shortest", avoid=[wall])


def test_via_and_alternatives(street_grid):
    net = street_grid
    a, b, via = (10.0, 10.0), (110.0, 80.0), (100.0, 12.0)
    r = plan(net, a, b, "inverse-signal", via=[via])
    sv = net.snap(via, "via", 25.0)
    assert min(np.hypot(*(r.path_m - sv.xy).T)) < 1e-6  # the route passes the snapped via point
    alts = alternatives(net, a, b, 3, "inverse-signal")
    assert 2 <= len(alts) <= 3
    assert alts[0].cost <= min(x.cost for x in alts[1:]) + 1e-9  # the first is the optimum
    for i, x in enumerate(alts[1:], 1):
        used = x.edges_used()
        for y in alts[:i]:
            shared = sum(m for e, m in used.items() if e in y.edges_used())
            assert shared / x.length_m <= ALT_MAX_OVERLAP + 1e-9
    with pytest.raises(InvalidQuery, match="alternatives are computed for"):
        alternatives(net, a, b, 2, "widest")


def test_instructions_cover_the_route(street_grid):
    net = street_grid
    r = plan(net, (10.0, 10.0), (110.0, 80.0), "shortest")
    steps = r.instructions
    assert steps[0]["turn"] == "depart" and steps[-1]["turn"] == "arrive"
    assert sum(s["distance_m"] for s in steps) == pytest.approx(r.stats["length_m"], rel=1e-12)
    assert all(s["street"] for s in steps[:-1])
    assert {"text", "street", "turn", "distance_m", "mean_rss_dbm", "min_rss_dbm"} <= set(steps[0])
    for s in steps[:-1]:
        assert s["min_rss_dbm"] <= s["mean_rss_dbm"] + 1e-9


def test_turn_words():
    from ctmap.routing.instructions import bearing, turn_of

    assert bearing(0, 1) == 0 and bearing(1, 0) == 90
    assert turn_of(0, 5) == "straight" and turn_of(0, 30) == "slight right" and turn_of(0, 270) == "left"
    assert turn_of(0, 150) == "sharp right" and turn_of(10, 185) == "u-turn"


# ----------------------------------------------------------------------------- the real twin
def test_real_twin_network_lies_on_osm_ways(small_twin):
    """Every stored edge is a segment of an OSM walking way of the source file."""
    import pyrosm
    from pyproj import Transformer

    assert small_twin.has_network
    net = small_twin.network()
    _, edges = pyrosm.OSM(pyrosm.get_data("helsinki_pbf")).get_network("walking", nodes=True)
    crs = small_twin.manifest["crs"]
    tr = Transformer.from_crs("EPSG:4326", crs["epsg"], always_xy=True)
    segs = set()
    for g in edges.geometry:
        (x0, y0), (x1, y1) = np.asarray(g.coords)[[0, -1]]
        a, b = tr.transform([x0, x1], [y0, y1])
        p = (round(a[0] - crs["origin_utm_m"][0], 3), round(b[0] - crs["origin_utm_m"][1], 3))
        q = (round(a[1] - crs["origin_utm_m"][0], 3), round(b[1] - crs["origin_utm_m"][1], 3))
        segs.add((p, q))
        segs.add((q, p))
    for u, v in net.edges:
        key = (tuple(np.round(net.xy[u], 3)), tuple(np.round(net.xy[v], 3)))
        assert key in segs
    info = small_twin.info()["network"]
    assert info["edges"] == len(net.edges) and info["length_m"] == pytest.approx(net.length.sum(), abs=0.1)


def test_cli_route_network_json_gpx_and_errors(small_twin_dir, small_twin, tmp_path):
    import xmlschema
    from typer.testing import CliRunner

    from ctmap.interfaces.cli import app

    net = small_twin.network()
    a, b = net.xy[0], net.xy[int(np.argmax(np.hypot(*(net.xy - net.xy[0]).T)))]
    run = CliRunner().invoke
    gpx = tmp_path / "r.gpx"
    res = run(app, ["route", str(small_twin_dir), "--from", f"{a[0]},{a[1]}", "--to", f"{b[0]},{b[1]}",
                    "--json", "--gpx", str(gpx)])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["mode"] == "network"
    assert {"objective", "path", "cost", "stats", "snap", "twin_version", "instructions"} <= set(doc)
    assert sum(s["distance_m"] for s in doc["instructions"]) == pytest.approx(doc["stats"]["length_m"], rel=1e-9)
    xsd = ROOT / ".schemas" / "gpx-1.1.xsd"
    assert xsd.is_file(), "scripts/setup.sh fetches the GPX 1.1 schema into .schemas/; run it"
    xmlschema.XMLSchema(str(xsd)).validate(str(gpx))
    # grid mode still answers the grid's route
    res = run(app, ["route", str(small_twin_dir), "--from", f"{a[0]},{a[1]}", "--to", f"{b[0]},{b[1]}", "--json",
                    "--mode", "grid", "--snap"])
    assert res.exit_code == 0 and "instructions" not in json.loads(res.stdout)
    # far from every way
    res = run(app, ["route", str(small_twin_dir), "--from", "5000,5000", "--to", f"{b[0]},{b[1]}"])
    assert res.exit_code == 2 and "NoSegment" in res.output and "m from the nearest street" in res.output
    bad = tmp_path / "bad.geojson"
    bad.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {"type": "Point"}}]}')
    res = run(app, ["route", str(small_twin_dir), "--from", f"{a[0]},{a[1]}", "--to", f"{b[0]},{b[1]}",
                    "--avoid", str(bad)])
    assert res.exit_code == 2 and "InvalidInput" in res.output and "avoid feature 0" in res.output
    res = run(app, ["twin", "info", str(small_twin_dir), "--json"])
    assert json.loads(res.stdout)["network"]["edges"] == len(net.edges)


def test_twin_without_network(synthetic):
    from ctmap.errors import NoNetwork

    from ctmap.twin.planner import plan_routes, resolve_mode

    assert not synthetic.has_network and resolve_mode(synthetic, None) == "grid"
    with pytest.raises(NoNetwork, match="no street network"):
        plan_routes(synthetic, (10, 10), (50, 50), mode="network")


def test_read_avoid_frames(small_twin):
    from ctmap.twin.planner import read_avoid

    ring = [[10, 10], [40, 10], [40, 40], [10, 10]]
    got = read_avoid({"type": "Polygon", "coordinates": [ring], "frame": "local"}, small_twin)
    assert got[0]["polygon"][1] == [40.0, 10.0]
    ll = small_twin.local_to_wgs84(np.array(ring, float)).tolist()
    back = read_avoid({"type": "Feature", "properties": {"name": "yard"}, "geometry": {"type": "Polygon", "coordinates": [ll]}},
                      small_twin)
    assert back[0]["name"] == "yard" and np.allclose(back[0]["polygon"], ring, atol=1e-6)
    with pytest.raises(InvalidInput, match="outside longitude/latitude"):
        read_avoid({"type": "Polygon", "coordinates": [[[1000, 1000], [4000, 1000], [4000, 4000], [1000, 1000]]]},
                   small_twin)
    assert math.isfinite(Polygon(got[0]["polygon"]).area)


def test_api_route_network_mode(small_twin_dir, small_twin):
    from fastapi.testclient import TestClient

    import ctmap.interfaces.api as api_mod

    net = small_twin.network()
    a, b = net.xy[0].tolist(), net.xy[int(np.argmax(np.hypot(*(net.xy - net.xy[0]).T)))].tolist()
    with TestClient(api_mod.create_app(small_twin_dir)) as c:
        r = c.post("/api/route", json={"start": a, "end": b, "mode": "network"})
        assert r.status_code == 200, r.text
        props = r.json()["properties"]
        assert props["mode"] == "network"
        assert sum(s["distance_m"] for s in props["instructions"]) == pytest.approx(props["stats"]["length_m"])
        assert props["distance_m"][-1] == pytest.approx(props["stats"]["length_m"], abs=1e-3)  # rounded to mm
        grid = c.post("/api/route", json={"start": a, "end": b, "snap": True}).json()["properties"]
        assert "instructions" not in grid  # the default stays grid mode
        far = c.post("/api/route", json={"start": [5000.0, 5000.0], "end": b, "mode": "network"})
        assert far.status_code == 422 and far.json()["code"] == "NoSegment"
        cmp = c.post("/api/compare", json={"start": a, "end": b, "mode": "network",
                                           "objectives": ["shortest", "widest"]})
        assert cmp.status_code == 200 and all(f["properties"]["mode"] == "network" for f in cmp.json()["features"])


def test_live_obstacle_closes_the_streets_it_meets(street_grid, small_twin):
    net = street_grid
    a, b = (10.0, 45.0), (110.0, 45.0)
    base = plan(net, a, b, "shortest")
    block = LineString(base.path_m).interpolate(0.5, normalized=True).buffer(3.0)
    closed = Network(net.xy, net.edges, net.grid, closed=[block])
    r = plan(closed, a, b, "shortest")
    assert not LineString(r.path_m).intersects(block) and r.stats["length_m"] > base.stats["length_m"]
    # a twin's obstacles reach its network
    t = small_twin.copy()
    n0 = t.network()
    mid = n0.xy[n0.edges[len(n0.edges) // 2]].mean(0)
    t.manifest = {**t.manifest, "obstacles": [{"name": "works", "polygon_m": box(*(mid - 2), *(mid + 2)).exterior.coords[:]}]}
    t.invalidate()
    assert (~t.network()._all).sum() >= 1 and n0._all.all()


def test_grid_alternatives_distinct_by_the_documented_rule(synthetic):
    from ctmap.routing.netroute import ALT_MAX_OVERLAP
    from ctmap.twin.planner import plan_routes

    routes = plan_routes(synthetic, (5.0, 5.0), (115.0, 85.0), "inverse-signal", mode="grid", alternatives=3, snap=True)
    assert 2 <= len(routes) <= 3
    assert routes[0].cost == pytest.approx(synthetic.route((5.0, 5.0), (115.0, 85.0), snap=True).cost)
    for i, r in enumerate(routes[1:], 1):
        cells = {tuple(c) for c in r.cells.tolist()}
        for q in routes[:i]:
            assert len(cells & {tuple(c) for c in q.cells.tolist()}) / len(cells) <= ALT_MAX_OVERLAP
        assert r.cost >= routes[0].cost - 1e-9


def test_ask_along_the_streets(small_twin):
    from ctmap.semantic.ask import ask

    net = small_twin.network()
    a, b = net.xy[0], net.xy[int(np.argmax(np.hypot(*(net.xy - net.xy[0]).T)))]
    q = f"from ({a[0]:.1f}, {a[1]:.1f}) to ({b[0]:.1f}, {b[1]:.1f}) along the streets with the best signal"
    res = ask(small_twin, q)
    d = res.to_dict() if hasattr(res, "to_dict") else res
    assert d["request"]["mode"] == "network"
    assert d["route"]["mode"] == "network" and d["route"]["instructions"]
    assert "along the streets" in d["answer"]
    plain = ask(small_twin, q.replace(" along the streets", ""), snap=True)
    pd = plain.to_dict() if hasattr(plain, "to_dict") else plain
    assert pd["request"]["mode"] is None and "instructions" not in pd["route"]
