"""Step 7 of the reproduction: the full route model on areas it never trained on.

For each area of ``cfg.unseen_areas`` (:class:`~ctmap.reproduce.config.UnseenArea`): its twin, built
once under ``<out>/unseen/<key>/twin`` (reused when present, like step 1's), its dataset (the source
split), the full model of step 4 scored zero-shot (no retraining) with constrained A* on the area's
first test queries, the same model adapted to the area (``routelm.train(init_model=...)``, the
adaptation preset's schedule) into ``<out>/unseen/<key>/adapted`` and scored the same way, beside the
oracle, the shortest route and the paper's Algorithm 1 on the same queries. The zero-shot rows and the
adaptation run side by side in two processes when ``cfg.workers`` > 1 (the adapted rows follow the
adaptation in its process). Rows join ``results["model_rows"]``; ``results["unseen"]`` has the rest.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from .. import routelm
from ..errors import InvalidInput
from ..fileio import read_jsonl, write_atomic
from ..routelm.model import set_threads
from ..semantic.dataset import build_dataset
from ..semantic.evaluate import BOOTSTRAP_RESAMPLES, evaluate
from ..twin.build import build_twin
from ..twin.model import Twin
from ..twin.osm import scenario_file
from ..twin.radio import RTSettings
from .config import UnseenArea, _progress, preset_of
from .steps_model import _row, check_complete, model_rows

#: the reference rows scored beside the model on each unseen area
UNSEEN_BUILTINS = ("oracle", "shortest", "paper")
BUILTIN_NAMES = {"oracle": "oracle (exact inverse-signal search)", "shortest": "shortest route",
                 "paper": "paper's Algorithm 1"}


def _twin_dir(cfg, area: UnseenArea) -> Path:
    return area.twin_dir if area.twin_dir is not None else cfg.out / "unseen" / area.key / "twin"


def build_area(cfg, area: UnseenArea) -> Path:
    """Build the twin of a named ``area`` into ``<out>/unseen/<key>/twin`` (atomically), its progress
    lines marked with the area; returns the directory."""
    twin_dir = _twin_dir(cfg, area)
    source = dict(area.source)
    if "osm_scenario" in source:  # the extract itself, so the default rule places the BS (not the scenario's grid)
        source["osm"] = scenario_file(source.pop("osm_scenario"))
    settings = RTSettings(samples_per_tx=area.rays, max_depth=area.max_depth,
                          convergence_bs=0 if area.convergence else -1)
    _progress(f"building the twin of unseen area '{area.key}' into {twin_dir}")
    build_twin(out=twin_dir, settings=settings, progress=lambda m: _progress(f"[{area.key}] {m}"), figures=False,
               **source)
    return twin_dir


def start_builds(cfg):
    """Start building the unseen areas' twins that are not on disk, one after the other in one
    background process, so that the run's first steps go on meanwhile (step 1 traces on one thread:
    the second core is free); the same twins as built in step 7 (one-thread tracing is deterministic).
    Returns ``(pool, {key: future})``, or None when there is nothing to build or ``cfg.workers`` is 1;
    :func:`step_unseen` waits for them, and the caller shuts the pool down."""
    todo = [a for a in cfg.unseen_areas if a.twin_dir is None and not (_twin_dir(cfg, a) / "twin.json").exists()]
    if not todo or cfg.workers <= 1:
        return None
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    return pool, {a.key: pool.submit(build_area, cfg, a) for a in todo}


def area_twin(cfg, area: UnseenArea, pending=None) -> tuple[Twin, bool]:
    """The twin of ``area`` and whether it was on disk before this run: ``area.twin_dir`` as it is, else
    ``<out>/unseen/<key>/twin`` when it holds a twin (after waiting for its build in ``pending``, the
    futures of :func:`start_builds`, when it is one of them), else built there from ``area.source``."""
    twin_dir = _twin_dir(cfg, area)
    if pending and area.key in pending:
        pending[area.key].result()
        return Twin.load(twin_dir), False
    if (twin_dir / "twin.json").exists():
        if area.twin_dir is None:
            _progress(f"using cached twin of unseen area '{area.key}' at {twin_dir}")
        return Twin.load(twin_dir), True
    build_area(cfg, area)
    return Twin.load(twin_dir), False


def full_model(cfg) -> tuple[Path, dict]:
    """The full model of step 4 (``<out>/models/full``) and its run record; InvalidInput when it is not
    there, is not map-agnostic (it cannot read another twin) or stopped on its safety cap (unless
    ``cfg.allow_capped``)."""
    full = cfg.out / "models" / "full"
    if not (full / "run.json").is_file():
        raise InvalidInput(f"the unseen-area rows score the full route model of step 'model', and {full} holds "
                           "none: run step model first (--steps model,unseen, or all steps)")
    run = json.loads((full / "run.json").read_text())
    if not (run.get("preset") or {}).get("agnostic"):
        raise InvalidInput(f"the route model at {full} reads the absolute coordinates of its own twin, so it cannot "
                           "be scored on another area: train it with a map-agnostic preset (step model does, "
                           "into a new --out)")
    check_complete({"full": run}, cfg.allow_capped)
    return full, run


def _predict(twin, test, model_dir, cfg) -> tuple[list, float]:
    """Constrained A* predictions of ``model_dir`` on ``test`` (the unseen areas' cap per query)."""
    t = time.perf_counter()
    pred = routelm.predict(test, model_dir, decoding="constrained", search="astar", twin=twin, progress=_progress,
                           time_limit_s=cfg.unseen_time_limit_s)
    return pred, time.perf_counter() - t


def _in_worker(twin, threads: int):
    """A worker process's twin (loaded from its directory) on its share of the cores."""
    if isinstance(twin, (str, Path)):
        set_threads(threads)
        twin = Twin.load(twin)
    return twin


def _zero_shot(twin, test, full, cfg, threads: int = 1) -> tuple[list, float]:
    twin = _in_worker(twin, threads)
    _progress(f"predicting: full model, zero-shot on {twin.manifest.get('name', 'twin')} ({len(test)} queries)")
    return _predict(twin, test, full, cfg)


def _adapt(twin, data, adapted, full, test, cfg, threads: int | None = None) -> tuple[dict, list, float]:
    """Adapt ``full`` to the area (its train split), then predict with the adapted model."""
    twin = _in_worker(twin, threads or 1)
    _progress(f"adapting the full model to {twin.manifest.get('name', 'twin')} ({cfg.unseen_preset} preset)")
    run = routelm.train(twin, data, adapted, preset=preset_of(cfg.unseen_preset), init_model=full, seed=cfg.seed,
                        threads=threads, progress=_progress)
    _progress(f"predicting: full model adapted to {twin.manifest.get('name', 'twin')} ({len(test)} queries)")
    return (run, *_predict(twin, test, adapted, cfg))


def _score_area(cfg, twin, test, data, adapted, full) -> tuple[list, float, dict, list, float]:
    """Zero-shot predictions and seconds, the adaptation's run, adapted predictions and seconds; the
    zero-shot rows and the adaptation in two processes when ``cfg.workers`` > 1, else here."""
    if cfg.workers <= 1 or twin.path is None:
        zero, t_zero = _zero_shot(twin, test, full, cfg)
        run, done, t_done = _adapt(twin, data, adapted, full, test, cfg)
        return zero, t_zero, run, done, t_done
    share = max(1, (os.cpu_count() or 1) // 2)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        f_zero = pool.submit(_zero_shot, str(twin.path), test, full, cfg, share)
        f_adapt = pool.submit(_adapt, str(twin.path), data, adapted, full, test, cfg, share)
        (zero, t_zero), (run, done, t_done) = f_zero.result(), f_adapt.result()
    return zero, t_zero, run, done, t_done


def step_unseen(cfg, twin, results, builds=None) -> None:
    """Step 7: for each unseen area, the full model zero-shot and adapted, with reference rows (module
    docstring). ``twin`` is the area the model trained on (its name goes into the labels); ``builds``
    what :func:`start_builds` returned, when it was called."""
    full, full_run = full_model(cfg)
    trained_on = twin.manifest.get("name", "twin")
    areas, all_rows = [], []
    for area in cfg.unseen_areas:
        t0 = time.perf_counter()
        utwin, cached = area_twin(cfg, area, builds[1] if builds else None)
        t_twin = time.perf_counter() - t0
        name = utwin.manifest.get("name", area.key)
        if name == trained_on:
            _progress(f"note: unseen area '{area.key}' has the training twin's name '{name}'")
        base = cfg.out / "unseen" / area.key
        data, adapted = base / "dataset", base / "adapted"
        t1 = time.perf_counter()
        meta = build_dataset(utwin, pairs=cfg.unseen_pairs, seed=cfg.seed, out=data)
        t_data = time.perf_counter() - t1
        test_all = read_jsonl(data / "test.jsonl")
        test = test_all[: cfg.unseen_queries]
        if not test:
            raise InvalidInput(f"the dataset of unseen area '{area.key}' ({data}) has no test query: give it more "
                               "pairs (unseen_pairs)")
        _progress(f"unseen area '{area.key}' ({name}): {len(test)} queries, zero-shot and adapted")
        t3 = time.perf_counter()
        zero, t_zero, run, done, t_done = _score_area(cfg, utwin, test, data, adapted, full)
        t_models = time.perf_counter() - t3
        capped = check_complete({f"adapted to {name}": run}, cfg.allow_capped)
        labels = {"zero": f"full model, zero-shot on {name}", "adapted": f"full model adapted to {name}"}
        preds = {labels["zero"]: zero, labels["adapted"]: done}
        for key, pred in preds.items():
            slug = "".join(ch if ch.isalnum() else "_" for ch in key).strip("_")
            write_atomic(base / "predictions" / f"{slug}.jsonl", "".join(json.dumps(p) + "\n" for p in pred))
        t2 = time.perf_counter()
        ev = evaluate(utwin, test, preds, builtin=UNSEEN_BUILTINS)
        t_eval = time.perf_counter() - t2
        by_name = {BUILTIN_NAMES.get(r["model"], r["model"]): r for r in ev["rows"]}
        scored = [(BUILTIN_NAMES[b], {"model": b}) for b in UNSEEN_BUILTINS] + [
            (labels["zero"], {"model": "full", "decoding": "constrained", "search": "astar"}),
            (labels["adapted"], {"model": f"full, adapted to {name}", "decoding": "constrained", "search": "astar"})]
        rows = model_rows(cfg, utwin, scored, by_name, meta["split"].get("rule"))
        all_rows += rows
        info = utwin.info()
        areas.append({
            "key": area.key, "area": name, "twin_dir": str(utwin.path) if utwin.path else None, "cached": cached,
            "source": (utwin.manifest.get("source") or {}).get("kind"),
            "nx": info["grid"]["nx"], "ny": info["grid"]["ny"], "cell_size_m": info["grid"]["cell_size_m"],
            "n_bs": len(info["base_stations"]), "walkable_pct": 100 * info["walkable_fraction"],
            "build_time_s": info.get("timings_s", {}).get("total_s"), "twin_s": t_twin,
            "n_pairs": meta["pairs"], "n_train": meta["train"], "n_val": meta["val"], "n_test_split": len(test_all),
            "n_test": len(test), "split": meta["split"], "dataset_s": t_data,
            "adapted_dir": str(adapted), "init_model": run.get("init_model"), "capped": capped,
            "adaptation": {"seconds": run.get("train_seconds"), "steps": run.get("steps"),
                           "steps_planned": run.get("steps_planned"), "first_loss": run.get("first_loss"),
                           "final_loss": run.get("final_loss"), "n_train": run.get("n_train"),
                           "capped": bool(run.get("capped"))},
            "predict_time_s": {labels["zero"]: t_zero, labels["adapted"]: t_done}, "models_s": t_models,
            "scoring_s": t_eval,
            "rows": [_row(by_name[label], label) for label, _ in scored],
            "failures": ev["failures"],
        })
    results.setdefault("model_rows", []).extend(all_rows)
    results["unseen"] = {
        "trained_on": trained_on, "model_dir": str(full), "model_preset": cfg.model_preset,
        "model_train_seconds": full_run.get("train_seconds"), "adapt_preset": cfg.unseen_preset,
        "pairs": cfg.unseen_pairs,
        "queries": cfg.unseen_queries, "decode_time_limit_s": cfg.unseen_time_limit_s,
        "step_s": {k: sum(a[f] for a in areas) for k, f in (("twin", "twin_s"), ("datasets", "dataset_s"), (
            "zero-shot and adaptation", "models_s"), ("scoring", "scoring_s"))},
        "decoding": "constrained A*", "ci": {"level_pct": 95, "resamples": BOOTSTRAP_RESAMPLES}, "areas": areas,
    }

