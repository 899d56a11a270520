"""The A* search for the route model's most likely route against reading every cell and scipy.

``decode_most_likely`` (``--search astar``) finds the route of least summed ``-log p(move |
waypoint)`` and reads the model at a cell only when the search settles it. The peer computes the
same route the direct way: the model read at every walkable cell of the query's box (batched, 128
cells per call), the explicit graph of legal moves (``RouteConstraints.map_moves``) handed to
``scipy.sparse.csgraph.dijkstra``. Both run on the same box (the walkable cells within ``--margin``
cells of the query's bounding box), so they search the same graph and must find the same cost
(asserted), except where a segment of the search's path crossed an earlier one: the written route
then has that loop cut and its waypoints written again, and is reported apart.

Prints per query and in total: seconds, cells read, and the ratios peer / A*.

Usage::

    .venv/bin/python benchmarks/astar.py --twin out/full/twin --model out/full/models/full \\
        --data out/full/dataset --queries 10 [--margin 30] [--threads 1]

Needs a model trained with Markov attention (the ``default`` preset). Not part of the tests.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def box_walkable(walkable: np.ndarray, start, end, margin: int) -> np.ndarray:
    """``walkable`` with every cell farther than ``margin`` from the ends' bounding box blocked."""
    walk = np.zeros_like(walkable)
    (x0, y0) = np.maximum(np.minimum(start, end) - margin, 0)
    (x1, y1) = np.maximum(start, end) + margin + 1
    walk[y0:y1, x0:x1] = walkable[y0:y1, x0:x1]
    return walk


def read_all_and_dijkstra(rm, prompt, walk, rss_dbm, start, end, prompt_at, batch: int = 128):
    """The peer: the cost of the most likely route, every walkable cell of ``walk`` read."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    from ctmap.routelm import decode as D

    sr = D._search_root(rm, prompt, walk, rss_dbm, start, end, prompt_at)
    tok, cons = rm.tok, sr.cons
    moves = np.asarray(tok.moves, dtype=np.int64)
    move_key = tuple(map(tuple, moves.tolist()))
    cells = [tuple(map(int, c)) for c in np.argwhere(walk)[:, ::-1]]
    lps = []
    for i in range(0, len(cells), batch):
        lps += D.read_cells(rm, sr, cells[i:i + batch], rss_dbm)
    index = -np.ones(walk.shape, dtype=np.int64)
    xy = np.array(cells)
    index[xy[:, 1], xy[:, 0]] = np.arange(len(cells))
    rows, cols, w = [], [], []
    for i, (x, y) in enumerate(cells):
        if (x, y) == cons.end:
            continue  # a route ends there
        idx = cons.map_moves((x, y), move_key)
        rows.append(np.full(len(idx), i))
        cols.append(index[y + moves[idx, 1], x + moves[idx, 0]])
        w.append(-lps[i][idx].astype(np.float64) + 1e-12)  # sparse graphs drop zero weights
    graph = sp.csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(len(cells), len(cells)))
    cost = dijkstra(graph, indices=index[start[1], start[0]])[index[end[1], end[0]]]
    return float(cost), len(cells), {c: lp for c, lp in zip(cells, lps)}


def route_cost(tok, text: str, lps: dict) -> float:
    """Summed ``-log p(move | waypoint)`` of a route text, from the peer's readings."""
    from ctmap.semantic.routetext import parse_route_text

    wp = [tuple(map(int, p)) for p in parse_route_text(text)]
    move = {tuple(m): i for i, m in enumerate(tok.moves.tolist())}
    return sum(-float(lps[a][move[(b[0] - a[0], b[1] - a[1])]]) for a, b in zip(wp[:-1], wp[1:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--twin", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True, help="dataset directory (its test.jsonl is read)")
    ap.add_argument("--queries", type=int, default=10)
    ap.add_argument("--margin", type=int, default=30, help="cells around the ends' bounding box")
    ap.add_argument("--threads", type=int, default=1, help="PyTorch CPU threads of both")
    args = ap.parse_args()

    import torch

    from ctmap.routelm import decode as D
    from ctmap.fileio import read_jsonl
    from ctmap.twin.model import Twin

    torch.set_num_threads(args.threads)
    twin = Twin.load(args.twin)
    rm = D.load_model(args.model)
    rm.see(twin)
    totals = {"astar_s": 0.0, "peer_s": 0.0, "astar_cells": 0, "peer_cells": 0}
    n = loops = 0
    for rec in read_jsonl(Path(args.data) / "test.jsonl"):
        if n >= args.queries:
            break
        msgs, start, end = rec["messages"], tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"])
        walk = box_walkable(twin.walkable, start, end, args.margin)
        prompt, prompt_at = rm.tok.encode_prompt(msgs), D._prompt_from(rm, msgs, end, True)
        counted, cut = [], []
        read_cells, remove_loops = D.read_cells, D.remove_loops

        def counting(rm_, sr, cells, rss):
            counted.append(len(cells))
            return read_cells(rm_, sr, cells, rss)

        def cutting(cells):
            cut.append(True)
            return remove_loops(cells)

        D.read_cells, D.remove_loops = counting, cutting
        try:
            t0 = time.perf_counter()
            ids, reached = D.decode_most_likely(rm, prompt, walk, twin.rss_dbm, start, end, prompt_at=prompt_at,
                                                passes=(0.0,))
            t_astar = time.perf_counter() - t0
        except D.NoRoute:
            continue  # the ends are not joined inside the box
        finally:
            D.read_cells, D.remove_loops = read_cells, remove_loops
        t0 = time.perf_counter()
        best, n_cells, lps = read_all_and_dijkstra(rm, prompt, walk, twin.rss_dbm, start, end, prompt_at)
        t_peer = time.perf_counter() - t0
        got = route_cost(rm.tok, rm.tok.decode_route(ids), lps)
        assert reached
        if cut:  # a segment crossed an earlier one: the written route is the search's path with its loop cut
            loops += 1
            print(f"{rec['id']}: loop cut, written route {got:.3f} nats against the search's {best:.3f}")
        else:
            assert abs(got - best) <= 1e-3 * max(1.0, best), (rec["id"], got, best)
        n += 1
        for k, v in (("astar_s", t_astar), ("peer_s", t_peer), ("astar_cells", sum(counted)), ("peer_cells", n_cells)):
            totals[k] += v
        print(f"{rec['id']}: cost {best:.3f} nats ({'the peer; loop cut' if cut else 'both'}); A* {t_astar:.2f} s, {sum(counted)} cells read; "
              f"read all + scipy {t_peer:.2f} s, {n_cells} cells; {t_peer / t_astar:.1f}x", flush=True)
    if not n:
        sys.exit("no query's ends are joined inside its box: raise --margin")
    print(f"{n} queries, margin {args.margin}: A* {totals['astar_s'] / n:.2f} s per query, "
          f"{totals['astar_cells'] / n:.0f} cells read; read all + scipy (peer) {totals['peer_s'] / n:.2f} s, "
          f"{totals['peer_cells'] / n:.0f} cells; time ratio peer / A* {totals['peer_s'] / totals['astar_s']:.2f}x, "
          f"cells {totals['peer_cells'] / totals['astar_cells']:.2f}x; same cost on every query but the {loops} "
          f"whose route had a loop cut")


if __name__ == "__main__":
    from ctmap.errors import CTMapError

    try:
        main()
    except CTMapError as e:  # a missing model or twin, a model without Markov attention: one line, exit 2
        print(f"astar: {e}", file=sys.stderr)
        sys.exit(2)
