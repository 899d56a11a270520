"""Step 8 of the reproduction: do the route model's numbers hold over training seeds and on a part of
the map it never trained on?

- **Seeds.** The full variant is trained again with each seed of ``cfg.extra_seeds`` (step 4's dataset
  and preset; the seed sets initialisation, batching and the held-out records) and scored with the main
  rows of Table I (:data:`~ctmap.reproduce.steps_model.MAIN_ROWS`) on step 4's test queries. Every
  row's values over the seeds, step 4's included, go to ``results["general"]["seeds"]`` with their
  mean and sample standard deviation.
- **Region.** A dataset split by region (:func:`ctmap.semantic.dataset.build_dataset`,
  ``split="region"``: the map's north-east quadrant holds both ends of every test pair and no
  training endpoint) from step 4's pairs count and seed; the full variant trained on it and scored
  with the main rows and the built-in rows on its test queries.

Every scored row joins ``model_rows`` (its ``seed``, its ``split``). The step needs step 4 in the same
run (its dataset and its rows of seed ``cfg.seed``).
"""

from __future__ import annotations

import json
import time

import numpy as np

from ..fileio import read_jsonl
from ..semantic.dataset import build_dataset
from ..semantic.evaluate import evaluate
from .config import _progress
from .steps_model import (BUILTIN_NAMES, MAIN_ROWS, TABLE1_BUILTINS, _predict_rows, _row, _train_all, check_complete, model_rows,
                          table1_runs)

METRICS = ("coverage", "success", "optimality", "edit_distance")


def main_runs(cfg, model_dir) -> list[tuple[str, dict]]:
    """The main rows of Table I (those of :data:`MAIN_ROWS` this run scores) for ``model_dir``."""
    return [(label, kw) for label, kw in table1_runs(cfg, model_dir) if label in MAIN_ROWS]


def seed_summary(rows_by_seed: dict[int, dict]) -> dict:
    """``{seeds, <metric>: [values], <metric>_mean, <metric>_sd}`` of one row over the seeds
    (``rows_by_seed``: seed -> its row); the standard deviation is the sample one (n - 1), None for
    one seed or where a metric is undefined for some seed."""
    seeds = sorted(rows_by_seed)
    out: dict = {"seeds": seeds}
    for key in METRICS:
        vals = [rows_by_seed[s].get(key) for s in seeds]
        out[key] = vals
        ok = all(v is not None for v in vals)
        out[f"{key}_mean"] = float(np.mean(vals)) if ok and vals else None
        out[f"{key}_sd"] = float(np.std(vals, ddof=1)) if ok and len(vals) > 1 else None
    return out


def step_general(cfg, twin, results) -> None:
    """Extra training seeds of the full variant and the region split (module docstring); :func:`reproduce`
    runs it after step model, in the same run."""
    t0 = time.perf_counter()
    data = cfg.out / "dataset"
    variants, models, seeds = {}, {}, {}
    for s in cfg.extra_seeds:
        key = f"full-seed{s}"
        variants[key], models[key], seeds[key] = data, cfg.out / "models" / key, int(s)
    region_data = cfg.out / "dataset-region"
    if cfg.region_split:
        build_dataset(twin, pairs=cfg.dataset_pairs, seed=cfg.seed, out=region_data, split="region")
        variants["full-region"], models["full-region"] = region_data, cfg.out / "models" / "full-region"
    t_data = time.perf_counter() - t0
    t = time.perf_counter()
    runs = _train_all(cfg, twin, variants, models, seeds)
    t_train = time.perf_counter() - t
    capped = check_complete(runs, cfg.allow_capped)
    test = read_jsonl(data / "test.jsonl")[: cfg.model_queries]
    out: dict = {"extra_seeds": list(cfg.extra_seeds), "capped_models": capped,
                 "training": {k: {"seconds": r.get("train_seconds"), "final_loss": r.get("final_loss"),
                                  "steps": r.get("steps"), "seed": r.get("seed")} for k, r in runs.items()}}
    t = time.perf_counter()
    if seeds:
        out["seeds"] = _score_seeds(cfg, twin, test, models, seeds, results)
    if cfg.region_split:
        out["region"] = _score_region(cfg, twin, region_data, models["full-region"], results)
    out["step_s"] = {"datasets": t_data, "training": t_train, "predicting and scoring": time.perf_counter() - t}
    results["general"] = out


def _score_seeds(cfg, twin, test, models: dict, seeds: dict, results: dict) -> dict:
    """The main rows of every extra seed on step 4's test queries; summaries over all seeds."""
    jobs = [(f"{label} [seed {s}]", kw, label, s) for key, s in seeds.items() for label, kw in main_runs(cfg, models[key])]
    _progress(f"step 8: {len(jobs)} rows of {len(seeds)} more training seeds ({len(test)} queries each)")
    preds, _ = _predict_rows(cfg, twin, test, [(name, kw) for name, kw, _, _ in jobs])
    ev = evaluate(twin, test, preds)
    by_name = {row["model"]: row for row in ev["rows"]}
    split = (results["model"].get("split") or {}).get("rule")
    for name, kw, _, s in jobs:
        results["model_rows"] += model_rows(cfg, twin, [(name, {**kw, "model": "full"})], by_name, split, seed=s)
    area = twin.manifest.get("name", "twin")
    first = {r["label"]: r for r in results["model_rows"]
             if r["seed"] == cfg.seed and r["model"] == "full" and r["area"] == area and r["split"] == split}
    summary = {}
    for label, _ in main_runs(cfg, None):
        per_seed = {cfg.seed: first[label]} if label in first else {}
        per_seed.update({s: by_name[name] for name, _, lab, s in jobs if lab == label})
        summary[label] = seed_summary(per_seed)
    return summary


def _score_region(cfg, twin, region_data, model_dir, results: dict) -> dict:
    """The main rows and the built-in rows on the region split's test queries."""
    test = read_jsonl(region_data / "test.jsonl")[: cfg.model_queries]
    jobs = [(f"{label} [region split]", kw) for label, kw in main_runs(cfg, model_dir)]
    _progress(f"step 8: {len(jobs)} rows of the model trained on the region split ({len(test)} queries)")
    preds, _ = _predict_rows(cfg, twin, test, jobs)
    ev = evaluate(twin, test, preds, builtin=TABLE1_BUILTINS)
    by_name = {BUILTIN_NAMES.get(row["model"], row["model"]): row for row in ev["rows"]}
    split = json.loads((region_data / "metadata.json").read_text())["split"]
    labels = [(BUILTIN_NAMES[b], {"model": b}) for b in TABLE1_BUILTINS] + [(name, {**kw, "model": "full"})
                                                                           for name, kw in jobs]
    results["model_rows"] += model_rows(cfg, twin, labels, by_name, "region")
    return {"split": split, "n_test": len(test), "rows": [_row(by_name[name], name) for name, _ in labels],
            "failures": ev["failures"]}
