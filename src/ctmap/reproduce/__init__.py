"""``ctmap reproduce``: the paper's experiments on the default twin, as one report.

Steps (each writes its numbers into ``results.json`` and its text into ``report.md``):

1. the twin (cached when present): study-area figure and RSS heat map (paper Figs. 2-3);
2. three named source-destination pairs (red, orange, purple) chosen to cross shadowed areas, routed
   by the strongest-signal objective and by shortest distance (paper Figs. 4-5, Table V);
3. connectivity-aware vs shortest routes over many random pairs, as distributions;
4. the dataset, the route model's training, Table I and the three ablations;
5. a live-update scenario (one BS off, an obstacle dropped) with the three routes re-planned;
6. timing: per-query latency per objective and the twin's build time.

Every number in ``report.md`` is formatted from ``results.json`` through :class:`Report`, so the two
cannot disagree; the test suite checks it.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CTMapError, InvalidQuery
from ..fileio import write_atomic
from ..jsonutil import json_default

# The paper's numbers, quoted for comparison (ctmap-paper.tex, Tables I-V and text).
PAPER = {
    "table1": [
        {"model": "Oracle Dijkstra (paper)", "coverage": 100.0, "optimality": 100.0, "success": 100.0, "edit_distance": 0.00},
        {"model": "Fine-tuned GPT-4o-mini (paper)", "coverage": 76.4, "optimality": 100.0, "success": 100.0, "edit_distance": 0.61},
        {"model": "Zero-shot GPT-4 (paper)", "coverage": 65.7, "optimality": 71.4, "success": 71.4, "edit_distance": 0.54},
    ],
    "table2_instruction": {"with": {"coverage": 103.9, "success": 100.0}, "without": {"coverage": 115.0, "success": 68.6}},
    "table3_signal": {"signal": {"coverage": 129.2, "edit_distance": 0.55}, "shortest_only": {"coverage": 73.7, "edit_distance": 0.54}},
    "table4_prompt": {"full": {"success": 94.0, "invalid": 6.0}, "no_system_prompt": {"success": 98.0, "invalid": 2.0}},
    "table5": [
        {"path": 1, "ctmap_mean": -43.2, "ctmap_std": 2.1, "baseline_mean": -52.8, "baseline_std": 3.4},
        {"path": 2, "ctmap_mean": -41.6, "ctmap_std": 1.7, "baseline_mean": -49.9, "baseline_std": 2.8},
        {"path": 3, "ctmap_mean": -45.0, "ctmap_std": 2.3, "baseline_mean": -46.2, "baseline_std": 2.4},
    ],
    "claims": {"cum_rss_ratio_max": 10.0, "mean_rss_gain_db_max": 9.0, "query_time_s": 0.3},
}

PAIR_NAMES = ("red", "orange", "purple")
PAIR_COLOURS = {"red": "#d62728", "orange": "#ff7f0e", "purple": "#9467bd"}
QUICK_RAYS_PER_BS = 2_000_000  # --quick: two fifths of the default 5e6 rays per BS
STRONG = "inverse-signal"


@dataclass
class ReproduceConfig:
    """Sizes of one reproduction run. ``quick`` fits the whole run in about 8 minutes on 2 cores
    (measured 500 s with another job beside it; its three tiny models train in 1-2 minutes each)."""

    out: Path
    quick: bool = False
    seed: int = 0
    twin_dir: Path | None = None
    random_pairs: int = 1000
    dataset_pairs: int = 1000
    model_preset: str = "default"
    latency_queries: int = 100
    model_queries: int | None = None  # test queries the route model is scored on (None: the whole split)
    ablation_constrained: bool = True  # also score the ablation variants with constrained decoding
    beam: int = 8  # constrained-decoding beam width (1 = greedy with back-up)
    # routes drawn from the model besides the beam's, for the row that answers with the cheapest
    # (0: no such row)
    samples: int = 16
    astar: bool = True  # a row with the A* search: the model's most likely route (``--search astar``)
    decode_time_limit_s: float | None = 40.0  # cap of constrained decoding per query (unfinished = failure)
    untuned_constrained: bool = True  # score the untuned model with constrained decoding too
    # cap per query of the rows that read a model off its training (the untuned model, the system
    # prompt dropped at inference): such a policy wanders until its cap or its length budget
    unfamiliar_limit_s: float = 6.0
    workers: int = 2  # processes predicting the route-model rows in parallel (1: in this process)

    @classmethod
    def make(cls, out, quick=False, seed=0, twin_dir=None) -> "ReproduceConfig":
        if quick:
            return cls(Path(out), True, seed, Path(twin_dir) if twin_dir else None, random_pairs=200,
                       dataset_pairs=300, model_preset="tiny", latency_queries=30, model_queries=3,
                       ablation_constrained=False, beam=1, samples=4, untuned_constrained=False,
                       decode_time_limit_s=10.0, workers=1)
        return cls(Path(out), False, seed, Path(twin_dir) if twin_dir else None)


# --------------------------------------------------------------------------- report plumbing
def lookup(results: dict, path: str):
    """Value at a dotted path of ``results`` (list items by index: ``rows.0.coverage``)."""
    cur = results
    for part in path.split("."):
        cur = cur[int(part)] if isinstance(cur, list) else cur[part]
    return cur


class Report:
    """Builds ``report.md`` whose every number is looked up in ``results`` (never typed in)."""

    def __init__(self, results: dict):
        self.results = results
        self.lines: list[str] = []

    def v(self, path: str, digits: int = 1) -> str:
        """Format the number at ``path`` with ``digits`` decimals."""
        value = lookup(self.results, path)
        if value is None:
            return "n/a"
        if isinstance(value, (int, np.integer)) and digits == 0:
            return str(int(value))
        return f"{float(value):.{digits}f}"

    def add(self, text: str = "") -> None:
        self.lines.append(text)

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        self.add("| " + " | ".join(header) + " |")
        self.add("|" + "|".join("---" for _ in header) + "|")
        for r in rows:
            self.add("| " + " | ".join(r) + " |")
        self.add()

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def _progress(msg: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- step 1: twin
def step_twin(cfg: ReproduceConfig, results: dict):
    from ..twin.model import Twin

    twin_dir = cfg.twin_dir or (cfg.out / "twin")
    if (twin_dir / "twin.json").exists():
        _progress(f"using cached twin at {twin_dir}")
        twin = Twin.load(twin_dir)
        cached = True
    else:
        from ..twin.build import build_twin
        from ..twin.radio import RTSettings

        _progress(f"building the default twin into {twin_dir}")
        settings = RTSettings(samples_per_tx=QUICK_RAYS_PER_BS) if cfg.quick else RTSettings()
        build_twin(out=twin_dir, settings=settings, progress=_progress)
        twin = Twin.load(twin_dir)
        cached = False
    info = twin.info()
    conv = info.get("convergence", {})
    results["twin"] = {
        "dir": str(twin_dir),
        "cached": cached,
        "nx": info["grid"]["nx"],
        "ny": info["grid"]["ny"],
        "cell_size_m": info["grid"]["cell_size_m"],
        "frequency_ghz": info["frequency_hz"] / 1e9,
        "n_bs": len(info["base_stations"]),
        "n_buildings": info.get("source", {}).get("buildings"),
        "walkable_pct": 100 * info["walkable_fraction"],
        "coverage_pct": 100 * info["coverage_fraction"],
        "coverage_raw_pct": 100 * conv["coverage_raw"] if conv.get("coverage_raw") is not None else None,
        "noise_db": (conv.get("noise") or {}).get("mean_abs_db"),
        "build_time_s": info.get("timings_s", {}).get("total_s"),
        "version": info["version"],
        "base_stations": info["base_stations"],
    }
    figs = twin_dir / "figures"
    for src, dst in (("study_area.png", "study_area.png"), ("rss_best.png", "heatmap.png")):
        shutil.copy(figs / src, cfg.out / dst)  # written with every build (ctmap.twin.figures)
    return twin


# --------------------------------------------------------------------------- step 2: named pairs
def random_walkable_pairs(grid, n: int, rng, min_dist_m: float = 0.0, max_dist_m: float = np.inf):
    """``n`` distinct pairs of walkable cell centres (metres) in the main connected component."""
    iy, ix = np.nonzero(grid.main_component)
    c = grid.cell_size
    pts = np.stack([(ix + 0.5) * c, (iy + 0.5) * c], axis=1)
    out, seen, tries = [], set(), 0
    while len(out) < n and tries < 200 * n:
        tries += 1
        a, b = rng.integers(0, len(pts), 2)
        d = float(np.hypot(*(pts[a] - pts[b])))
        if a == b or not (min_dist_m <= d <= max_dist_m) or (a, b) in seen:
            continue
        seen.add((a, b))
        out.append((tuple(pts[a]), tuple(pts[b])))
    return out


def choose_named_pairs(grid, rng, n_candidates: int = 60):
    """Three long pairs whose shortest route crosses the deepest shadows, spread over the map.

    Candidates are random pairs 250-650 m apart; each is scored by how much mean RSS the
    strongest-signal route gains over the shortest one; the best three with start points at least
    100 m apart are kept (deterministic for a seed).
    """
    span = min(grid.nx, grid.ny) * grid.cell_size
    cands = random_walkable_pairs(grid, n_candidates, rng, 0.4 * span, 1.1 * span)
    scored = []
    for s, d in cands:
        try:
            short = grid.route(s, d, objective="shortest")
            strong = grid.route(s, d, objective=STRONG)
        except CTMapError:
            continue
        scored.append((strong.stats["mean_rss_dbm"] - short.stats["mean_rss_dbm"], s, d))
    scored.sort(key=lambda t: -t[0])
    chosen: list = []
    for _gain, s, d in scored:
        if all(np.hypot(s[0] - cs[0], s[1] - cs[1]) > 100 for cs, _ in chosen):
            chosen.append((s, d))
        if len(chosen) == 3:
            break
    for _gain, s, d in scored:  # fewer than three spread-out pairs: fill with the next best
        if len(chosen) == 3:
            break
        if (s, d) not in chosen:
            chosen.append((s, d))
    return chosen


def step_pairs(cfg, twin, results, rng):
    grid = twin.grid()
    pairs = choose_named_pairs(grid, rng, n_candidates=30 if cfg.quick else 80)
    out = []
    routes = {}
    for name, (s, d) in zip(PAIR_NAMES, pairs):
        short = grid.route(s, d, objective="shortest")
        strong = grid.route(s, d, objective=STRONG)
        routes[name] = {"shortest": short, STRONG: strong}
        out.append({
            "name": name,
            "start_m": [float(s[0]), float(s[1])],
            "end_m": [float(d[0]), float(d[1])],
            "strong": {k: strong.stats[k] for k in ("length_m", "mean_rss_dbm", "std_rss_dbm", "min_rss_dbm", "cum_power_mw", "outage_share")},
            "shortest": {k: short.stats[k] for k in ("length_m", "mean_rss_dbm", "std_rss_dbm", "min_rss_dbm", "cum_power_mw", "outage_share")},
            "gain_db": strong.stats["mean_rss_dbm"] - short.stats["mean_rss_dbm"],
            "cum_ratio": strong.stats["cum_power_mw"] / max(short.stats["cum_power_mw"], 1e-300),
        })
    results["pairs"] = out
    _plot_named_routes(twin, routes, cfg.out / "routes.png", cfg.out / "profiles.png")
    return routes


# --------------------------------------------------------------------------- step 3: many pairs
def _dist(values) -> dict:
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "max": float(a.max()),
            "min": float(a.min()), "mean": float(a.mean())}


def step_gains(cfg, twin, results, rng):
    grid = twin.grid()
    pairs = random_walkable_pairs(grid, cfg.random_pairs, rng, 50.0)
    _progress(f"routing {len(pairs)} random pairs by shortest and {STRONG}")
    t0 = time.perf_counter()
    short = grid.route_many(pairs, objective="shortest")
    strong = grid.route_many(pairs, objective=STRONG)
    elapsed = time.perf_counter() - t0
    ratio, gain, worst, out_s, out_c, cost = [], [], [], [], [], []
    for a, b in zip(short, strong):
        if a is None or b is None:
            continue
        ratio.append(b.stats["cum_power_mw"] / max(a.stats["cum_power_mw"], 1e-300))
        gain.append(b.stats["mean_rss_dbm"] - a.stats["mean_rss_dbm"])
        worst.append(b.stats["min_rss_dbm"] - a.stats["min_rss_dbm"])
        out_s.append(100 * a.stats["outage_share"])
        out_c.append(100 * b.stats["outage_share"])
        cost.append(100 * (b.stats["length_m"] / max(a.stats["length_m"], 1e-9) - 1))
    results["gains"] = {
        "n_pairs": len(ratio),
        "route_time_s": elapsed,
        "cum_power_ratio": _dist(ratio),
        "mean_rss_gain_db": _dist(gain),
        "min_rss_gain_db": _dist(worst),
        "outage_pct_shortest": _dist(out_s),
        "outage_pct_strong": _dist(out_c),
        "length_cost_pct": _dist(cost),
        "share_pairs_gain_pct": 100 * float(np.mean(np.asarray(gain) > 0.05)),
    }
    _plot_gain_distributions(ratio, gain, cost, cfg.out / "gains.png")


# --------------------------------------------------------------------------- step 4: dataset + model
TABLE1_BUILTINS = ("oracle", "shortest", "paper", "greedy")


def _row(row: dict, name: str, study: str | None = None) -> dict:
    out = {"model": name, **{k: row.get(k) for k in ("coverage", "optimality", "success", "edit_distance", "frechet_m", "n")}}
    if study:
        out["study"] = study
    return out


def _split_pct(data_dir: Path) -> list[float]:
    """Train / test shares of a dataset directory, percent of records."""
    from ..semantic.dataset import read_jsonl

    n_train, n_test = (len(read_jsonl(data_dir / f"{k}.jsonl")) for k in ("train", "test"))
    return [100 * n_train / (n_train + n_test), 100 * n_test / (n_train + n_test)]


def step_model(cfg, twin, results):
    """Dataset, three trainings (full, no instruction, shortest-only targets), Table I, ablations."""
    from .. import routelm
    from ..semantic.dataset import build_dataset, read_jsonl
    from ..semantic.evaluate import evaluate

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
    from ..semantic.evaluate import table_figure

    table_figure(table1, cfg.out / "table1.png")
    results["model"] = {
        "dataset_pairs": cfg.dataset_pairs,
        "dataset_time_s": t_data,
        "n_test": len(test),
        "n_test_split": len(read_jsonl(data / "test.jsonl")),
        "split_pct": _split_pct(data),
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
    from ..twin.model import Twin

    return Twin.load(path)


def _predict_one(twin, test, label, kw, cfg) -> tuple[str, list, float]:
    from .. import routelm

    if not hasattr(twin, "grid"):  # in a worker: its share of the cores, so that workers do not oversubscribe
        from ..routelm.model import set_threads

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
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(cfg.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_predict_one, str(twin.path), test, label, kw, cfg) for label, kw in runs_to_score]
            done = [f.result() for f in futures]
    return {label: pred for label, pred, _ in done}, {label: sec for label, _, sec in done}


# --------------------------------------------------------------------------- step 5: live update
def step_update(cfg, twin, routes, results):
    from ..twin.model import Twin

    live_dir = cfg.out / "twin-live"
    if live_dir.exists():
        shutil.rmtree(live_dir)
    twin.save(live_dir) if twin.path is None else shutil.copytree(twin.path, live_dir)
    live = Twin.load(live_dir)
    red = routes["red"][STRONG]
    serving = live.serving_bs[red.cells[:, 1], red.cells[:, 0]]
    serving = serving[serving >= 0]
    bs_idx = int(np.bincount(serving).argmax()) if len(serving) else 0
    bs_name = live.base_stations[bs_idx].name
    mid = red.path_m[len(red.path_m) // 2]
    size = [8.0, 8.0, 4.0]  # a parked truck's footprint and height, metres
    events = [
        {"type": "disable_bs", "bs": bs_name},
        {"type": "add_obstacle", "name": "truck1", "box": {"center_m": [float(mid[0]), float(mid[1])], "size_m": size, "yaw_deg": 0.0}, "material": "metal"},
    ]
    from ..twin.updates import replan

    before = {name: rr[STRONG] for name, rr in routes.items()}
    log = []
    for ev in events:
        t0 = time.perf_counter()
        res = live.apply(ev)
        t_apply = time.perf_counter() - t0
        t0 = time.perf_counter()
        rep = replan(live, list(before.values()))
        t_replan = time.perf_counter() - t0
        log.append({"event": ev, "apply_s": t_apply, "replan_s": t_replan, "version": live.version,
                    "recomputed": res.get("recomputed") if isinstance(res, dict) else None})
    # the last re-plan's report holds the routes on the final version (no second search here)
    after = {n: row.get("route") for n, row in zip(before, rep["routes"])}
    results["update"] = {
        "bs_disabled": bs_name,
        "obstacle_center_m": [float(mid[0]), float(mid[1])],
        "obstacle_size_m": size,
        "events": log,
        "routes": [
            {"name": n, "before_length_m": before[n].stats["length_m"],
             "after_length_m": after[n]["stats"]["length_m"] if after[n] else None,
             "before_mean_rss_dbm": before[n].stats["mean_rss_dbm"],
             "after_mean_rss_dbm": after[n]["stats"]["mean_rss_dbm"] if after[n] else None,
             "changed": bool(row.get("changed")), "error": (row.get("error") or {}).get("code")}
            for n, row in zip(before, rep["routes"])
        ],
    }
    _plot_before_after(twin, live, {n: r.path_m for n, r in before.items()},
                       {n: np.asarray(a["path"]) for n, a in after.items() if a}, cfg.out / "update.png")


# --------------------------------------------------------------------------- step 6: timing
def step_timing(cfg, twin, results, rng):
    from ..routing import OBJECTIVES

    grid = twin.grid()
    pairs = random_walkable_pairs(grid, cfg.latency_queries, rng, 50.0)
    grid.route(*pairs[0], objective="shortest")  # warm-up (kernels compiled and cached)
    lat = {}
    for obj in OBJECTIVES:
        ts = []
        for s, d in pairs:
            t0 = time.perf_counter()
            try:
                grid.route(s, d, objective=obj)
            except CTMapError:
                continue
            ts.append(1000 * (time.perf_counter() - t0))
        lat[obj] = {"p50_ms": float(np.percentile(ts, 50)), "p95_ms": float(np.percentile(ts, 95)), "n": len(ts)}
    results["timing"] = {"latency": lat, "twin_build_s": results["twin"]["build_time_s"]}


# --------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _heatmap(ax, twin):
    """The twin's best-server RSS on a fixed -120..-40 dBm scale, with buildings and BS."""
    from ..routing.plot import draw_signal_map

    im = draw_signal_map(ax, twin.walkable, twin.rss_dbm, twin.cell_size, twin.base_stations, vmin=-120, vmax=-40)
    ax.set_xlabel("x (m, east)")
    return im


def _plot_named_routes(twin, routes: dict, path: Path, profiles_path: Path) -> None:
    """The three named pairs over the heat map (solid: strongest signal, dashed: shortest), and
    their RSS along distance (the paper's Figs. 4-5)."""
    from ..routing.geometry import step_lengths

    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.5, 7))
    im = _heatmap(ax, twin)
    for name, rr in routes.items():
        for obj, style in ((STRONG, "-"), ("shortest", "--")):
            xy = rr[obj].path_m
            ax.plot(xy[:, 0], xy[:, 1], style, color=PAIR_COLOURS[name], lw=2.2 if style == "-" else 1.4,
                    label=f"{name}: {'strongest signal' if obj == STRONG else 'shortest'}")
        ax.plot(*rr[STRONG].path_m[0], "o", color=PAIR_COLOURS[name], mec="k")
        ax.plot(*rr[STRONG].path_m[-1], "*", color=PAIR_COLOURS[name], mec="k", ms=12)
    ax.set_ylabel("y (m, north)")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    fig.colorbar(im, ax=ax, label="RSS (dBm)", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, len(routes), figsize=(5 * len(routes), 3.4), sharey=True, squeeze=False)
    for ax, (name, rr) in zip(axes[0], routes.items()):
        for obj, style in ((STRONG, "-"), ("shortest", "--")):
            r = rr[obj]
            dist = np.concatenate([[0.0], np.cumsum(step_lengths(r.cells, twin.cell_size))])
            ax.plot(dist, r.rss_dbm, style, color=PAIR_COLOURS[name], lw=1.2,
                    label=f"{'strongest' if obj == STRONG else 'shortest'} ({dist[-1]:.0f} m)")
        ax.set(title=f"{name} pair", xlabel="distance along route (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, frameon=False)
    axes[0][0].set_ylabel("RSS (dBm)")
    fig.tight_layout()
    fig.savefig(profiles_path, dpi=110)
    plt.close(fig)


def _plot_gain_distributions(ratio, gain_db, cost_pct, path: Path) -> None:
    """Histograms of cumulative-power ratio, mean-RSS gain and extra length over random pairs."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, data, label in zip(axes, (ratio, gain_db, cost_pct),
                               ("cumulative power ratio (strongest / shortest)", "mean RSS gain (dB)", "extra length (%)")):
        ax.hist(data, bins=30, color="#3b6fb6", edgecolor="white")
        ax.axvline(np.median(data), color="#d62728", lw=1.5, label=f"median {np.median(data):.2f}")
        ax.set_xlabel(label)
        ax.set_ylabel("pairs")
        ax.legend(frameon=False)
    if len(ratio) and max(ratio) / max(min(ratio), 1e-12) > 30:
        axes[0].set_xscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_loss(model_dirs: dict, path: Path) -> None:
    """Training-loss curves of the route models (one line per dataset variant, from M/loss.csv)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for variant, mdir in model_dirs.items():
        rows = [line.split(",") for line in (Path(mdir) / "loss.csv").read_text().splitlines()[1:] if line]
        losses = [float(r[1]) for r in rows]
        if losses:
            ax.plot(np.arange(1, len(losses) + 1), losses, label=variant)
    ax.set(xlabel="training step", ylabel="cross-entropy loss", yscale="log", title="Route model training")
    ax.grid(alpha=0.3)
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_before_after(twin, live, before: dict, after: dict, path: Path) -> None:
    """Heat map and strongest-signal routes (name -> N x 2 path in metres) before and after the
    live update, side by side."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), sharey=True)
    for ax, t, routes, title in ((axes[0], twin, before, "before"), (axes[1], live, after, "after")):
        im = _heatmap(ax, t)
        for name, xy in routes.items():
            ax.plot(xy[:, 0], xy[:, 1], color=PAIR_COLOURS.get(name, "w"), lw=2, label=name)
        ax.set_title(f"{title} (twin version {t.version})")
    axes[0].set_ylabel("y (m)")
    axes[1].legend(loc="upper right", fontsize=8)
    fig.colorbar(im, ax=axes, label="RSS (dBm)", shrink=0.85)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- report
def write_report(cfg: ReproduceConfig, results: dict) -> str:
    r = Report(results)
    r.add("# CTMap reproduction report")
    r.add()
    r.add(f"Run: {'quick' if cfg.quick else 'full'} mode, seed {r.v('run.seed', 0)}, total time "
          f"{r.v('run.total_s', 1)} s on {results['run']['machine']}.")
    r.add()
    r.add("```")
    r.add(results["run"]["command"])
    r.add("```")
    r.add()
    r.add("## 1. The digital twin (paper Figs. 2-3)")
    r.add()
    r.add(f"Area: {r.v('twin.nx', 0)} x {r.v('twin.ny', 0)} cells of {r.v('twin.cell_size_m', 1)} m, "
          f"{r.v('twin.n_buildings', 0)} buildings, {r.v('twin.n_bs', 0)} base stations at {r.v('twin.frequency_ghz', 2)} GHz. Walkable: "
          f"{r.v('twin.walkable_pct', 1)} % of cells; a ray reached {r.v('twin.coverage_raw_pct', 1)} % of walkable "
          f"cells ({r.v('twin.coverage_pct', 1)} % after the documented local averaging); mean noise against a "
          f"denser run {r.v('twin.noise_db', 2)} dB; built in "
          f"{r.v('twin.build_time_s', 1)} s.")
    r.add()
    r.add("![study area](study_area.png)")
    r.add()
    r.add("![RSS heat map](heatmap.png)")
    r.add()
    if "pairs" in results:
        _report_pairs(r, results)
    if "gains" in results:
        _report_gains(r, results)
    if "model" in results:
        _report_model(r, results)
    if "update" in results:
        _report_update(r, results)
    if "timing" in results:
        _report_timing(r, results)
    return r.text()


def _report_pairs(r: Report, results: dict) -> None:
    r.add("## 2. Three named routes (paper Figs. 4-5, Table V)")
    r.add()
    rows = []
    for i, p in enumerate(results["pairs"]):
        k = f"pairs.{i}"
        rows.append([p["name"],
                     f"({r.v(k + '.start_m.0', 0)}, {r.v(k + '.start_m.1', 0)}) to ({r.v(k + '.end_m.0', 0)}, {r.v(k + '.end_m.1', 0)})",
                     f"{r.v(k + '.strong.mean_rss_dbm')} ± {r.v(k + '.strong.std_rss_dbm')}",
                     f"{r.v(k + '.shortest.mean_rss_dbm')} ± {r.v(k + '.shortest.std_rss_dbm')}",
                     r.v(k + ".gain_db"),
                     r.v(k + ".cum_ratio", 2),
                     f"{r.v(k + '.strong.length_m', 0)} / {r.v(k + '.shortest.length_m', 0)}"])
    r.table(["pair", "from (m) to (m)", "CTMap RSS (dBm)", "shortest RSS (dBm)", "mean gain (dB)",
             "cum. power ratio", "length strong / shortest (m)"], rows)
    r.add("Paper, Table V (mean ± std, dBm):")
    r.add()
    r.table(["path", "CTMap", "baseline Dijkstra"],
            [[r.v(f"paper.table5.{i}.path", 0), f"{r.v(f'paper.table5.{i}.ctmap_mean')} ± {r.v(f'paper.table5.{i}.ctmap_std')}",
              f"{r.v(f'paper.table5.{i}.baseline_mean')} ± {r.v(f'paper.table5.{i}.baseline_std')}"] for i in range(3)])
    r.add("![routes](routes.png)")
    r.add()
    r.add("![RSS along the routes](profiles.png)")
    r.add()


def _report_gains(r: Report, results: dict) -> None:
    g = "gains"
    r.add(f"## 3. Connectivity-aware vs shortest over {r.v('gains.n_pairs', 0)} random pairs")
    r.add()
    r.table(["quantity", "median", "p90", "max", "paper"], [
        ["cumulative power ratio (x)", r.v(f"{g}.cum_power_ratio.median", 2), r.v(f"{g}.cum_power_ratio.p90", 2),
         r.v(f"{g}.cum_power_ratio.max", 2), f"up to {r.v('paper.claims.cum_rss_ratio_max', 0)}x"],
        ["mean RSS gain (dB)", r.v(f"{g}.mean_rss_gain_db.median"), r.v(f"{g}.mean_rss_gain_db.p90"),
         r.v(f"{g}.mean_rss_gain_db.max"), f"up to {r.v('paper.claims.mean_rss_gain_db_max', 0)} dB"],
        ["worst-case RSS gain (dB)", r.v(f"{g}.min_rss_gain_db.median"), r.v(f"{g}.min_rss_gain_db.p90"),
         r.v(f"{g}.min_rss_gain_db.max"), "-"],
        ["outage share, shortest (%)", r.v(f"{g}.outage_pct_shortest.median"), r.v(f"{g}.outage_pct_shortest.p90"),
         r.v(f"{g}.outage_pct_shortest.max"), "-"],
        ["outage share, strongest-signal (%)", r.v(f"{g}.outage_pct_strong.median"), r.v(f"{g}.outage_pct_strong.p90"),
         r.v(f"{g}.outage_pct_strong.max"), "-"],
        ["extra length (%)", r.v(f"{g}.length_cost_pct.median"), r.v(f"{g}.length_cost_pct.p90"),
         r.v(f"{g}.length_cost_pct.max"), "-"],
    ])
    r.add(f"The strongest-signal route improves the mean RSS on {r.v(f'{g}.share_pairs_gain_pct')} % of pairs.")
    r.add()
    r.add("![gain distributions](gains.png)")
    r.add()


def _report_update(r: Report, results: dict) -> None:
    u = results["update"]
    r.add("## 5. Live update: a base station off, an obstacle dropped")
    r.add()
    r.add(f"Switched off {u['bs_disabled']}, then dropped a metal box of {r.v('update.obstacle_size_m.0', 0)} m x "
          f"{r.v('update.obstacle_size_m.1', 0)} m x {r.v('update.obstacle_size_m.2', 0)} m at "
          f"({r.v('update.obstacle_center_m.0', 0)}, {r.v('update.obstacle_center_m.1', 0)}) m on the red route.")
    r.add()
    r.table(["event", "update (s)", "re-plan 3 routes (s)", "twin version"],
            [[ev["event"]["type"], r.v(f"update.events.{i}.apply_s", 3), r.v(f"update.events.{i}.replan_s", 3),
              r.v(f"update.events.{i}.version", 0)] for i, ev in enumerate(u["events"])])
    r.table(["route", "length before / after (m)", "mean RSS before / after (dBm)", "changed"],
            [[x["name"], f"{r.v(f'update.routes.{i}.before_length_m', 0)} / {r.v(f'update.routes.{i}.after_length_m', 0)}",
              f"{r.v(f'update.routes.{i}.before_mean_rss_dbm')} / {r.v(f'update.routes.{i}.after_mean_rss_dbm')}",
              "yes" if x["changed"] else "no"] for i, x in enumerate(u["routes"])])
    r.add("![before and after the update](update.png)")
    r.add()


def _report_timing(r: Report, results: dict) -> None:
    r.add("## 6. Timing")
    r.add()
    r.table(["objective", "p50 (ms)", "p95 (ms)"],
            [[obj, r.v(f"timing.latency.{obj}.p50_ms", 2), r.v(f"timing.latency.{obj}.p95_ms", 2)]
             for obj in results["timing"]["latency"]])
    r.add(f"Twin build: {r.v('timing.twin_build_s', 1)} s; routing preprocessing (landmark bounds, "
          f"bottleneck tree) {r.v('twin.routing_prepare_s', 1)} s. The paper reports below "
          f"{r.v('paper.claims.query_time_s', 1)} s per query on the same area size.")
    r.add()


def _report_model(r: Report, results: dict) -> None:
    m = results["model"]
    r.add("## 4. Route language model: Table I and ablations")
    r.add()
    r.add(f"Dataset: {r.v('model.dataset_pairs', 0)} pairs ({r.v('model.split_pct.0', 0)}/{r.v('model.split_pct.1', 0)} "
          f"split by pair), built in {r.v('model.dataset_time_s', 1)} s; "
          f"models scored on {r.v('model.n_test', 0)} of the {r.v('model.n_test_split', 0)} test queries; "
          f"{m['preset']} preset, trained in {r.v('model.training.full.seconds', 0)} s (loss "
          f"{r.v('model.training.full.first_loss', 2)} to {r.v('model.training.full.final_loss', 3)}).")
    r.add()
    r.add("Every model row reads the model step by step (decoding context `step`): before each move, the query "
          "and the current waypoint only, as in training (Markov attention: each waypoint reads the query and itself).")
    if m.get("decode_time_limit_s"):
        r.add()
        r.add(f"Constrained decoding was capped at {r.v('model.decode_time_limit_s', 0)} s per query (beam "
              f"{r.v('model.beam', 0)}); a route unfinished by then counts as a failure (wrong_endpoints).")
    if m.get("astar"):
        r.add()
        greedy = ", then ".join(f"{k:g}" for k in m.get("astar_passes", [0.0]) if k > 0) or "none"
        r.add("The row 'A* (most likely route)' decodes with `--search astar` instead of the beam: the model reads "
              "each waypoint alone (Markov attention), so a route's log-probability is a sum of move costs and its "
              "most likely route is a shortest path over the map's cells, found by greedy A* passes (heuristic "
              f"{greedy} nats per cell to go: a route within seconds) and then an exact one (Dijkstra) within the "
              "same cap; the answer is the exact route when it finishes in time, else the last greedy pass's. The "
              "model's probabilities alone choose; no planner cost enters.")
    if m.get("samples"):
        r.add()
        first = "A*" if m.get("astar") else "beam"
        r.add(f"The row 'least J of {first} + {r.v('model.samples', 0)} draws' answers each query with the cheapest, "
              f"under the query's objective, of the {first} route and "
              f"{r.v('model.samples', 0)} routes drawn from the model (temperature 1, the same constraints, within "
              "the same cap per query): the model writes every candidate; the objective, which the harness "
              "scores, only chooses among them. No planner enters.")
    if m.get("unfamiliar_limit_s"):
        r.add()
        r.add(f"Rows that read a model off its training (the untuned model; the system prompt dropped at "
              f"inference) were capped at {r.v('model.unfamiliar_limit_s', 0)} s per query: such a policy wanders "
              "until its cap or its length budget.")
    r.add()
    rows = []
    for i, row in enumerate(m["table1"]):
        k = f"model.table1.{i}"
        rows.append([row["model"], r.v(k + ".coverage"), r.v(k + ".optimality"), r.v(k + ".success"),
                     r.v(k + ".edit_distance", 2), r.v(k + ".frechet_m", 1)])
    for i, row in enumerate(PAPER["table1"]):
        k = f"paper.table1.{i}"
        rows.append([row["model"], r.v(k + ".coverage"), r.v(k + ".optimality"), r.v(k + ".success"),
                     r.v(k + ".edit_distance", 2), "-"])
    r.table(["model", "coverage (%)", "optimality (%)", "success (%)", "edit distance", "Fréchet (m)"], rows)
    if m.get("ablations"):
        rows = []
        for i, row in enumerate(m["ablations"]):
            k = f"model.ablations.{i}"
            rows.append([row["study"], row["model"], r.v(k + ".coverage"), r.v(k + ".success"),
                         r.v(k + ".edit_distance", 2)])
        r.table(["ablation", "variant", "coverage (%)", "success (%)", "edit distance"], rows)
        r.add(f"Paper: instruction tuning with/without {r.v('paper.table2_instruction.with.coverage')} / "
              f"{r.v('paper.table2_instruction.without.coverage')} coverage, {r.v('paper.table2_instruction.with.success')} / "
              f"{r.v('paper.table2_instruction.without.success')} % success; signal encoding vs shortest only "
              f"{r.v('paper.table3_signal.signal.coverage')} / {r.v('paper.table3_signal.shortest_only.coverage')} coverage; "
              f"system prompt full / none {r.v('paper.table4_prompt.full.success')} / "
              f"{r.v('paper.table4_prompt.no_system_prompt.success')} % success.")
        r.add()
    for fig in m.get("figures", []):
        r.add(f"![{fig}]({fig})")
        r.add()


# --------------------------------------------------------------------------- driver
def reproduce(out, quick: bool = False, seed: int = 0, twin_dir=None, steps=None, *, model_queries: int | None = None,
              beam: int | None = None, decode_limit_s: float | None = None, workers: int | None = None,
              samples: int | None = None) -> dict:
    """Run the reproduction into directory ``out``; return the results dict.

    ``steps`` (a set of names among twin, pairs, gains, model, update, timing) limits what runs;
    the twin is always loaded. ``model_queries``, ``beam``, ``decode_limit_s``, ``workers`` and
    ``samples`` override the mode's route-model settings (test queries scored, constrained beam
    width, decoding cap per query in seconds, prediction processes, draws of the least-J row; 0: no
    such row).
    """
    cfg = ReproduceConfig.make(out, quick, seed, twin_dir)
    extra = ""
    for name, val, flag in (("model_queries", model_queries, "--model-queries"), ("beam", beam, "--beam"),
                            ("decode_time_limit_s", decode_limit_s, "--decode-limit"), ("workers", workers, "--workers")):
        if val is not None:
            if not val > 0:
                raise InvalidQuery(f"{flag} must be positive, got {val}")
            setattr(cfg, name, val)
            extra += f" {flag} {val}"
    if samples is not None:
        if samples < 0:
            raise InvalidQuery(f"--samples must be 0 or more, got {samples}")
        cfg.samples = int(samples)
        extra += f" --samples {samples}"
    cfg.out.mkdir(parents=True, exist_ok=True)
    steps = set(steps or ("pairs", "gains", "model", "update", "timing"))
    unknown = steps - {"twin", "pairs", "gains", "model", "update", "timing"}
    if unknown:
        raise InvalidQuery(f"unknown reproduce steps {sorted(unknown)}")
    t_start = time.perf_counter()
    results: dict = {"paper": PAPER}
    cmd = "ctmap reproduce --out " + str(cfg.out) + (" --quick" if quick else "") + f" --seed {seed}" + extra
    results["run"] = {"command": cmd, "seed": seed, "quick": quick,
                      "machine": f"{platform.machine()} with {__import__('os').cpu_count()} cores"}
    rng = np.random.default_rng(seed)
    twin = step_twin(cfg, results)
    t0 = time.perf_counter()
    twin.grid().prepare()  # landmark bounds and bottleneck tree, once per twin (as the server does)
    results["twin"]["routing_prepare_s"] = time.perf_counter() - t0
    routes = None
    if "pairs" in steps or "update" in steps:
        _progress("step 2: three named pairs")
        routes = step_pairs(cfg, twin, results, rng)
    if "gains" in steps:
        _progress("step 3: gains over random pairs")
        step_gains(cfg, twin, results, np.random.default_rng(seed + 1))
    if "model" in steps:
        _progress("step 4: dataset, route model, Table I and ablations")
        step_model(cfg, twin, results)
    if "update" in steps:
        _progress("step 5: live update")
        step_update(cfg, twin, routes, results)
    if "timing" in steps:
        _progress("step 6: timing")
        step_timing(cfg, twin, results, np.random.default_rng(seed + 2))
    results["run"]["total_s"] = time.perf_counter() - t_start
    write_atomic(cfg.out / "results.json", json.dumps(results, indent=2, default=json_default))
    write_atomic(cfg.out / "report.md", write_report(cfg, results))
    _progress(f"report: {cfg.out / 'report.md'}")
    return results
