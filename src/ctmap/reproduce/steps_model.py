"""Step 4 of the reproduction: the datasets, the route model's three trainings, and the composition
of Table I and the ablations (which rows, with which predict options); the rows are predicted here or
in worker processes.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .. import routelm
from ..fileio import read_jsonl, write_atomic
from ..routelm.model import set_threads
from ..semantic.dataset import build_dataset
from ..semantic.evaluate import evaluate, table_figure
from ..twin.model import Twin
from .config import _progress
from .figures import _plot_loss

TABLE1_BUILTINS = ("oracle", "shortest", "paper", "greedy")


def _row(row: dict, name: str, study: str | None = None) -> dict:
    out = {"model": name, **{k: row.get(k) for k in ("coverage", "optimality", "success", "edit_distance", "frechet_m", "n")}}
    if study:
        out["study"] = study
    return out


def _split_pct(data_dir: Path) -> list[float]:
    """Train / validation / test shares of a dataset directory, percent of records."""
    n = [len(read_jsonl(data_dir / f"{k}.jsonl")) for k in ("train", "val", "test")]
    return [100 * k / sum(n) for k in n]


def step_model(cfg, twin, results):
    """Dataset, three trainings (full, no instruction, shortest-only targets), Table I, ablations."""
    t0 = time.perf_counter()
    data = cfg.out / "dataset"
    build_dataset(twin, pairs=cfg.dataset_pairs, seed=cfg.seed, out=data)
    t_data = time.perf_counter() - t0
    test = read_jsonl(data / "test.jsonl")[: cfg.model_queries]
    variants = {"full": data}
    for variant in ("no_system", "shortest_targets"):
        variants[variant] = cfg.out / f"dataset-{variant}"
        build_dataset(twin, pairs=cfg.dataset_pairs, seed=cfg.seed, out=variants[variant], variant=variant)
    runs, models = {}, {}
    for variant, ddir in variants.items():
        models[variant] = cfg.out / "models" / variant
        _progress(f"training the route model on the '{variant}' dataset ({cfg.model_preset} preset)")
        runs[variant] = routelm.train(twin, ddir, models[variant], preset=cfg.model_preset, seed=cfg.seed,
                                      progress=_progress)
    full = models["full"]
    # (row label, predict options); Table I rows first, then the ablation variants
    decodings = ("free", "constrained") if cfg.ablation_constrained else ("free",)
    runs_to_score = [
        ("route model, free decoding", dict(model_dir=full, decoding="free")),
        ("route model, constrained decoding", dict(model_dir=full, decoding="constrained")),
    ]
    if cfg.astar:
        runs_to_score.append(("route model, constrained, A* (most likely route)",
                              dict(model_dir=full, decoding="constrained", search="astar")))
    if cfg.samples:  # the draws join the best route of the search the run uses
        first, search = ("A*", "astar") if cfg.astar else ("beam", "beam")
        runs_to_score.append((f"route model, constrained, least J of {first} + {cfg.samples} draws",
                              dict(model_dir=full, decoding="constrained", samples=cfg.samples, search=search)))
    runs_to_score += [
        ("route model, waypoints + planner", dict(model_dir=full, decoding="waypoints")),
        ("untuned model, free decoding", dict(model_dir=full, decoding="free", untuned=True, unfamiliar=True)),
    ]
    if cfg.untuned_constrained:
        runs_to_score.append(("untuned model, constrained decoding",
                              dict(model_dir=full, decoding="constrained", untuned=True, unfamiliar=True)))
    n_table1 = len(runs_to_score)
    studies = []  # (study, reference label, variant label, variant options)
    for dec in decodings:
        ref = f"route model, {dec} decoding"
        studies += [
            ("instruction tuning", ref, f"no instruction in training, {dec}",
             dict(model_dir=models["no_system"], decoding=dec, system=False)),
            ("signal encoding", ref, f"shortest-path targets, {dec}",
             dict(model_dir=models["shortest_targets"], decoding=dec)),
            ("system prompt", ref, f"no system prompt at inference, {dec}",
             dict(model_dir=full, decoding=dec, system=False, unfamiliar=True)),
        ]
    runs_to_score += [(label, kw) for _, _, label, kw in studies]
    preds, timings = _predict_rows(cfg, twin, test, runs_to_score)
    for label, pred in preds.items():  # per query, so that a failure can be named and rerun
        slug = "".join(ch if ch.isalnum() else "_" for ch in label).strip("_")
        write_atomic(cfg.out / "predictions" / f"{slug}.jsonl", "".join(json.dumps(p) + "\n" for p in pred))
    ev = evaluate(twin, test, preds, builtin=TABLE1_BUILTINS)
    by_name = {row["model"]: row for row in ev["rows"]}
    names = {"oracle": "oracle (exact inverse-signal search)", "shortest": "shortest route",
             "paper": "paper's Algorithm 1", "greedy": "greedy signal-following"}
    table1 = [_row(by_name[b], names[b]) for b in TABLE1_BUILTINS]
    table1 += [_row(by_name[label], label) for label, _ in runs_to_score[:n_table1]]
    ablations = []
    for study, ref, label, _ in sorted(studies, key=lambda t: t[0]):
        ablations.append(_row(by_name[ref], f"full model ({ref.split(', ')[1]})", study))
        ablations.append(_row(by_name[label], label, study))
    _plot_loss(models, cfg.out / "training_loss.png")
    table_figure(table1, cfg.out / "table1.png")
    results["model"] = {
        "dataset_pairs": cfg.dataset_pairs,
        "dataset_time_s": t_data,
        "n_test": len(test),
        "n_test_split": len(read_jsonl(data / "test.jsonl")),
        "split_pct": _split_pct(data),
        "split": json.loads((data / "metadata.json").read_text())["split"],
        "preset": cfg.model_preset,
        "training": {v: {"seconds": r.get("train_seconds"), "first_loss": r.get("first_loss"),
                         "final_loss": r.get("final_loss"), "n_params": r.get("n_params")} for v, r in runs.items()},
        "predict_time_s": timings,
        "beam": cfg.beam,
        "samples": cfg.samples,
        "astar": cfg.astar,
        "astar_passes": list(routelm.decode.ASTAR_PASSES),
        "decode_time_limit_s": cfg.decode_time_limit_s,
        "unfamiliar_limit_s": cfg.unfamiliar_limit_s,
        "table1": table1,
        "ablations": ablations,
        "failures": ev["failures"],
        "figures": ["table1.png", "training_loss.png"],
    }


@functools.lru_cache(maxsize=2)
def _load_twin(path: str):
    """A worker's twin, loaded once per process (every row of that worker shares it)."""
    return Twin.load(path)


def _predict_one(twin, test, label, kw, cfg) -> tuple[str, list, float]:
    if not hasattr(twin, "grid"):  # in a worker: its share of the cores, so that workers do not oversubscribe
        set_threads((os.cpu_count() or 1) // cfg.workers)
        twin = _load_twin(twin)
    kw = dict(kw)
    limit = cfg.decode_time_limit_s
    if kw.pop("untuned", False):  # same architecture and tokenizer, fresh weights of the run's seed
        kw["model"] = routelm.untuned_copy(routelm.load_model(kw["model_dir"]), seed=cfg.seed)
    if kw.pop("unfamiliar", False):  # the model reads what it was not trained on
        limit = min(limit or cfg.unfamiliar_limit_s, cfg.unfamiliar_limit_s)
    _progress(f"predicting: {label} ({len(test)} queries)")
    t1 = time.perf_counter()
    pred = routelm.predict(test, twin=twin, progress=_progress, beam=cfg.beam, time_limit_s=limit, **kw)
    return label, pred, time.perf_counter() - t1


def _predict_rows(cfg, twin, test, runs_to_score) -> tuple[dict, dict]:
    """Predictions and timings of every route-model row, in ``cfg.workers`` processes (each loads the
    twin and the model itself) when the twin is on disk, else here; same rows either way."""
    if cfg.workers <= 1 or twin.path is None:
        done = [_predict_one(twin, test, label, kw, cfg) for label, kw in runs_to_score]
    else:
        with ProcessPoolExecutor(cfg.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_predict_one, str(twin.path), test, label, kw, cfg) for label, kw in runs_to_score]
            done = [f.result() for f in futures]
    return {label: pred for label, pred, _ in done}, {label: sec for label, _, sec in done}
