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
from ..errors import InvalidInput
from ..fileio import read_jsonl, write_atomic
from ..routelm.model import set_threads
from ..routelm.train import CAP_FACTOR
from ..semantic.dataset import build_dataset
from ..semantic.evaluate import BOOTSTRAP_RESAMPLES, evaluate, table_figure
from ..twin.model import Twin
from .config import _progress, preset_of
from .figures import _plot_loss

TABLE1_BUILTINS = ("oracle", "shortest", "paper", "greedy")
BUILTIN_NAMES = {"oracle": "oracle (exact inverse-signal search)", "shortest": "shortest route",
                 "paper": "paper's Algorithm 1", "greedy": "greedy signal-following"}  # their rows' labels


ROW_KEYS = ("coverage", "optimality", "success", "edit_distance", "frechet_m", "n", "coverage_ci95", "success_ci95",
            "optimality_ci95", "edit_distance_ci95", "exact_share", "capped")


def _row(row: dict, name: str, study: str | None = None) -> dict:
    out = {"model": name, **{k: row.get(k) for k in ROW_KEYS}}
    if study:
        out["study"] = study
    return out


def check_complete(runs: dict, allow_capped: bool) -> list[str]:
    """The variants whose training stopped on the wall-clock safety net (``capped`` in run.json:
    fewer steps than the preset plans); InvalidInput naming them unless ``allow_capped``, since such
    a model is not the preset's and its scores would depend on the machine's speed."""
    capped = [v for v, r in runs.items() if r.get("capped", r.get("stopped_on_time"))]
    if capped and not allow_capped:
        parts = [f"'{v}' stopped at step {runs[v].get('steps')} of {runs[v].get('steps_planned') or 'its plan'} ("
                 + (f"{runs[v]['cap_minutes']:g} min cap)" if runs[v].get("cap_minutes") else "its time cap)")
                 for v in capped]
        raise InvalidInput("the route model " + "; ".join(parts) + " on the training safety cap, so it is not "
                           "the preset's model and will not be scored; train it again on a less busy machine "
                           "(a new --out, or delete its models/ directory), or pass --allow-capped to score it "
                           "anyway (the report then says so)")
    return capped


def _decoding(kw: dict, beam: int) -> str:
    """How a row decodes, in words (``model_rows``): free, waypoints + planner, or the constrained
    search (beam B, A*, draws alone) with its draws; the draws rows answer with the least ``J`` of their
    candidates (the scoring objective selects)."""
    dec = kw["decoding"]
    if dec == "constrained":
        search, n = kw.get("search", "beam"), kw.get("samples", 0)
        text = {"beam": f"constrained beam {beam}", "astar": "constrained A*", "draws": "constrained"}[search]
        if n:
            text += (f" {n} draws only" if search == "draws" else f" + {n} draws") + ", best by J"
    else:
        text = {"waypoints": "waypoints + planner"}.get(dec, dec)
    return text + (", no system prompt" if kw.get("system") is False else "")


def model_rows(cfg, twin, labels: list[tuple[str, dict]], by_name: dict, split: str, seed: int | None = None) -> list[dict]:
    """The ``model_rows`` of results.json (one per scored row, the issue's contract): ``{model,
    decoding, split, area, seed, n, coverage, coverage_ci95, success, success_ci95, optimality,
    edit_distance, exact_share}`` plus ``label`` (the row's name in Table I / the ablations). ``model``:
    the trained variant (full, no_system, shortest_targets), ``untuned``, or a built-in row's name
    (decoding ``builtin``); ``area``: the twin's name; ``seed``: the training seed (default the run's);
    ``exact_share``: A* rows only, else None."""
    out = []
    for label, kw in labels:
        row = by_name[label]
        out.append({"model": kw.get("model", "builtin"), "decoding": _decoding(kw, cfg.beam) if "decoding" in kw
                    else "builtin", "split": split, "area": twin.manifest.get("name", "twin"),
                    "seed": cfg.seed if seed is None else seed,
                    "n": row["n"], "coverage": row["coverage"], "coverage_ci95": row.get("coverage_ci95"),
                    "success": row["success"], "success_ci95": row.get("success_ci95"),
                    "optimality": row["optimality"], "edit_distance": row["edit_distance"],
                    "exact_share": row.get("exact_share"), "label": label})
    return out


def _split_pct(data_dir: Path) -> list[float]:
    """Train / validation / test shares of a dataset directory, percent of records."""
    n = [len(read_jsonl(data_dir / f"{k}.jsonl")) for k in ("train", "val", "test")]
    return [100 * k / sum(n) for k in n]


def step_model(cfg, twin, results):
    """Dataset, three trainings (full, no instruction, shortest-only targets), Table I, ablations.
    A model stopped on its training safety cap is refused (:func:`check_complete`) unless
    ``cfg.allow_capped``."""
    t0 = time.perf_counter()
    data = cfg.out / "dataset"
    build_dataset(twin, pairs=cfg.dataset_pairs, seed=cfg.seed, out=data)
    t_data = time.perf_counter() - t0
    test = read_jsonl(data / "test.jsonl")[: cfg.model_queries]
    variants = {"full": data}
    for variant in ("no_system", "shortest_targets"):
        variants[variant] = cfg.out / f"dataset-{variant}"
        build_dataset(twin, pairs=cfg.dataset_pairs, seed=cfg.seed, out=variants[variant], variant=variant)
    t_data_all = time.perf_counter() - t0
    t_train = time.perf_counter()
    models = {variant: cfg.out / "models" / variant for variant in variants}
    runs = _train_all(cfg, twin, variants, models)
    t_train = time.perf_counter() - t_train
    capped = check_complete(runs, cfg.allow_capped)
    full = models["full"]
    # (row label, predict options); Table I rows first, then the ablation variants
    decodings = ("free", "constrained") if cfg.ablation_constrained else ("free",)
    runs_to_score = table1_runs(cfg, full)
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
    t_pred = time.perf_counter()
    preds, timings = _predict_rows(cfg, twin, test, runs_to_score)
    t_pred = time.perf_counter() - t_pred
    for label, pred in preds.items():  # per query, so that a failure can be named and rerun
        slug = "".join(ch if ch.isalnum() else "_" for ch in label).strip("_")
        write_atomic(cfg.out / "predictions" / f"{slug}.jsonl", "".join(json.dumps(p) + "\n" for p in pred))
    t_eval = time.perf_counter()
    ev = evaluate(twin, test, preds, builtin=TABLE1_BUILTINS)
    t_eval = time.perf_counter() - t_eval
    by_name = {row["model"]: row for row in ev["rows"]}
    names = BUILTIN_NAMES
    table1 = [_row(by_name[b], names[b]) for b in TABLE1_BUILTINS]
    table1 += [_row(by_name[label], label) for label, _ in runs_to_score[:n_table1]]
    ablations = []
    for study, ref, label, _ in sorted(studies, key=lambda t: t[0]):
        ablations.append(_row(by_name[ref], f"full model ({ref.split(', ')[1]})", study))
        ablations.append(_row(by_name[label], label, study))
    variant_of = {str(d): v for v, d in models.items()}
    scored = [(b, {"model": b}) for b in TABLE1_BUILTINS] + [
        (label, {**kw, "model": "untuned" if kw.get("untuned") else variant_of[str(kw["model_dir"])]})
        for label, kw in runs_to_score]
    split = json.loads((data / "metadata.json").read_text())["split"]
    _plot_loss(models, cfg.out / "training_loss.png")
    table_figure(table1, cfg.out / "table1.png")
    results["model"] = {
        "dataset_pairs": cfg.dataset_pairs,
        "dataset_time_s": t_data,
        "n_test": len(test),
        "n_test_split": len(read_jsonl(data / "test.jsonl")),
        "split_pct": _split_pct(data),
        "split": split,
        "capped_models": capped,
        "ci": {"level_pct": 95, "resamples": BOOTSTRAP_RESAMPLES},
        "tuning": tuning_record(cfg),
        "preset": cfg.model_preset,
        "training": {v: {"seconds": r.get("train_seconds"), "first_loss": r.get("first_loss"),
                         "final_loss": r.get("final_loss"), "n_params": r.get("n_params"), "steps": r.get("steps"),
                         "steps_planned": r.get("steps_planned"), "capped": bool(r.get("capped"))}
                     for v, r in runs.items()},
        "predict_time_s": timings,
        "step_s": {"datasets": t_data_all, "training": t_train, "predicting": t_pred, "scoring": t_eval},
        "beam": cfg.beam,
        "samples": cfg.samples,
        "astar": cfg.astar,
        "astar_passes": list(routelm.decode.ASTAR_PASSES),
        "decode_time_limit_s": cfg.decode_time_limit_s,
        "unfamiliar_limit_s": cfg.unfamiliar_limit_s,
        "table1": table1,
        "ablations": ablations,
        "failures": ev["failures"],
        # per row, the invalid answers that revisit one of their own waypoints (a walk in a loop)
        "revisits": {names.get(row["model"], row["model"]): row["revisits"] for row in ev["rows"] if row.get("revisits")},
        "figures": ["table1.png", "training_loss.png"],
    }
    rename = {b: names[b] for b in TABLE1_BUILTINS}
    results["model_rows"] = model_rows(cfg, twin, [(rename.get(label, label), kw) for label, kw in scored],
                                       {rename.get(r["model"], r["model"]): r for r in ev["rows"]}, split.get("rule"))


#: the rows of Table I that step 8 scores again for every training seed and on the region split
MAIN_ROWS = ("route model, free decoding", "route model, constrained decoding",
             "route model, constrained, A* (most likely route)", "route model, waypoints + planner")


def table1_runs(cfg, full) -> list[tuple[str, dict]]:
    """Table I's route-model rows for the model directory ``full``: ``(label, predict options)``."""
    runs_to_score = [
        ("route model, free decoding", dict(model_dir=full, decoding="free")),
        ("route model, constrained decoding", dict(model_dir=full, decoding="constrained")),
    ]
    if cfg.astar:
        runs_to_score.append(("route model, constrained, A* (most likely route)",
                              dict(model_dir=full, decoding="constrained", search="astar")))
    if cfg.samples:  # the draws join the best route of the search the run uses; beside it, the draws alone
        first, search = ("A*", "astar") if cfg.astar else ("beam", "beam")
        runs_to_score.append((f"route model, constrained, {first} + {cfg.samples} draws, best by J",
                              dict(model_dir=full, decoding="constrained", samples=cfg.samples, search=search)))
        runs_to_score.append((f"route model, constrained, {cfg.samples} draws only, best by J",
                              dict(model_dir=full, decoding="constrained", samples=cfg.samples, search="draws")))
    runs_to_score += [
        ("route model, waypoints + planner", dict(model_dir=full, decoding="waypoints")),
        ("untuned model, free decoding", dict(model_dir=full, decoding="free", untuned=True, unfamiliar=True)),
    ]
    if cfg.untuned_constrained:
        runs_to_score.append(("untuned model, constrained decoding",
                              dict(model_dir=full, decoding="constrained", untuned=True, unfamiliar=True)))
    return runs_to_score


def tuning_record(cfg) -> list[dict]:
    """What each decoding constant, cap and preset of the route-model rows was chosen on (results.json
    ``model.tuning``, the report's table), as recorded in the project's history: ``constant``,
    ``value`` (a number, a list of numbers, or words), ``chosen_on`` (``test``, ``validation`` or
    ``none``: set by hand, not from scores) and ``how`` (in words, no digits: the report's numbers all
    come from results). The constants marked ``test`` were chosen before the validation split
    existed, on test queries of the former split by pair; ``benchmarks/tune_decoding.py`` picks them
    on ``val.jsonl`` instead."""
    pair_test = "the first {} test queries of the former split by pair (default twin, full model)"
    recheck = "; re-check on val.jsonl with benchmarks/tune_decoding.py"
    full = not cfg.quick
    return [
        {"constant": "A* passes (nats per cell to go)", "value": list(routelm.decode.ASTAR_PASSES),
         "chosen_on": "test", "how": pair_test.format("twenty") + recheck},
        {"constant": "length budget factor (x the largest training detour)", "value": routelm.decode.BUDGET_FACTOR,
         "chosen_on": "test", "how": pair_test.format("forty") + recheck},
        {"constant": "decoding cap per query (s)", "value": cfg.decode_time_limit_s or "none",
         "chosen_on": "test" if full else "none",
         "how": "the time per query measured on a full run over the test split by pair" if full
         else "quick mode: by hand, for the run's length"},
        {"constant": "cap of the rows read off their training (s)", "value": cfg.unfamiliar_limit_s,
         "chosen_on": "none", "how": "by hand, for run time (those rows score near zero at any cap)"},
        {"constant": "beam width", "value": cfg.beam, "chosen_on": "test" if full else "none",
         "how": "raised from four to eight between full runs scored on the test split by pair" if full
         else "quick mode: greedy with back-up, for run time"},
        {"constant": "draws, temperature", "value": [cfg.samples, 1.0], "chosen_on": "none",
         "how": "by hand (run time); temperature one is the model's own distribution"},
        {"constant": "training preset (architecture, epochs, augmentation)", "value": cfg.model_preset,
         "chosen_on": "test" if full else "none", "how": "by hand across earlier trainings whose rows were scored on the test split "
         "by pair; the map-agnostic flags (sight, move features, previous) kept after development runs on "
         "validation queries of the default twin and on queries of the two unseen areas (README); no "
         "selection on validation recorded" if full else "quick mode: the tiny preset made map-agnostic with "
         "sight, by hand, for run time (all three variants alike)"},
        {"constant": "unseen areas: pairs per area, queries scored", "value": [cfg.unseen_pairs,
                                                                              cfg.unseen_queries or "all"],
         "chosen_on": "none", "how": "by hand: the issue's limit on an adaptation's pairs; the queries for run time"},
        {"constant": "unseen areas: adaptation preset", "value": cfg.unseen_preset, "chosen_on": "none",
         "how": "by hand: one epoch, for the issue's budget of a few minutes of training" if full else
         "quick mode: the adapt schedule without recovery examples, for run time"},
        {"constant": "unseen areas: decoding cap per query (s)", "value": cfg.unseen_time_limit_s,
         "chosen_on": "none", "how": "by hand, for run time"},
        {"constant": "step 8: extra training seeds; region split", "value": [list(cfg.extra_seeds) or "none",
                                                                         "north-east quadrant" if cfg.region_split else "none"],
         "chosen_on": "none", "how": "by hand: the seeds after the run's own, and ctmap dataset's documented default box"},
        {"constant": "training safety cap (x the preset's time budget)", "value": CAP_FACTOR, "chosen_on": "none",
         "how": "a safety net, not a setting: a run it stops is refused (ctmap reproduce --allow-capped)"},
    ]


def _train_one(twin, variant: str, ddir, mdir, cfg, seed: int | None = None) -> tuple[str, dict]:
    seed = cfg.seed if seed is None else seed
    _progress(f"training the route model on the '{variant}' dataset ({cfg.model_preset} preset, seed {seed})")
    return variant, routelm.train(twin, ddir, mdir, preset=preset_of(cfg.model_preset), seed=seed,
                                  progress=_progress)


def _train_all(cfg, twin, variants: dict, models: dict, seeds: dict | None = None) -> dict:
    """The run records of the variants' trainings (``seeds``: a training seed per variant, default the
    run's), in ``cfg.train_workers`` processes (each trains one model at a time with its preset's
    threads; the same models as in this process, since training follows its steps alone) when the twin
    is on disk, else one after the other here."""
    seeds = seeds or {}
    jobs = [(variant, variants[variant], models[variant], seeds.get(variant)) for variant in variants]
    if cfg.train_workers <= 1 or twin.path is None:
        return dict(_train_one(twin, v, d, m, cfg, s) for v, d, m, s in jobs)
    with ProcessPoolExecutor(cfg.train_workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_train_one, str(twin.path), v, d, m, cfg, s) for v, d, m, s in jobs]
        return dict(f.result() for f in futures)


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
