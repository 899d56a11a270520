"""The reproduction's routing steps, each writing its numbers into ``results``: the twin (loaded or
built), the three named pairs, the gains over random pairs, the live update, and the timing; and the
random pairs of walkable cells they draw.
"""

from __future__ import annotations

import shutil
import time

import numpy as np

from ..errors import CTMapError
from ..routing import OBJECTIVES
from ..twin.build import build_twin
from ..twin.live import LiveTwin
from ..twin.model import Twin
from ..twin.radio import RTSettings
from .config import PAIR_NAMES, QUICK_RAYS_PER_BS, STRONG, ReproduceConfig, _progress
from .figures import _plot_before_after, _plot_gain_distributions, _plot_named_routes


# --------------------------------------------------------------------------- step 1: twin
def step_twin(cfg: ReproduceConfig, results: dict):
    twin_dir = cfg.twin_dir or (cfg.out / "twin")
    if (twin_dir / "twin.json").exists():
        _progress(f"using cached twin at {twin_dir}")
        twin = Twin.load(twin_dir)
        cached = True
    else:
        _progress(f"building the default twin into {twin_dir}")
        # quick: fewer rays and no convergence check (a denser re-trace of one BS, a third of the build)
        settings = RTSettings(samples_per_tx=QUICK_RAYS_PER_BS, convergence_bs=-1) if cfg.quick else RTSettings()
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


# --------------------------------------------------------------------------- step 5: live update
def step_update(cfg, twin, routes, results):
    live_dir = cfg.out / "twin-live"
    if live_dir.exists():
        shutil.rmtree(live_dir)
    twin.save(live_dir) if twin.path is None else shutil.copytree(twin.path, live_dir)
    live = LiveTwin(live_dir)
    red = routes["red"][STRONG]
    serving = live.twin.serving_bs[red.cells[:, 1], red.cells[:, 0]]
    serving = serving[serving >= 0]
    bs_idx = int(np.bincount(serving).argmax()) if len(serving) else 0
    bs_name = live.twin.base_stations[bs_idx].name
    mid = red.path_m[len(red.path_m) // 2]
    size = [8.0, 8.0, 4.0]  # a parked truck's footprint and height, metres
    events = [
        {"type": "disable_bs", "bs": bs_name},
        {"type": "add_obstacle", "name": "truck1", "box": {"center_m": [float(mid[0]), float(mid[1])], "size_m": size, "yaw_deg": 0.0}, "material": "metal"},
    ]
    before = {name: rr[STRONG] for name, rr in routes.items()}
    log = []
    for ev in events:
        t0 = time.perf_counter()
        res = live.apply(ev)
        t_apply = time.perf_counter() - t0
        t0 = time.perf_counter()
        rep = live.replan(list(before.values()))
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
    _plot_before_after(twin, live.twin, {n: r.path_m for n, r in before.items()},
                       {n: np.asarray(a["path"]) for n, a in after.items() if a}, cfg.out / "update.png")


# --------------------------------------------------------------------------- step 6: timing
def step_timing(cfg, twin, results, rng):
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
