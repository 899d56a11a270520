"""Network-mode query speed against networkx on the same graph and weights (not a test).

    .venv/bin/python benchmarks/network.py --twin DIR [--pairs 300] [--objectives inverse-signal,shortest]
    (also: benchmarks/routing.py --network DIR)

For each random query (two random points within 5 m of random streets of the twin's network):

- CTMap: :func:`ctmap.routing.netroute.plan` end to end (snap both points onto the nearest edge,
  exact search, the route's parts and its cost; the polyline, statistics and instructions are built
  on first use and are not included, as networkx's node path is all the peer returns);
- peer: networkx ``dijkstra_path`` on an ``nx.Graph`` of the same network whose snap points were
  inserted as nodes splitting their edges, with the same per-edge weights (graph built and points
  inserted outside the timer: the peer is timed on its search alone).

Each side runs the queries in a loop of its own (warm, a stream of queries as a server answers
them). Prints p50/p95 per objective, the ratio of p50s (networkx / CTMap), the share of queries
whose costs agree to a relative 1e-9, and the interleaved figure (one CTMap query timed between two
networkx ones, so that each side evicts the other's caches: the cold-cache cost of one query). Goals (issue #19): p50 <= 1 ms on the default twin, >= 20x networkx,
100 % agreement.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import networkx as nx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ctmap.routing.netroute import plan  # noqa: E402
from ctmap.twin.model import Twin  # noqa: E402


def peer_graph(net, objective: str) -> nx.Graph:
    w = net.edge_values(objective)
    G = nx.Graph()
    for e, (u, v) in enumerate(net.edges):
        G.add_edge(int(u), int(v), w=float(w[e]))
    return G


def with_points(G: nx.Graph, net, objective: str, snaps: dict) -> tuple[nx.Graph, list]:
    """Insert the snap points into G (returns the edges removed, to restore afterwards)."""
    vals = net.piece_values(objective)
    removed, by_edge = [], {}
    for name, sn in snaps.items():
        by_edge.setdefault(sn.edge, []).append((sn.t, name))
    for e, pts in by_edge.items():
        u, v = (int(x) for x in net.edges[e])
        removed.append((u, v, G[u][v]["w"]))
        G.remove_edge(u, v)
        chain = [(0.0, u)] + sorted(pts) + [(1.0, v)]
        for (ta, a), (tb, b) in zip(chain[:-1], chain[1:]):
            G.add_edge(a, b, w=net.partial(vals, e, ta, tb, False))
    return G, removed


def restore(G: nx.Graph, removed: list) -> None:
    for n in ("s", "d"):
        if n in G:
            G.remove_node(n)
    for u, v, w in removed:
        G.add_edge(u, v, w=w)


def query_points(net, k: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        pts = []
        for _ in range(2):
            e = int(rng.integers(len(net.edges)))
            t = rng.uniform()
            p = net.xy[net.edges[e, 0]] + t * (net.xy[net.edges[e, 1]] - net.xy[net.edges[e, 0]])
            pts.append(tuple(p + rng.uniform(-5, 5, 2)))
        out.append(tuple(pts))
    return out


def bench(net, objective: str, pairs) -> dict:
    """Each side answers every query in a loop of its own (a stream of queries, as a server sees
    them), the same pairs in the same order; then the interleaved figure, one CTMap query between two
    networkx ones (cold caches for both: each evicts much of the other's working set)."""
    for a, b in pairs[:3]:  # warm-up: numba kernels, caches, the landmark bounds of the objective
        plan(net, a, b, objective)
    ours, routes = [], []
    for a, b in pairs:
        t0 = time.perf_counter()
        r = plan(net, a, b, objective)
        ours.append(time.perf_counter() - t0)
        routes.append(r)
    G = peer_graph(net, objective)
    theirs, agree, cold = [], 0, []
    for (a, b), r in zip(pairs, routes):
        snaps = {"s": net.snap(a, "s", 25.0), "d": net.snap(b, "d", 25.0)}
        if snaps["s"].edge == snaps["d"].edge:  # a stretch of one edge: no search on either side
            theirs.append(np.nan)
            agree += 1
            continue
        G, removed = with_points(G, net, objective, snaps)
        t0 = time.perf_counter()
        length = nx.dijkstra_path_length(G, "s", "d", weight="w")
        nx.dijkstra_path(G, "s", "d", weight="w")
        theirs.append((time.perf_counter() - t0) / 2)
        t0 = time.perf_counter()
        plan(net, a, b, objective)
        cold.append(time.perf_counter() - t0)
        restore(G, removed)
        agree += abs(r.cost - length) <= 1e-9 * max(1.0, abs(length))
    ours_ms, theirs_ms, cold_ms = (np.array(x) * 1e3 for x in (ours, theirs, cold))
    return {"objective": objective, "n": len(pairs), "ctmap_p50_ms": float(np.median(ours_ms)),
            "ctmap_p95_ms": float(np.percentile(ours_ms, 95)), "networkx_p50_ms": float(np.nanmedian(theirs_ms)),
            "ratio": float(np.nanmedian(theirs_ms) / np.median(ours_ms)), "agree": agree / len(pairs),
            "interleaved_p50_ms": float(np.median(cold_ms)),
            "interleaved_ratio": float(np.nanmedian(theirs_ms) / np.median(cold_ms))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--twin", required=True, help="twin directory with a street network")
    ap.add_argument("--pairs", type=int, default=300)
    ap.add_argument("--objectives", default="inverse-signal,shortest,coverage,balanced")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    twin = Twin.load(a.twin)
    net = twin.network()
    print(f"{twin.manifest.get('name')}: {net}")
    pairs = query_points(net, a.pairs, a.seed)
    print(f"{'objective':<16}{'n':>5}{'CTMap p50':>11}{'p95':>8}{'networkx p50':>14}{'ratio':>8}{'agree':>8}"
          f"{'interleaved p50':>17}{'ratio':>7}")
    for obj in a.objectives.split(","):
        r = bench(net, obj, pairs)
        print(f"{obj:<16}{r['n']:>5}{r['ctmap_p50_ms']:>9.2f}ms{r['ctmap_p95_ms']:>6.2f}ms"
              f"{r['networkx_p50_ms']:>12.2f}ms{r['ratio']:>7.1f}x{r['agree']:>8.1%}"
              f"{r['interleaved_p50_ms']:>15.3f}ms{r['interleaved_ratio']:>6.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
