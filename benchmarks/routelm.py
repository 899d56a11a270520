"""Table I and the three ablations of the paper for the route language model, on the default twin.

Builds the 1,000-pair dataset (80/20 split, 200 test queries) and its ablation variants, trains the
route models (``default`` preset) and scores every row with the one evaluation harness
(:func:`ctmap.semantic.evaluate.evaluate`). Rows:

* ``oracle``, ``shortest`` — built-in rows of the harness;
* ``routelm free`` / ``constrained`` / ``waypoints`` — the trained model, three decoders;
* ``untuned free`` / ``untuned constrained`` — same architecture and tokenizer, random weights
  (the zero-shot analogue: no training on routes);
* Table II: ``no instruction (trained without system prompt)`` vs the main model;
* Table III: ``shortest-path targets`` (trained on shortest routes, scored on the signal objective);
* Table IV: ``no system prompt at inference`` (main model, system message dropped from the queries);
* the decoding context: the main model's constrained rows read step by step (the default) and with
  the route so far (the peer), on the first ``--context-limit`` queries, with their ratios.

Usage::

    .venv/bin/python benchmarks/routelm.py --twin DIR --out out/routelm [--max-minutes 12] [--beam 4]

``--twin`` defaults to ``$CTMAP_TWIN``, else the default twin is built into ``OUT/twin``. Writes
``OUT/table.md``, ``OUT/results.json`` and the models under ``OUT/models/``. Not part of the tests.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

PAPER = [("paper: fine-tuned GPT-4o-mini", 76.4, 100.0, 100.0, 0.61),
         ("paper: zero-shot GPT-4", 65.7, 71.4, 71.4, 0.54)]


def say(msg: str) -> None:
    print(f"[routelm {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def load_twin(args):
    from ctmap.twin.model import Twin

    tdir = args.twin or os.environ.get("CTMAP_TWIN")
    if tdir:
        return Twin.load(tdir), tdir
    tdir = Path(args.out) / "twin"
    if not (tdir / "twin.json").exists():
        from ctmap.twin.build import build_twin

        say(f"building the default twin into {tdir}")
        build_twin(out=tdir, progress=say)
    return Twin.load(tdir), str(tdir)


def teacher_forced_accuracy(model_dir, twin, records: list[dict]) -> dict:
    """Share of the compact target's moves that are the model's argmax (``top1``) or in its top 5,
    when the model reads the target route so far (no generation: the policy's precision alone).

    Peer, on the same moves: ``straight``, the share a policy heading straight for the destination
    gets right (the longest move towards it, rounded to cells, clipped to the model's step)."""
    import numpy as np
    import torch

    from ctmap.routelm import load_model
    from ctmap.routelm.model import Preset
    from ctmap.routelm.batches import _collate
    from ctmap.routelm.train import _task_examples

    rm = load_model(model_dir)
    rm.see(twin)
    tok, grid = rm.tok, twin.grid()
    examples = _task_examples(records, grid, Preset(**rm.run.preset), np.random.default_rng(0), augment=False)
    top1, top5, straight = [], [], []
    markov = bool(rm.run.preset.get("markov"))
    for ex in examples:
        msgs = ex["messages"]
        ids, k = tok.encode_record({"messages": msgs})
        end = np.array(tok.destination(msgs))
        batch = _collate([(ids, k)], tok.pad_id, None, tok.waypoint_start if markov else None)
        batch.pop("labels")
        with torch.no_grad():  # read as in training (Markov attention when the model was trained so)
            logits = rm.model(**batch).logits[0]
        pos = None
        for i in range(k, len(ids)):
            kind = tok.kind(ids[i])
            if kind == "x":
                pos = [tok.value(ids[i]), None]
            elif kind == "y" and pos is not None:
                pos[1] = tok.value(ids[i])
            elif kind == "m":
                lm = logits[i - 1, tok.m0:tok.w0]
                top1.append(int(lm.argmax()) == ids[i] - tok.m0)
                top5.append(ids[i] - tok.m0 in lm.topk(5).indices.tolist())
                d = end - np.array(pos)
                step = np.rint(d * min(1.0, tok.max_step / max(1, np.abs(d).max()))).astype(int)
                straight.append(tuple(step) == tok.move(ids[i]))
    return {"top1": float(np.mean(top1)), "top5": float(np.mean(top5)), "straight": float(np.mean(straight)),
            "moves": len(top1)}


def context_comparison(model_dir, twin, records: list[dict], limit_s: float) -> dict:
    """Constrained decoding (greedy with back-up) of one model read in context ``step`` (the default:
    the query from the current waypoint before each move) and, the peer, in context ``route`` (the
    route so far in the context), on the same queries and per-query cap; harness rows and the
    step / route ratios of success and coverage."""
    from ctmap.routelm import predict
    from ctmap.semantic.evaluate import evaluate

    preds, secs = {}, {}
    for ctx in ("step", "route"):
        t0 = time.time()
        preds[f"constrained, context {ctx}"] = predict(records, model_dir, "constrained", twin=twin, beam=1,
                                                       context=ctx, time_limit_s=limit_s)
        secs[ctx] = (time.time() - t0) / max(1, len(records))
    rows = {r["model"]: r for r in evaluate(twin, records, preds)["rows"]}
    step, route = rows["constrained, context step"], rows["constrained, context route"]
    return {"rows": list(rows.values()), "s_per_query": secs,
            "success_ratio": step["success"] / max(route["success"], 1e-9),
            "coverage_ratio": step["coverage"] / max(route["coverage"], 1e-9)}


def labelling_comparison(twin, records: list[dict]) -> dict:
    """Time of the constrained decoder's reachability bookkeeping along the oracle routes of
    ``records`` (compacted to the dataset's waypoints): the incremental component labels
    (``RouteConstraints.advance``) against the peer, a full 4-connected relabelling after every move,
    on the same moves in the same run; the two must agree on every component. Returns seconds
    per move of each and the speed-up."""
    import numpy as np

    from ctmap.routelm.decode import RouteConstraints
    from ctmap.semantic.routetext import parse_route_text

    times = {"incremental": 0.0, "full relabelling": 0.0}
    moves = 0
    for rec in records:
        wp = [tuple(map(int, w)) for w in parse_route_text(rec["messages"][-1]["content"])][::10]
        end = tuple(rec["meta"]["end"])
        if len(wp) < 3:
            continue
        cons = RouteConstraints(twin.walkable, end, max_segment=1e9)
        st = cons.start(wp[0])
        for w in wp[1:-1]:
            cells = cons.segment(st, w)
            if cells is None:
                break
            t0 = time.perf_counter()
            nxt = cons.advance(st, w, cells)
            t1 = time.perf_counter()
            full = cons._labels(nxt.visited) if nxt is not None else None
            t2 = time.perf_counter()
            if nxt is None:
                break
            assert np.array_equal(full > 0, nxt.labels > 0)
            assert len(np.unique(full[full > 0])) == len(np.unique(nxt.labels[nxt.labels > 0]))
            times["incremental"] += t1 - t0
            times["full relabelling"] += t2 - t1  # the label alone (advance also copies the visited grid)
            moves += 1
            st = nxt
    per = {k: v / max(1, moves) for k, v in times.items()}
    return {"moves": moves, "s_per_move": per, "speedup": per["full relabelling"] / max(per["incremental"], 1e-12)}


def packing_comparison(model_dir, twin, records: list[dict], batch_size: int = 8, repeats: int = 2) -> dict:
    """Seconds per training step (forward and backward) under Markov attention, packed (what
    training runs, :func:`ctmap.routelm.model.markov_loss`) against the peer, the same answers read
    whole under the Markov mask (:func:`ctmap.routelm.model.markov_attention`), on the same batches;
    both losses must agree. Two kinds of batch: ``training`` (the records' training examples, batched
    as training does, length-sorted pools: mostly short sub-routes and recovery stretches) and
    ``whole`` (the records' whole answers, eight at a time: the long sequences of the tiny preset,
    which trains on them alone)."""
    import numpy as np

    from ctmap.routelm import load_model
    from ctmap.routelm.model import Preset
    from ctmap.routelm.batches import _batch_loss, _batches, _collate
    from ctmap.routelm.train import _encode_example, _task_examples

    rm = load_model(model_dir)
    rm.see(twin)
    tok, model = rm.tok, rm.model
    preset = Preset(**rm.run.preset)
    rng = np.random.default_rng(0)
    train = [_encode_example(tok, ex) for ex in _task_examples(records, twin.grid(), preset, rng, augment=True)]
    whole = [_encode_example(tok, ex) for ex in _task_examples(records, twin.grid(), preset, rng, augment=False)]
    kinds = {"training": [[train[i] for i in b] for b in _batches([len(s) for s, _ in train], batch_size, rng)],
             "whole": [whole[i:i + batch_size] for i in range(0, len(whole) - batch_size + 1, batch_size)]}
    ways = {"packed": lambda b: _batch_loss(model, b, tok.pad_id, tok.derived_ranges, tok.waypoint_start),
            "masked": lambda b: model(**_collate(b, tok.pad_id, tok.derived_ranges, tok.waypoint_start)).loss}
    model.train()
    out = {}
    for kind, batches in kinds.items():
        secs = {k: [] for k in ways}
        for b in batches:
            losses = {}
            for name, f in ways.items():
                best = float("inf")
                for _ in range(repeats):
                    model.zero_grad()
                    t0 = time.perf_counter()
                    loss = f(b)
                    loss.backward()
                    best = min(best, time.perf_counter() - t0)
                secs[name].append(best)
                losses[name] = float(loss.detach())
            assert abs(losses["packed"] - losses["masked"]) <= 1e-4 * abs(losses["masked"]), losses
        per = {k: float(np.mean(v)) for k, v in secs.items()}
        out[kind] = {"batches": len(batches), "s_per_step": per, "speedup": per["masked"] / max(per["packed"], 1e-12)}
    return out


def beam_batching_comparison(model_dir, twin, records: list[dict], beam: int = 4) -> dict:
    """Seconds per query of constrained beam decoding with the beam's new waypoints read in one
    batched call (:meth:`ctmap.routelm.decode._Reader.after_many`, what decoding runs) against the
    peer, the same reader called once per waypoint; the routes must be the same."""
    from ctmap.routelm import decode as D

    rm = D.load_model(model_dir)
    batched = D._Reader.after_many

    def one_by_one(self, items):
        return [self.after(cache, ids, pos) for cache, ids, pos in items]

    D.predict_record(rm, records[0], "constrained", twin, beam=beam)  # warm-up, not timed
    out, routes = {}, {}
    for name, f in (("one by one", one_by_one), ("batched", batched)):
        D._Reader.after_many = f
        try:
            t0 = time.perf_counter()
            routes[name] = [D.predict_record(rm, r, "constrained", twin, beam=beam) for r in records]
            out[name] = (time.perf_counter() - t0) / len(records)
        finally:
            D._Reader.after_many = batched
    assert routes["batched"] == routes["one by one"], "batched reading changed a route"
    return {"queries": len(records), "s_per_query": out, "speedup": out["one by one"] / max(out["batched"], 1e-12)}


def drawing_comparison(model_dir, twin, records: list[dict], n: int = 16) -> dict:
    """Seconds per query of drawing ``n`` routes from the model
    (:func:`ctmap.routelm.decode.sample_constrained`, what ``--samples`` runs: each draw advanced in
    place, its reachability labels kept or relabelled locally) against the peer, the same draws with
    every state copied and the whole map relabelled after every move; same seed, and the drawn
    routes must be the same."""
    from ctmap.routelm import decode as D

    rm = D.load_model(model_dir)
    rm.see(twin)
    advance, labels_after = D.RouteConstraints.advance, D.RouteConstraints._labels_after

    def copying(self, st, w, cells, in_place=False):
        return advance(self, st, w, cells, False)

    def whole_map(self, labels, visited, cells, in_place=False, margin=3):
        return self._labels(visited)

    def draws(rec):
        msgs, s, e = rec["messages"], tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"])
        return D.sample_constrained(rm, rm.tok.encode_prompt(msgs), twin.walkable, twin.rss_dbm, s, e, n,
                                    prompt_at=D._prompt_from(rm, msgs, e, True), walk_cells=D._walk_distance(twin, s, e))

    draws(records[0])  # warm-up, not timed
    out, routes = {}, {}
    for name, adv, lab in (("copied, whole map", copying, whole_map), ("in place, local", advance, labels_after)):
        D.RouteConstraints.advance, D.RouteConstraints._labels_after = adv, lab
        try:
            t0 = time.perf_counter()
            routes[name] = [draws(r) for r in records]
            out[name] = (time.perf_counter() - t0) / len(records)
        finally:
            D.RouteConstraints.advance, D.RouteConstraints._labels_after = advance, labels_after
    assert routes["in place, local"] == routes["copied, whole map"], "the bookkeeping changed a draw"
    return {"queries": len(records), "draws": n, "s_per_query": out,
            "speedup": out["copied, whole map"] / max(out["in place, local"], 1e-12)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--twin", help="twin directory (default: $CTMAP_TWIN, else build the default twin)")
    ap.add_argument("--out", default="out/routelm")
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--max-minutes", type=float, default=None, help="the training safety cap, minutes (default: 4x the preset's budget; a run stopped on it is recorded as capped)")
    ap.add_argument("--ablation-minutes", type=float, default=None,
                    help="safety cap of the two ablation models (default: same as the main model)")
    ap.add_argument("--beam", type=int, default=1, help="constrained beam width (1 = greedy)")
    ap.add_argument("--limit", type=int, default=None, help="score only the first N test queries")
    ap.add_argument("--untuned-limit", type=int, default=20, help="queries for the untuned constrained row")
    ap.add_argument("--context-limit", type=int, default=40,
                    help="queries for the decoding-context comparison (step vs route; 0: skip)")
    ap.add_argument("--decode-limit", type=float, default=6.0, help="per-query cap (s) of that comparison")
    ap.add_argument("--teacher-forced", type=int, default=30,
                    help="train and test records for the teacher-forced move accuracy of the main model (0: skip)")
    args = ap.parse_args()

    from ctmap.routelm import load_model, predict, train, untuned_copy
    from ctmap.routelm.model import get_preset
    from ctmap.fileio import read_jsonl
    from ctmap.semantic.dataset import build_dataset
    from ctmap.semantic.evaluate import evaluate

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    twin, tdir = load_twin(args)
    results: dict = {"twin": tdir, "nx": twin.nx, "ny": twin.ny, "pairs": args.pairs, "seed": args.seed,
                     "beam": args.beam, "timings_s": {}, "training": {}}
    data = {}
    for variant in ("full", "no_system", "shortest_targets"):
        d = out / f"data_{variant}"
        if not (d / "test.jsonl").exists():
            t0 = time.time()
            build_dataset(twin, pairs=args.pairs, seed=args.seed, out=d, variant=variant)
            results["timings_s"][f"dataset_{variant}"] = round(time.time() - t0, 1)
        data[variant] = d
    test = read_jsonl(data["full"] / "test.jsonl")[: args.limit]
    ids = {r["id"] for r in test}
    say(f"{len(test)} test queries")

    base = get_preset(args.preset)
    main_cap = args.max_minutes or "preset"  # the safety net (a capped model is recorded as such)
    abl_cap = args.ablation_minutes or main_cap
    models = {}
    for key, variant, cap in (("main", "full", main_cap), ("no_instruction", "no_system", abl_cap),
                              ("shortest_targets", "shortest_targets", abl_cap)):
        m = out / "models" / key
        say(f"training {key} on {data[variant]}")
        run = train(tdir, data[variant], m, preset=base, seed=args.seed, progress=say, cap_minutes=cap)
        results["training"][key] = {k: run.get(k) for k in ("train_seconds", "first_loss", "final_loss", "val_loss",
                                                            "n_params", "steps", "steps_planned", "epochs_done",
                                                            "capped")}
        models[key] = m

    def rows_for(variant_records):
        return [r for r in variant_records if r["id"] in ids]

    preds: dict[str, list] = {}

    pdir = out / "predictions"
    pdir.mkdir(exist_ok=True)

    def run_row(name, records, model_dir, decoding, **kw):
        """Predict one row, or reuse its file from an earlier run of the same queries (resumable)."""
        f = pdir / (name.replace(" ", "_").replace(":", "").replace("(", "").replace(")", "") + ".jsonl")
        if f.exists():
            saved = [json.loads(x) for x in f.read_text().splitlines()]
            if [p["id"] for p in saved] == [r["id"] for r in records]:
                preds[name] = saved
                return
        t0 = time.time()
        preds[name] = predict(records, model_dir, decoding, twin=twin, beam=args.beam, progress=say, **kw)
        results["timings_s"][f"predict {name}"] = round(time.time() - t0, 1)
        f.write_text("".join(json.dumps(p) + "\n" for p in preds[name]))
        say(f"{name}: {time.time() - t0:.0f}s")

    if args.teacher_forced:
        for split in ("train", "test"):
            recs = read_jsonl(data["full"] / f"{split}.jsonl")[: args.teacher_forced]
            acc = teacher_forced_accuracy(models["main"], twin, recs)
            results[f"teacher_forced_{split}"] = acc
            say(f"teacher-forced next move on {len(recs)} {split} routes: top-1 {acc['top1']:.1%}, "
                f"top-5 {acc['top5']:.1%}; straight-for-the-goal peer {acc['straight']:.1%} "
                f"(ratio {acc['top1'] / max(acc['straight'], 1e-9):.2f}x)")
    run_row("routelm free", test, models["main"], "free")
    run_row("routelm constrained", test, models["main"], "constrained")
    run_row("routelm waypoints", test, models["main"], "waypoints")
    untuned = untuned_copy(load_model(models["main"]), seed=args.seed)
    run_row("untuned free", test, None, "free", model=untuned)
    run_row("II: trained without instruction (constrained)",
            rows_for(read_jsonl(data["no_system"] / "test.jsonl")), models["no_instruction"], "constrained")
    run_row("III: shortest-path targets (constrained)",
            rows_for(read_jsonl(data["shortest_targets"] / "test.jsonl")), models["shortest_targets"], "constrained")
    run_row("IV: no system prompt at inference (constrained)", test, models["main"], "constrained", system=False)

    t0 = time.time()
    res = evaluate(twin, test, preds, builtin=("oracle", "shortest"))
    results["timings_s"]["evaluate"] = round(time.time() - t0, 1)
    # the untuned model wanders until the token budget: constrained rows of it on a small subset only
    sub = test[: args.untuned_limit]
    preds_u = {"untuned constrained": predict(sub, None, "constrained", twin=twin, beam=1, model=untuned)}
    preds_u["routelm constrained"] = [p for p in preds["routelm constrained"] if p["id"] in {r["id"] for r in sub}]
    res_u = evaluate(twin, sub, preds_u)
    for r in res_u["rows"]:
        r["model"] += f" (first {len(sub)} queries)"
    res["rows"] += res_u["rows"]
    if args.context_limit:
        cmp = context_comparison(models["main"], twin, test[: args.context_limit], args.decode_limit)
        for r in cmp["rows"]:
            r["model"] += f" (first {args.context_limit} queries, {args.decode_limit:g} s cap)"
        res["rows"] += cmp["rows"]
        results["context_comparison"] = {k: cmp[k] for k in ("s_per_query", "success_ratio", "coverage_ratio")}
        say(f"decoding context step vs route (peer): success ratio {cmp['success_ratio']:.2f}x, "
            f"coverage ratio {cmp['coverage_ratio']:.2f}x")
    lab = labelling_comparison(twin, test[: args.context_limit or 40])
    results["labelling_comparison"] = lab
    say(f"reachability labels: incremental {lab['s_per_move']['incremental'] * 1e3:.2f} ms per move vs full "
        f"relabelling (peer) {lab['s_per_move']['full relabelling'] * 1e3:.2f} ms: {lab['speedup']:.1f}x "
        f"({lab['moves']} moves)")
    bb = beam_batching_comparison(models["main"], twin, test[:20], beam=max(2, args.beam))
    results["beam_batching_comparison"] = bb
    say(f"constrained beam {max(2, args.beam)}: batched waypoints {bb['s_per_query']['batched']:.2f} s per query vs one "
        f"call per waypoint (peer) {bb['s_per_query']['one by one']:.2f} s: {bb['speedup']:.2f}x ({bb['queries']} queries)")
    dr = drawing_comparison(models["main"], twin, test[:6])
    results["drawing_comparison"] = dr
    say(f"{dr['draws']} draws: in place with local labels {dr['s_per_query']['in place, local']:.2f} s per query vs "
        f"copied states and whole-map labels (peer) {dr['s_per_query']['copied, whole map']:.2f} s: "
        f"{dr['speedup']:.2f}x ({dr['queries']} queries)")
    pack = packing_comparison(models["main"], twin, read_jsonl(data["full"] / "train.jsonl")[:16])
    results["packing_comparison"] = pack
    for kind, c in pack.items():
        say(f"Markov training step, {kind} batches: packed {c['s_per_step']['packed']:.3f} s vs the masked "
            f"answers (peer) {c['s_per_step']['masked']:.3f} s: {c['speedup']:.1f}x ({c['batches']} batches of 8)")
    results["rows"], results["failures"] = res["rows"], {**res["failures"], **res_u["failures"]}
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    lines = ["| model | coverage (%) | optimality (%) | success (%) | edit dist. | Fréchet (m) | n |",
             "|---|---|---|---|---|---|---|"]

    def f(v, nd=1):
        return "—" if v is None else f"{v:.{nd}f}"

    for r in res["rows"]:
        lines.append(f"| {r['model']} | {f(r['coverage'])} | {f(r['optimality'])} | {f(r['success'])} | "
                     f"{f(r['edit_distance'], 2)} | {f(r['frechet_m'])} | {r['n']} |")
    for name, cov, opt, suc, ed in PAPER:
        lines.append(f"| {name} | {cov} | {opt} | {suc} | {ed} | — | — |")
    lines.append("")
    lines.append("Training: " + "; ".join(f"{k} {v['train_seconds']:.0f} s (loss {v['first_loss']:.2f} -> "
                                          f"{v['final_loss']:.2f})" for k, v in results["training"].items()))
    lines.append("Failures: " + json.dumps({k: {a: b for a, b in v.items() if b} for k, v in res["failures"].items()}))
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
