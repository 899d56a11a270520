"""What kills free decoding, and does imitation on the model's own mistakes (DAgger) fix it?

Free decoding (the model's argmax, nothing checked) is scored on the first ``--val`` validation
records of ``D/val.jsonl``: valid routes (success, with its 95 % bootstrap interval), answers that
reach their goal, and answers that come back to one of their own waypoints (the harness's
``revisits``); beside it, as the peer measured in the same run, the harness's greedy
signal-following walk on the same queries (a walker with no model), and the ratio of the model's
coverage to the walk's. Then ``--rounds`` rounds of DAgger, each:

1. roll the current model out freely on ``--rollouts`` training queries (``D/train.jsonl``);
2. label up to ``--states`` states of each walk (its last one that can go on, and others off the
   expert's route) with rollout records (``ctmap.routelm.rollouts``): the walk up to that state as
   the waypoints' memory, unlearned, and the exact planner's way on from there that keeps off the
   walk, learned. (Before this, each state was labelled with a fresh record starting there, without
   the walk: the numbers of the README's "DAgger" lines up to commit 498cf63.)
3. fine-tune the current model on those records and ``--original`` of the original ones
   (``train(init_model=)``, the model's architecture with ``--epochs`` epochs, lr 1e-3, one
   sub-route and four recovery examples per original record, ``--threads`` threads);
4. score it on the same validation records.

Never reads ``test.jsonl``. Writes every round's dataset and model under ``--out`` and prints one JSON
line per model. The model must be map-agnostic (``--preset agnostic``). Not part of the tests.

Usage::

    .venv/bin/python benchmarks/free_dagger.py --twin DIR --data D --model M --out W [--rounds 2] [--rollouts 40,80]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ctmap.errors import CTMapError  # noqa: E402
from ctmap.fileio import read_jsonl  # noqa: E402
from ctmap.routelm import PRESETS, predict, train  # noqa: E402
from ctmap.routelm.model import set_threads  # noqa: E402
from ctmap.routelm.rollouts import rollout_records  # noqa: E402
from ctmap.semantic.evaluate import evaluate  # noqa: E402
from ctmap.semantic.routetext import parse_route_text  # noqa: E402
from ctmap.twin.model import Twin  # noqa: E402


def waypoints(text: str) -> list[tuple[int, int]]:
    return [tuple(int(v) for v in w) for w in parse_route_text(text)]


def score(twin, recs, model) -> dict:
    """Free decoding of ``model`` on ``recs``: success (CI), reached, revisits, seconds; and the greedy
    walk's coverage and success on the same queries, with the model's coverage over the walk's."""
    t = time.perf_counter()
    preds = predict(recs, model, "free", twin=twin)
    seconds = round(time.perf_counter() - t, 1)
    rows = {r["model"]: r for r in evaluate(twin, recs, {"model": preds}, builtin=("greedy",))["rows"]}
    row, peer = rows["model"], rows["greedy"]
    reached = sum(bool(w) and w[-1] == tuple(r["meta"]["end"]) for r, w in
                  ((r, waypoints(p["text"])) for r, p in zip(recs, preds)))
    return {"n": row["n"], "success": row["success"], "success_ci95": row["success_ci95"],
            "coverage": row["coverage"], "reached": reached, "revisits": row["revisits"], "seconds": seconds,
            "greedy_coverage": peer["coverage"], "greedy_success": peer["success"],
            "coverage_vs_greedy": row["coverage"] / peer["coverage"] if peer["coverage"] else None}


def rollout_data(twin, recs, preds, k: int, rng, tag: str) -> tuple[list[dict], int]:
    """Rollout records from up to ``k`` states of each free walk (:mod:`ctmap.routelm.rollouts`:
    the walk so far as memory, the exact way on that keeps off it as the label); and how many walks arrived."""
    grid, out, arrived = twin.grid(), [], 0
    for i, (rec, p) in enumerate(zip(recs, preds)):
        walk = waypoints(p["text"])
        arrived += bool(walk) and walk[-1] == tuple(rec["meta"]["end"])
        out += rollout_records(grid, rec, p["text"], k, rng, f"rollout{tag}_{i:04d}")
    return out, arrived


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--twin", required=True)
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--model", required=True, type=Path)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--rollouts", default="40,80", help="training queries rolled out per round (comma-separated)")
    ap.add_argument("--states", type=int, default=4)
    ap.add_argument("--original", type=int, default=100)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--val", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="PyTorch threads of the fine-tuning")
    a = ap.parse_args()
    for need in (a.data / "train.jsonl", a.data / "val.jsonl", a.data / "metadata.json", a.model / "run.json"):
        if not need.is_file():
            sys.exit(f"free_dagger: {need} is missing (--data: a ctmap dataset directory; --model: a trained model)")
    set_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    twin = Twin.load(a.twin)
    train_recs, val = read_jsonl(a.data / "train.jsonl"), read_jsonl(a.data / "val.jsonl")[: a.val]
    rollouts = [int(v) for v in a.rollouts.split(",")]
    model = a.model
    print(json.dumps({"model": str(model), "round": 0, **score(twin, val, model)}), flush=True)
    for r in range(1, a.rounds + 1):
        n = rollouts[min(r - 1, len(rollouts) - 1)]
        roll = [train_recs[i] for i in rng.choice(len(train_recs), n, replace=False)]
        new, arrived = rollout_data(twin, roll, predict(roll, model, "free", twin=twin), a.states, rng, str(r))
        ds = a.out / f"data_r{r}"
        shutil.rmtree(ds, ignore_errors=True)
        ds.mkdir(parents=True)
        orig = [train_recs[i] for i in rng.choice(len(train_recs), a.original, replace=False)]
        (ds / "train.jsonl").write_text("".join(json.dumps(x) + "\n" for x in new + orig))
        for name in ("val.jsonl", "metadata.json"):
            shutil.copy(a.data / name, ds / name)
        preset = dataclasses.replace(PRESETS["agnostic"], epochs=a.epochs, lr=1e-3, threads=a.threads, augment=1,
                                     recover=4)
        t = time.perf_counter()
        run = train(twin, ds, a.out / f"model_r{r}", preset=preset, init_model=model, seed=a.seed, threads=a.threads,
                    progress=lambda s: None)
        model = a.out / f"model_r{r}"
        print(json.dumps({"model": str(model), "round": r, "rollouts": n, "arrived": arrived, "records": len(new),
                          "train_s": round(time.perf_counter() - t), "steps": run["steps"],
                          **score(twin, val, model)}), flush=True)


if __name__ == "__main__":
    try:
        main()
    except CTMapError as e:  # bad input (a model of another kind, an --out holding another run): one line
        sys.exit(f"free_dagger: {e}")
