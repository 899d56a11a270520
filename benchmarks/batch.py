"""Batch routing benchmark: ``route-batch`` on Dask against the same pairs routed in this process.

Usage::

    .venv/bin/python benchmarks/batch.py --twin DIR [--sources 100] [--per-source 20] [--objective inverse-signal]

Draws ``sources x per-source`` pairs of walkable cells in the twin's main walkable area (each source with
``per-source`` destinations, as a dataset does), routes them (1) in this process with
``Grid.route_many`` with each route's statistics and geometry (the peer: one search tree per source,
no Dask; the same work as a row of the output), (2) with ``route_batch`` on an
embedded LocalCluster of 1 and of 2 worker processes. Prints pairs per second of each, the speed-up of
2 workers over 1 and over the peer, the cluster start-up time (not counted in pairs/s), and checks that
every cost equals the peer's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ctmap.cluster import dask_client  # noqa: E402
from ctmap.twin import batch  # noqa: E402
from ctmap.twin.model import Twin  # noqa: E402


def draw(twin, sources: int, per_source: int, seed: int = 0) -> np.ndarray:
    cells = np.argwhere(twin.walkable & twin.grid().main_component)
    rng = np.random.default_rng(seed)
    s = cells[rng.integers(len(cells), size=sources)]
    d = cells[rng.integers(len(cells), size=(sources, per_source))]
    c = twin.cell_size
    return np.array([[(a[1] + 0.5) * c, (a[0] + 0.5) * c, (b[1] + 0.5) * c, (b[0] + 0.5) * c]
                     for a, row in zip(s, d) for b in row])


def on_dask(twin_dir, ids, xy, objective, workers, mode: str = "grid") -> tuple[float, float, list]:
    """(start-up s, routing s, rows) on a LocalCluster of ``workers``; a warm-up partition first so the
    timed part excludes loading the twin and the compiled kernels on each worker."""
    t0 = time.perf_counter()
    with dask_client(workers) as client:
        warm = [client.submit(batch.route_partition, str(twin_dir), objective, {}, ids[:2], xy[:2], mode, pure=False)
                for _ in range(workers)]
        client.gather(warm)
        start = time.perf_counter() - t0
        t1 = time.perf_counter()
        rows = batch.route_batch(twin_dir, ids, xy, objective, scheduler=client.scheduler.address, mode=mode)
        return start, time.perf_counter() - t1, rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--twin", required=True, help="twin directory")
    ap.add_argument("--sources", type=int, default=100)
    ap.add_argument("--per-source", type=int, default=20)
    ap.add_argument("--objective", default="inverse-signal")
    a = ap.parse_args(argv)
    twin = Twin.load(a.twin)
    xy = draw(twin, a.sources, a.per_source)
    ids = [f"p{i}" for i in range(len(xy))]
    n = len(xy)
    t0 = time.perf_counter()
    peer = twin.grid().route_many([((r[0], r[1]), (r[2], r[3])) for r in xy], objective=a.objective)
    for r in peer:
        _ = r.stats, r.path_m  # what each output row carries, so both sides do the same work
    peer_s = time.perf_counter() - t0
    print(f"{n} pairs ({a.sources} sources x {a.per_source}), {a.objective}, twin {twin.nx}x{twin.ny}")
    print(f"in-process route_many (peer): {peer_s:.1f} s = {n / peer_s:.0f} pairs/s")
    res = {}
    for w in (1, 2):
        start, secs, rows = on_dask(a.twin, ids, xy, a.objective, w)
        bad = sum(abs(r["cost"] - p.cost) > 1e-9 * max(1.0, abs(p.cost)) for r, p in zip(rows, peer))
        res[w] = secs
        print(f"route-batch, {w} worker(s): start-up {start:.1f} s, routing {secs:.1f} s = {n / secs:.0f} pairs/s "
              f"({peer_s / secs:.2f}x the peer); costs differing from the peer: {bad}")
    print(f"2 workers vs 1: {res[1] / res[2]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
