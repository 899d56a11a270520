"""Time the offline reader on long queries full of place-like words (issue #20: the place search over runs of words).

Usage::

    PYTHONPATH=src .venv/bin/python benchmarks/parser_long.py [50 150 300]

Each query is "Forum to Kappeli, " and N words taken in turn from the landmarks' own name words ("uuden kamp blu
kiven ..."), which no name holds in that order, so the reader searches every run of them before it refuses the
clause by name. Prints, per length, the seconds one reading takes, the runs matched and the landmarks scored
(:data:`ctmap.semantic.landmarks.STATS`), and the answer or refusal; and two ratios measured in the same run: the
time against the short query "Forum to Kappeli" alone (the peer, best of 20 readings), and the time per word against
the first length's (1.0 when the reading is linear in the query's length).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from parser_eval import helsinki_reader_twin  # noqa: E402

from ctmap.errors import CTMapError  # noqa: E402
from ctmap.semantic import landmarks  # noqa: E402
from ctmap.semantic.parser import parse_query  # noqa: E402

WORDS = "uuden kamp blu kiven grand yrjo suora hut oil".split()


def main(argv: list[str]) -> int:
    twin = helsinki_reader_twin()
    parse_query("Forum to Kappeli", twin)  # warm: the name index and the embeddings
    short = []
    for _ in range(20):
        t = time.perf_counter()
        parse_query("Forum to Kappeli", twin)
        short.append(time.perf_counter() - t)
    peer = min(short)
    print(f"peer: 'Forum to Kappeli' {peer * 1e3:.2f} ms (best of 20)")
    per_word0 = None
    for n in [int(a) for a in argv] or [50, 150, 300]:
        q = "Forum to Kappeli, " + " ".join(WORDS[i % len(WORDS)] for i in range(n))
        landmarks.STATS.update(spans=0, scored=0)
        t = time.perf_counter()
        try:
            parse_query(q, twin)
            out = "answered"
        except CTMapError as e:
            out = "refused: " + str(e)[:70]
        dt = time.perf_counter() - t
        per_word0 = per_word0 or dt / n
        print(f"{n} words ({len(q)} chars): {dt:.3f} s ({dt / peer:.0f}x the peer; per word {dt / n / per_word0:.2f}x the "
              f"first length's), {landmarks.STATS['spans']} runs, {landmarks.STATS['scored']} landmarks scored; {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
