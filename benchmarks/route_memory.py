"""Route models side by side: free decoding and constrained A* on the same validation queries.

For each model of ``--models``, in one run, one after another: free decoding on the first ``--val``
records of ``D/val.jsonl``, with the greedy signal walk as its peer (``free_dagger.score``); then
constrained A* on the first ``--astar`` of them, capped at ``--cap`` seconds per query, with its
coverage interval, which pass answered, and its coverage over the paper's Algorithm 1 on the
same queries (the peer). This is how the memories of the way were compared (no
memory, ``visited``, ``trail``: README, "Free decoding"). Never reads ``test.jsonl``. One JSON line per
model. Not part of the tests.

Usage::

    .venv/bin/python benchmarks/route_memory.py --twin DIR --data D --models M1,M2 [--val 100] [--astar 20] [--cap 20]
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from free_dagger import score  # noqa: E402

from ctmap.errors import CTMapError  # noqa: E402
from ctmap.fileio import read_jsonl  # noqa: E402
from ctmap.routelm import predict  # noqa: E402
from ctmap.routelm.model import set_threads  # noqa: E402
from ctmap.semantic.evaluate import evaluate  # noqa: E402
from ctmap.twin.model import Twin  # noqa: E402


def astar_row(twin, recs, model, cap: float) -> dict:
    t = time.perf_counter()
    preds = predict(recs, model, "constrained", twin=twin, search="astar", time_limit_s=cap)
    rows = {r["model"]: r for r in evaluate(twin, recs, {"model": preds}, builtin=("paper",))["rows"]}
    row, peer = rows["model"], rows["paper"]
    return {"astar_n": row["n"], "astar_coverage": row["coverage"], "astar_coverage_ci95": row["coverage_ci95"],
            "astar_success": row["success"], "astar_passes": dict(collections.Counter(p.get("astar_pass") for p in preds)),
            "astar_seconds": round(time.perf_counter() - t), "paper_coverage": peer["coverage"],
            "astar_vs_paper": row["coverage"] / peer["coverage"] if peer["coverage"] else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--twin", required=True)
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--models", required=True, help="trained model directories, comma-separated")
    ap.add_argument("--val", type=int, default=100)
    ap.add_argument("--astar", type=int, default=20, help="queries for constrained A* (0: skip)")
    ap.add_argument("--cap", type=float, default=20.0, help="A* seconds per query")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    models = [Path(m) for m in a.models.split(",") if m]
    for need in [a.data / "val.jsonl"] + [m / "run.json" for m in models]:
        if not need.is_file():
            sys.exit(f"route_memory: {need} is missing (--data: a ctmap dataset directory; --models: trained models)")
    set_threads(a.threads)
    twin = Twin.load(a.twin)
    val = read_jsonl(a.data / "val.jsonl")[: a.val]
    for m in models:
        row = {"model": str(m), **score(twin, val, m)}
        if a.astar:
            row.update(astar_row(twin, val[: a.astar], m, a.cap))
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    try:
        main()
    except CTMapError as e:
        sys.exit(f"route_memory: {e}")
