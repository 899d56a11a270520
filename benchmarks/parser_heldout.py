"""Score the offline reader on a set of phrasings: understood right / wrong / refused, Wilson 95 % CI.

Usage::

    PYTHONPATH=src .venv/bin/python benchmarks/parser_heldout.py [tests/data/parser_heldout2.jsonl]
        [--twin DIR] [--show]

The twin is the committed landmark list of the default Helsinki twin (``tests/data/helsinki_landmarks.json``
with its georeference) unless ``--twin`` names a twin directory. By default only counts are printed
(by outcome, and for wrong answers and refusals by category: endpoint, objective, constraint, via,
avoid), so a held-out set can be scored without reading its failures; ``--show`` prints each case
that was not right (for the development set).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from parser_eval import helsinki_reader_twin, read_set, score, wilson  # noqa: E402


REASONS = [("several places", "ambiguous place"), ("not sure what it asks", "meaning unsure"),
           ("disagree", "words and meaning disagree"), ("part of a place", "may be part of a name"),
           ("looks like a place", "place-like words"), ("not a point or a known place", "unknown place"),
           ("number or point", "a number"), ("the unit", "a unit"), ("not something CTMap plans", "unsupported"),
           ("single objective", "no single objective"), ("missing", "missing endpoint"),
           ("contradictory", "contradictory"), ("at once", "two objectives"), ("not clear whether", "role unclear")]


def reason(message: str) -> str:
    """A refusal's category (counts only: a held-out set is scored without reading its cases)."""
    return next((label for key, label in REASONS if key in message), "other")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", default=[str(ROOT / "tests/data/parser_heldout2.jsonl")])
    ap.add_argument("--twin", default=None, help="a twin directory (default: the committed Helsinki landmarks)")
    ap.add_argument("--show", action="store_true", help="print every case not read right (development set only)")
    a = ap.parse_args(argv)
    if a.twin:
        from ctmap.twin.model import Twin

        twin = Twin.load(a.twin)
    else:
        twin = helsinki_reader_twin()
    for f in a.files:
        cases = read_set(f)
        t0 = time.perf_counter()
        res = score(twin, cases)
        dt = time.perf_counter() - t0
        c, n = res["counts"], res["n"]
        lo, hi = wilson(c["right"], n)
        cats = Counter()
        for _, outcome, detail in res["rows"]:
            if outcome == "wrong":
                cats.update(f"wrong:{d}" for d in (detail.split(",") if not detail.startswith(("crash", "answered")) else [detail.split(":")[0]]))
            elif outcome in ("refused", "unclear"):
                cats[f"{outcome}:{reason(detail)}"] += 1
        print(f"{Path(f).name}: {n} cases; right {c['right']} ({100 * c['right'] / n:.1f} %, Wilson 95 % CI "
              f"{100 * lo:.1f}-{100 * hi:.1f} %), wrong {c['wrong']}, refused {c['refused']}, "
              f"refused without naming the problem {c['unclear']}; {1000 * dt / n:.2f} ms per query")
        print("  by category: " + (", ".join(f"{k} {v}" for k, v in sorted(cats.items())) or "none"))
        if a.show:
            for cid, outcome, detail in res["rows"]:
                if outcome != "right":
                    q = next(x["query"] for x in cases if x["id"] == cid)
                    print(f"  {cid} {outcome}: {q!r} -> {detail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
