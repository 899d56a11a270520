"""Latency of the offline ``ask`` (words -> request -> planned route -> answer) on a built twin.

Usage::

    PYTHONPATH=src .venv/bin/python benchmarks/ask_latency.py TWIN_DIR [--runs 10] [--areas]

Loads the twin once, answers each query once to warm up (numba kernels, the embedding model,
prepared tables), then ``--runs`` times each in the same process, and prints p50 / p90 per query
and over all. ``--areas`` first adds the named areas of the twin's OSM source
(:func:`ctmap.twin.areas.areas_for_twin`) in memory, for twins built before areas were read.
"""

from __future__ import annotations

import argparse
import statistics
import time

QUERIES = [
    "from Kappeli to Sokos with the strongest signal",
    "shortest route from Kaivotalo to Carlton avoiding Esplanadi",
    "from Topelia to Kappeli via Esplanadi park, no dead zones",
    "from Porthania to Sokos, keep away from the railway yard, no more than 20% longer",
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("twin")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--areas", action="store_true")
    a = ap.parse_args(argv)
    from ctmap.semantic.ask import ask
    from ctmap.twin.areas import areas_for_twin
    from ctmap.twin.model import Twin

    twin = Twin.load(a.twin)
    if a.areas:
        twin.landmarks = areas_for_twin(twin)
    alls = []
    for q in QUERIES:
        res = ask(twin, q)  # warm-up
        ts = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            ask(twin, q)
            ts.append(1000 * (time.perf_counter() - t0))
        alls += ts
        ts.sort()
        print(f"{statistics.median(ts):8.1f} ms p50 {ts[int(0.9 * (len(ts) - 1))]:8.1f} ms p90  {q!r}\n"
              f"    -> {res['answer'][:160]}")
    alls.sort()
    print(f"all {len(alls)} runs: p50 {statistics.median(alls):.1f} ms, p90 {alls[int(0.9 * (len(alls) - 1))]:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
