"""Routing benchmark: CTMap's compiled kernels against scipy.sparse.csgraph.dijkstra on the same costs.

Usage::

    .venv/bin/python benchmarks/routing.py [--twin DIR] [--pairs 200] [--big 5000] [--scipy-big]
                                           [--movingai] [--skip-big]

Two grids: the default twin (``--twin DIR`` or ``$CTMAP_TWIN``, else a synthetic 700 x 600 m city at 1 m with statistics
like the ray-traced campus twin: street blocks, ~35% built, 4 rooftop BS, shadowed "no ray" cells at
the -150 dBm floor) and a synthetic 5,000 x 5,000 city (25M cells). For each: per-query p50/p95 of
``Grid.route_cells`` for ``inverse-signal`` and ``shortest`` (and the other objectives at the twin
size) after landmark preprocessing, scipy's time per query on the same explicit graph (matrix build
timed separately), the ratio, a cost cross-check, 1,000 random pairs through ``route_many``, and the
peak memory of the routing process (the 25M part runs in its own process so its peak RSS is its own).
``--movingai`` also runs every problem of the Moving AI street scenarios and prints matched/total.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from ctmap.routing import Grid  # noqa: E402
from ctmap.routing.movingai import read_scen  # noqa: E402

C_LIGHT = 299_792_458.0


# ----------------------------------------------------------------------------- synthetic city
def city_walkable(nx: int, ny: int, rng) -> np.ndarray:
    """Street grid with blocks of 45-110 m; each block split into lots with buildings and gaps."""
    walk = np.ones((ny, nx), bool)

    def cuts(n):
        pos, out = 0, []
        while pos < n:
            street = int(rng.integers(8, 20))
            block = int(rng.integers(45, 110))
            out.append((pos + street, min(pos + street + block, n)))
            pos += street + block
        return out

    for x0, x1 in cuts(nx):
        for y0, y1 in cuts(ny):
            if x1 - x0 < 6 or y1 - y0 < 6 or rng.random() < 0.08:  # some open squares / parks
                continue
            lx = np.linspace(x0, x1, int(rng.integers(1, 4)) + 1).astype(int)
            ly = np.linspace(y0, y1, int(rng.integers(1, 4)) + 1).astype(int)
            for a0, a1 in zip(lx[:-1], lx[1:]):
                for b0, b1 in zip(ly[:-1], ly[1:]):
                    if rng.random() < 0.22:
                        continue  # courtyard / gap between buildings
                    g = rng.integers(2, 7, 4)
                    walk[b0 + g[2]:max(b0 + g[2], b1 - g[3]), a0 + g[0]:max(a0 + g[0], a1 - g[1])] = False
    return walk


def city_signal(walk: np.ndarray, rng, bs_per_km2: float = 9.5, freq_hz: float = 3.9e9, power_dbm: float = 40.0,
                floor_dbm: float = -150.0) -> np.ndarray:
    """Best-server RSS in dBm: rooftop BS at the campus twin's density (4 per 0.42 km^2), free-space
    loss, 1 dB per metre of building crossed (at most 55 dB; sampled on a coarse grid of at most 700
    cells a side, each BS within 900 m), 4 dB log-normal shadowing, and the floor value where the
    signal is below -106 dBm (standing in for a ray-traced twin's unreached cells)."""
    ny, nx = walk.shape
    f = max(1, int(math.ceil(max(nx, ny) / 700)))
    cw = walk[: ny // f * f, : nx // f * f].reshape(ny // f, f, nx // f, f).mean(axis=(1, 3))
    cny, cnx = cw.shape
    lam = C_LIGHT / freq_hz
    best = np.full((cny, cnx), -np.inf)
    n_bs = max(4, int(round(bs_per_km2 * nx * ny / 1e6)))
    reach = int(900 / f)
    for _ in range(n_bs):
        bx, by = rng.uniform(0.15, 0.85) * nx, rng.uniform(0.15, 0.85) * ny
        if n_bs > 4:
            bx, by = rng.uniform(0, nx), rng.uniform(0, ny)
        cx0, cy0 = max(0, int(bx / f) - reach), max(0, int(by / f) - reach)
        cx1, cy1 = min(cnx, int(bx / f) + reach), min(cny, int(by / f) + reach)
        xs, ys = (np.arange(cx0, cx1) + 0.5) * f, (np.arange(cy0, cy1) + 0.5) * f
        X, Y = np.meshgrid(xs, ys)
        d2 = np.hypot(X - bx, Y - by)
        blocked = np.zeros_like(d2)
        for t in np.linspace(0.03, 0.97, 16):
            px = np.clip(((bx + t * (X - bx)) / f).astype(int), 0, cnx - 1)
            py = np.clip(((by + t * (Y - by)) / f).astype(int), 0, cny - 1)
            blocked += 1.0 - cw[py, px]
        loss = 1.0 * np.minimum(blocked / 16 * d2, 55.0)
        rss = power_dbm + 20 * np.log10(lam / (4 * np.pi * np.hypot(d2, 24.0))) - loss
        np.maximum(best[cy0:cy1, cx0:cx1], rss, out=best[cy0:cy1, cx0:cx1])
    shadow = rng.normal(0, 4.0, (cny // 4 + 2, cnx // 4 + 2))
    from scipy import ndimage

    shadow = ndimage.zoom(shadow, (cny / shadow.shape[0], cnx / shadow.shape[1]), order=1)[:cny, :cnx]
    best = best + shadow
    best = np.where(best < -106.0, floor_dbm, best)  # unreached cells of a ray-traced twin
    full = np.repeat(np.repeat(best.astype(np.float32), f, axis=0), f, axis=1)
    out = np.full((ny, nx), floor_dbm, np.float32)
    out[: full.shape[0], : full.shape[1]] = full[:ny, :nx]
    return out


def synthetic_city(nx: int, ny: int, seed: int = 0) -> Grid:
    rng = np.random.default_rng(seed)
    walk = city_walkable(nx, ny, rng)
    return Grid(walk, city_signal(walk, rng), 1.0, floor_dbm=-150.0)


def load_default(twin_dir: str | None) -> tuple[Grid, str]:
    """The default-size grid: ``--twin DIR``, else ``$CTMAP_TWIN``, else the synthetic 700x600 city."""
    twin_dir = twin_dir or os.environ.get("CTMAP_TWIN")
    if twin_dir:
        from ctmap.twin.model import Twin

        t = Twin.load(twin_dir)
        return Grid.from_twin(t), f"twin {twin_dir} ({t.nx}x{t.ny})"
    return synthetic_city(700, 600, seed=1), "synthetic city 700x600 (no twin given)"


# ----------------------------------------------------------------------------- helpers
def random_pairs(grid: Grid, k: int, seed: int, far: float = 0.0):
    """``k`` random connected walkable cell pairs (at least ``far`` x diagonal apart). Connectivity
    is checked by a shortest query (no label array, so the 25M-cell memory peak stays routing's)."""
    rng = np.random.default_rng(seed)
    diag = math.hypot(grid.nx, grid.ny)
    out = []
    while len(out) < k:
        xs, ys = rng.integers(0, grid.nx, 2), rng.integers(0, grid.ny, 2)
        if not (grid.walkable[ys[0], xs[0]] and grid.walkable[ys[1], xs[1]]) or \
                math.hypot(xs[1] - xs[0], ys[1] - ys[0]) < far * diag:
            continue
        pair = ((int(xs[0]), int(ys[0])), (int(xs[1]), int(ys[1])))
        if grid.shortest_cells(*pair) is not None:
            out.append(pair)
    return out


def explicit_graph(grid: Grid, objective: str):
    """The same costs as an explicit scipy CSR matrix (edges from the movement rule, vectorised);
    ``balanced`` at lambda = 1, the default."""
    import scipy.sparse as sp

    walk = grid.walkable
    ny, nx = walk.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, ws = [], [], []
    A = grid.layer_inverse() if objective == "inverse-signal" else None
    B = 1.0 + grid.layer_weakness() if objective == "balanced" else None  # lambda = 1
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        ys0, ys1 = max(0, -dy), ny - max(0, dy)
        xs0, xs1 = max(0, -dx), nx - max(0, dx)
        a = walk[ys0:ys1, xs0:xs1]
        b = walk[ys0 + dy:ys1 + dy, xs0 + dx:xs1 + dx]
        ok = a & b
        if dx and dy:
            ok &= walk[ys0:ys1, xs0 + dx:xs1 + dx] & walk[ys0 + dy:ys1 + dy, xs0:xs1]
        u = idx[ys0:ys1, xs0:xs1][ok]
        v = idx[ys0 + dy:ys1 + dy, xs0 + dx:xs1 + dx][ok]
        rows.append(u)
        cols.append(v)
        step = grid.cell_size * (math.sqrt(2) if dx and dy else 1.0)
        if A is not None:
            ws.append(A[ys0 + dy:ys1 + dy, xs0 + dx:xs1 + dx][ok])
        elif B is not None:
            ws.append(step * B[ys0 + dy:ys1 + dy, xs0 + dx:xs1 + dx][ok])
        else:
            ws.append(np.full(len(u), step))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(ws)
    return sp.csr_matrix((w, (r, c)), shape=(nx * ny, nx * ny))


def pct(ts, q) -> float:
    return float(np.percentile(np.asarray(ts) * 1e3, q))


def time_queries(grid: Grid, pairs, objective: str):
    """Wall and CPU seconds per ``route_cells`` call (CPU time shows how much a busy machine adds)."""
    ts, cpu, costs, settled = [], [], [], []
    for s, d in pairs:
        t0, c0 = time.perf_counter(), time.process_time()
        r = grid.route_cells(s, d, objective)
        ts.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        costs.append(r.cost)
        settled.append(r.info.get("settled", 0))
    return ts, cpu, costs, settled


def time_scipy(grid: Grid, pairs, objective: str):
    from scipy.sparse.csgraph import dijkstra

    t0 = time.perf_counter()
    m = explicit_graph(grid, objective)
    build = time.perf_counter() - t0
    ts, costs = [], []
    for s, d in pairs:
        si, di = s[1] * grid.nx + s[0], d[1] * grid.nx + d[0]
        t0 = time.perf_counter()
        dist, _ = dijkstra(m, directed=True, indices=si, return_predecessors=True)
        ts.append(time.perf_counter() - t0)
        costs.append(float(dist[di]))
    return build, ts, costs


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ----------------------------------------------------------------------------- one grid
def bench_grid(grid: Grid, label: str, n_pairs: int, n_scipy: int, objectives, many: int, far: float,
               scipy: bool, prepare=("inverse-signal", "shortest", "balanced", "widest")) -> dict:
    tracemalloc.start()
    t0 = time.perf_counter()
    prep = grid.prepare(prepare)
    prep_s = time.perf_counter() - t0
    pairs = random_pairs(grid, n_pairs, seed=1, far=far)
    res = {"grid": label, "cells": grid.nx * grid.ny, "walkable": float(grid.walkable.mean()),
           "floor_share": float((grid.rss_dbm[grid.walkable] <= -150).mean()), "prepare_s": prep, "rows": []}
    grid.route_cells(*pairs[0], "inverse-signal")  # first call: loads the compiled kernels from cache
    for obj in objectives:
        ts, cpu, costs, settled = time_queries(grid, pairs, obj)
        row = {"objective": obj, "p50_ms": pct(ts, 50), "p95_ms": pct(ts, 95), "cpu_p50_ms": pct(cpu, 50),
               "settled": float(np.mean(settled))}
        if scipy and obj in ("inverse-signal", "shortest", "balanced"):
            build, sts, scost = time_scipy(grid, pairs[:n_scipy], obj)
            rel = max(abs(a - b) / max(abs(b), 1e-300) for a, b in zip(costs[:n_scipy], scost))
            row.update(scipy_p50_ms=pct(sts, 50), scipy_p95_ms=pct(sts, 95), scipy_build_s=build,
                       ratio=pct(sts, 50) / row["p50_ms"], max_rel_diff=rel)
        res["rows"].append(row)
    if many:
        mp_pairs = random_pairs(grid, many, seed=2)
        metres = [((a[0] + 0.5, a[1] + 0.5), (b[0] + 0.5, b[1] + 0.5)) for a, b in mp_pairs]
        for obj in ("inverse-signal", "shortest"):
            t0 = time.perf_counter()
            grid.route_many(metres, objective=obj)
            res[f"many_{obj}_s"] = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    res["traced_peak_mb"] = peak / 2**20
    res["peak_rss_mb"] = rss_mb()
    res["prepare_wall_s"] = prep_s
    res["load"], res["cores"] = os.getloadavg()[0], os.cpu_count()
    return res


def big_worker(size: int, n_pairs: int, scipy: bool, q) -> None:
    """The 25M-cell part in its own process, so ``ru_maxrss`` is this part's peak alone."""
    t0 = time.perf_counter()
    grid = synthetic_city(size, size, seed=3)
    gen_s = time.perf_counter() - t0
    base = rss_mb()
    res = bench_grid(grid, f"synthetic city {size}x{size}", n_pairs, 1 if scipy else 0,
                     ("inverse-signal", "shortest"), 0, 0.6, False, prepare=("inverse-signal",))
    res["generate_s"] = gen_s
    res["rss_before_routing_mb"] = base
    if scipy:  # afterwards, since scipy's matrix needs several GB
        pairs = random_pairs(grid, 1, seed=1, far=0.6)
        for row in res["rows"]:
            build, sts, _ = time_scipy(grid, pairs, row["objective"])
            row.update(scipy_p50_ms=pct(sts, 50), scipy_p95_ms=pct(sts, 95), scipy_build_s=build,
                       ratio=pct(sts, 50) / row["p50_ms"])
        res["peak_rss_with_scipy_mb"] = rss_mb()
    q.put(res)


def fresh_twin_worker(twin_dir: str, pairs, q) -> None:
    """``Twin.route`` as a new process sees it: load the twin, route ``pairs`` (inverse-signal, metres)
    with nobody calling ``prepare()``; the first route loads the stored tables or prepares and stores them."""
    from ctmap.twin.model import Twin

    t0 = time.perf_counter()
    twin = Twin.load(twin_dir)
    load_s = time.perf_counter() - t0
    metres = [((a[0] + 0.5) * twin.cell_size, (a[1] + 0.5) * twin.cell_size) for a, _ in pairs]
    ends = [((b[0] + 0.5) * twin.cell_size, (b[1] + 0.5) * twin.cell_size) for _, b in pairs]
    t0 = time.perf_counter()
    twin.route(metres[0], ends[0])
    first_s = time.perf_counter() - t0
    ts = []
    for s, d in zip(metres, ends):
        t0 = time.perf_counter()
        twin.route(s, d)
        ts.append(time.perf_counter() - t0)
    q.put({"load_s": load_s, "first_route_s": first_s, "tables": twin.grid().tables, "p50_ms": pct(ts, 50)})


def fresh_twin(twin_dir: str, pairs, prepared_p50_ms: float) -> dict:
    """Twice in new processes on a copy of the twin: without stored tables, then with the ones the first
    process stored; each p50 against the prepared benchmark's in the same run."""
    import shutil
    import tempfile

    ctx = mp.get_context("spawn")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "twin"
        shutil.copytree(twin_dir, copy, ignore=shutil.ignore_patterns("routing"))
        for run in ("no stored tables", "stored tables"):
            q = ctx.Queue()
            p = ctx.Process(target=fresh_twin_worker, args=(str(copy), pairs, q))
            p.start()
            res = q.get()
            p.join()
            res["ratio_to_prepared"] = res["p50_ms"] / prepared_p50_ms
            out[run] = res
    return out


def movingai() -> tuple[int, int, float]:
    data = ROOT.parent / "shared" / "external" / "movingai_street"
    matched = total = 0
    t0 = time.perf_counter()
    for mp_path in sorted(data.glob("*.map")):
        g = Grid.from_movingai(mp_path)
        for p in read_scen(data / f"{mp_path.name}.scen"):
            total += 1
            matched += abs(g.route_cells(p["start"], p["goal"], "shortest").cost - p["optimal"]) <= 1e-4
    return matched, total, time.perf_counter() - t0


def print_table(res: dict) -> None:
    print(f"\n## {res['grid']}: {res['cells']:,} cells, {res['walkable']:.0%} walkable, "
          f"{res['floor_share']:.1%} of walkable cells at the no-ray floor")
    print(f"preprocessing (ALT landmarks; bottleneck tree for widest): " + ", ".join(f"{k} {v:.2f} s" for k, v in res["prepare_s"].items()))
    print(f"{'objective':<16}{'p50 ms':>9}{'p95 ms':>9}{'cpu p50':>9}{'settled':>11}{'scipy p50':>11}{'scipy p95':>11}"
          f"{'ratio':>8}{'build s':>9}{'max rel diff':>14}")
    for r in res["rows"]:
        sp_cols = (f"{r['scipy_p50_ms']:>11.1f}{r['scipy_p95_ms']:>11.1f}{r['ratio']:>7.1f}x{r['scipy_build_s']:>9.2f}"
                   if "scipy_p50_ms" in r else f"{'-':>11}{'-':>11}{'-':>8}{'-':>9}")
        diff = f"{r['max_rel_diff']:>14.1e}" if "max_rel_diff" in r else f"{'-':>14}"
        print(f"{r['objective']:<16}{r['p50_ms']:>9.2f}{r['p95_ms']:>9.2f}{r['cpu_p50_ms']:>9.2f}"
              f"{r['settled']:>11.0f}{sp_cols}{diff}")
    for k in ("many_inverse-signal_s", "many_shortest_s"):
        if k in res:
            print(f"1,000 random pairs, {k[5:-2]}: {res[k]:.2f} s (route_many)")
    print(f"machine load average while running: {res['load']:.1f} on {res['cores']} cores")
    print(f"peak memory: traced numpy {res['traced_peak_mb']:.0f} MB, process RSS {res['peak_rss_mb']:.0f} MB"
          + (f" (before routing {res['rss_before_routing_mb']:.0f} MB)" if "rss_before_routing_mb" in res else "")
          + (f", with scipy {res['peak_rss_with_scipy_mb']:.0f} MB" if "peak_rss_with_scipy_mb" in res else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--twin", help="twin directory for the default-size grid (else $CTMAP_TWIN, else a "
                    "synthetic 700x600 city)")
    ap.add_argument("--pairs", type=int, default=200, help="random queries per objective")
    ap.add_argument("--scipy-pairs", type=int, default=12, help="queries timed with scipy")
    ap.add_argument("--big", type=int, default=5000, help="side of the big synthetic grid")
    ap.add_argument("--big-pairs", type=int, default=5, help="far queries on the big grid")
    ap.add_argument("--skip-big", action="store_true")
    ap.add_argument("--skip-default", action="store_true")
    ap.add_argument("--scipy-big", action="store_true", help="also time scipy at the big size (needs ~6 GB)")
    ap.add_argument("--movingai", action="store_true", help="run every Moving AI street scenario")
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--network", metavar="TWIN", help="only network mode on this twin against networkx "
                                                      "(benchmarks/network.py)")
    a = ap.parse_args(argv)
    if a.network:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import network  # noqa: PLC0415  (the sibling benchmark)

        return network.main(["--twin", a.network])
    out = {}
    if not a.skip_default:
        grid, label = load_default(a.twin)
        objs = ("inverse-signal", "shortest", "balanced", "coverage", "widest", "paper")
        out["default"] = bench_grid(grid, label, a.pairs, a.scipy_pairs, objs, 1000, 0.0, True)
        print_table(out["default"])
        twin_dir = a.twin or os.environ.get("CTMAP_TWIN")
        if twin_dir:
            inv = next(r for r in out["default"]["rows"] if r["objective"] == "inverse-signal")
            out["fresh_twin"] = fresh_twin(twin_dir, random_pairs(grid, a.pairs, seed=1), inv["p50_ms"])
            print(f"\n## Twin.route on a freshly loaded twin (new process, nobody calls prepare()), inverse-signal, "
                  f"against route_cells after prepare() above ({inv['p50_ms']:.1f} ms p50)")
            for run, r in out["fresh_twin"].items():
                print(f"{run:<18} load {r['load_s']:.2f} s, first route {r['first_route_s']:.2f} s "
                      f"(tables {r['tables']['tables']}), p50 {r['p50_ms']:.1f} ms = {r['ratio_to_prepared']:.2f}x prepared")
        else:
            print("\n(fresh-twin figure skipped: it needs a twin directory, --twin DIR or $CTMAP_TWIN)")
        del grid
    if not a.skip_big:
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        p = ctx.Process(target=big_worker, args=(a.big, a.big_pairs, a.scipy_big, q))
        p.start()
        out["big"] = q.get()
        p.join()
        print_table(out["big"])
    if a.movingai:
        m, t, s = movingai()
        out["movingai"] = {"matched": m, "total": t, "seconds": s}
        print(f"\nMoving AI street scenarios, shortest within 1e-4 of the published optimum: {m}/{t} ({s:.1f} s)")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
