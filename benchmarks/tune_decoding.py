"""Choose the A* passes and the length-budget factor on the validation split, never on the test split.

``ASTAR_PASSES`` (the greedy A* passes before the exact one) and ``BUDGET_FACTOR`` (how many times the
training routes' largest detour a decoded route may take) were chosen on test queries of the former
split by pair, before the dataset had a validation split. This script redoes the choice on
``D/val.jsonl`` (the validation records ``ctmap dataset`` carves from the training side by the same
split rule) and reads nothing else of the dataset:

1. every candidate of the passes, at the current budget factor;
2. every candidate of the budget factor, with the passes chosen in 1.

Each candidate decodes the first ``--queries`` validation records with constrained A* (``--cap``
seconds per query, as ``ctmap reproduce``) and is scored by the harness (coverage with its 95 %
bootstrap interval, success, exact share, seconds per query). The choice is the highest coverage;
candidates within ``--tie`` points of it are ties, and the fastest of them wins. Prints the table
and the choice, writes ``--out`` (JSON). The constants in the code are not changed: copy the choice
into ``ctmap.routelm.decode.options.ASTAR_PASSES`` / ``ctmap.routelm.decode.search.BUDGET_FACTOR`` and
record it in ``ctmap.reproduce.steps_model.tuning_record``. Not part of the tests.

Usage::

    .venv/bin/python benchmarks/tune_decoding.py --twin DIR --data D --model M [--queries 20] [--cap 40]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

PASSES = ((0.0,), (0.05, 0.0), (0.2, 0.05, 0.0), (0.2, 0.0))
BUDGETS = (1.5, 3.0, 4.5)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--twin", required=True, help="twin directory the dataset and the model were made on")
    ap.add_argument("--data", required=True, help="dataset directory D (its val.jsonl only is read)")
    ap.add_argument("--model", required=True, help="route model directory M (a Markov-attention preset)")
    ap.add_argument("--queries", type=int, default=20, help="validation records decoded per candidate")
    ap.add_argument("--cap", type=float, default=40.0, help="decoding cap per query, seconds")
    ap.add_argument("--tie", type=float, default=0.5, help="coverage points within which candidates tie")
    ap.add_argument("--out", default=None, help="JSON file for the table and the choice")
    args = ap.parse_args(argv)

    from ctmap.fileio import read_jsonl
    from ctmap.routelm import load_model, predict
    from ctmap.routelm.decode import search as search_mod
    from ctmap.semantic.evaluate import evaluate
    from ctmap.twin.model import Twin

    val_file = Path(args.data) / "val.jsonl"
    if not val_file.is_file():
        print(f"{val_file} does not exist: make the dataset with `ctmap dataset` (it writes val.jsonl)", file=sys.stderr)
        return 2
    val = read_jsonl(val_file)[: args.queries]
    if not val:
        print(f"{val_file} holds no records", file=sys.stderr)
        return 2
    twin = Twin.load(args.twin)
    rm = load_model(args.model)
    rows = []

    def score(kind: str, passes: tuple, budget: float) -> dict:
        search_mod.BUDGET_FACTOR = budget  # read by _waypoint_budget at every query
        t0 = time.perf_counter()
        preds = predict(val, args.model, "constrained", twin=twin, model=rm, search="astar", passes=passes,
                        time_limit_s=args.cap)
        sec = (time.perf_counter() - t0) / len(val)
        row = evaluate(twin, val, preds)["rows"][0]
        out = {"kind": kind, "passes": list(passes), "budget_factor": budget, "n": row["n"],
               "coverage": row["coverage"], "coverage_ci95": row["coverage_ci95"], "success": row["success"],
               "exact_share": row.get("exact_share"), "capped": row.get("capped", 0), "s_per_query": sec}
        rows.append(out)
        print(f"{kind:7s} passes {passes!s:18s} budget {budget:4.1f}: coverage {out['coverage']:5.1f} % "
              f"[{out['coverage_ci95'][0]:.1f}, {out['coverage_ci95'][1]:.1f}], success {out['success']:5.1f} %, "
              f"exact share {out['exact_share']:.2f}, {out['capped']} capped, {sec:.1f} s/query", flush=True)
        return out

    def choose(cands: list[dict]) -> dict:
        best = max(c["coverage"] for c in cands)
        return min((c for c in cands if c["coverage"] >= best - args.tie), key=lambda c: c["s_per_query"])

    budget0 = search_mod.BUDGET_FACTOR
    print(f"{len(val)} validation queries of {val_file}, cap {args.cap:g} s per query", flush=True)
    chosen_passes = choose([score("passes", p, budget0) for p in PASSES])["passes"]
    chosen = choose([score("budget", tuple(chosen_passes), b) for b in BUDGETS])
    search_mod.BUDGET_FACTOR = budget0
    print(f"chosen on validation: ASTAR_PASSES = {tuple(chosen['passes'])}, BUDGET_FACTOR = {chosen['budget_factor']:g}")
    if args.out:
        Path(args.out).write_text(json.dumps({"split": "validation", "file": str(val_file), "queries": len(val),
                                              "cap_s": args.cap, "rows": rows, "chosen": chosen}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
