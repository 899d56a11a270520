"""Scale benchmark on the ``town`` scenario (Karhula, the whole test.osm.pbf, ~2.2 x 2.2 km at 1 m).

Usage::

    nice -n 15 .venv/bin/python benchmarks/scale.py --twin DIR --build          # build DIR, then measure
    .venv/bin/python benchmarks/scale.py --twin DIR                             # measure a built town twin
    .venv/bin/python benchmarks/scale.py --only trace,speedup --rays 5e6        # parts without a full build

Parts (``--only`` picks some; each prints its figure next to the peer measured in the same run, and the
issue's goal):

- ``build``: ``build_twin(DIR, scenario="town", workers=2)``: total seconds (goal <= 900), share of
  walkable cells a ray reached (goal >= 0.95), LOS check median (goal |x| <= 3 dB). Without ``--build``
  these are read from DIR's manifest (the build's own timings).
- ``trace``: one interior site traced over its window vs over the whole town plane, same rays and seed
  (the windowed trace's saving; peer = the whole-plane trace).
- ``speedup``: the BS stage on Dask, the ``--speedup-bs`` (8) most central windowed BS of the site plan
  traced by 1 worker, then by 2, each cluster started and its workers' scenes loaded first (goal >= 1.7x).
- ``memory``: peak resident memory of a fresh process that loads DIR and derives RSS, serving cell,
  SINR and the routing grid (goal <= 2 GB; peer = the bytes of the per-BS arrays alone).
- ``query``: inverse-signal queries between cells at least half the diagonal apart on the prepared grid,
  p50 (goal <= 0.5 s) against scipy's Dijkstra on the same explicit graph (goal >= 5x).
- ``batch``: ``route-batch`` on 2 local workers, pairs/s (goal >= 100; peer = in-process route_many).
- ``update``: a live add_obstacle (8 x 8 x 4 m metal box on a street) vs the full build's total seconds
  (goal <= 25 %), with the number of BS it re-traced.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

PARTS = ("build", "trace", "speedup", "memory", "query", "batch", "update")


def line(name: str, value: str, peer: str, goal: str, ok: bool | None) -> None:
    verdict = "" if ok is None else ("  [meets goal]" if ok else "  [MISSES goal]")
    print(f"{name:<28} {value:<34} peer: {peer:<40} goal: {goal}{verdict}", flush=True)


def progress(msg: str) -> None:
    print(f"  {time.strftime('%H:%M:%S')} {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- build
def part_build(a) -> dict:
    from ctmap.twin.build import build_twin
    from ctmap.twin.radio import RTSettings

    if a.build:
        st = RTSettings(samples_per_tx=int(a.rays))
        t0 = time.perf_counter()
        build_twin(a.twin, scenario="town", workers=a.workers, settings=st, progress=progress)
        wall = time.perf_counter() - t0
    else:
        wall = None
    m = json.loads((Path(a.twin) / "twin.json").read_text())
    tm = m["timings_s"]
    total = wall if wall is not None else tm["total_s"] + tm.get("figures_s", 0.0)
    cov = m["convergence"]["coverage_raw"]
    los = m["physics_check"]["median_diff_db"]
    n = len(m["base_stations"])
    tw = m.get("trace_windows", {})
    line("town build (2 workers)", f"{total:.0f} s ({n} BS)", f"trace stage {tm['trace_s']:.0f} s", "<= 900 s", total <= 900)
    per = tm.get("trace_per_bs_s") or {}
    if per and tm.get("trace_s"):
        line("BS stage parallelism", f"{sum(per.values()) / tm['trace_s']:.2f}x", "sum of task seconds / stage wall",
             "(the 'speedup' part measures 1 vs 2 workers)", None)
    line("walkable cells traced", f"{cov:.1%}", f"after post-processing {m['convergence']['coverage']:.1%}", ">= 95 %", cov >= 0.95)
    line("LOS check median", f"{los:+.2f} dB", "FSPL + TR 38.901 gain", "|x| <= 3 dB", abs(los) <= 3)
    if tw:
        line("cells traced (windows)", f"{tw['cells_traced'] / 1e6:.1f} M", f"whole plane per BS {tw['cells_whole_area'] / 1e6:.1f} M",
             "-", None)
        line("window edge best-server", f"max {tw['edge_best_share_max']:.1%}", "share of a window's border it serves", "near 0", None)
    return {"total_s": total}


# --------------------------------------------------------------------------- scene of the town
def town_scene(a):
    """(scene xml, scene, base stations, (W, H)) of the town, written to a temporary directory."""
    import pyrosm

    from ctmap.raster import rasterize_heights
    from ctmap.twin import osm as osmmod
    from ctmap.twin import radio, sites
    from ctmap.twin import scene as scenemod
    from ctmap.twin.build import SCENARIOS, _extent_window

    feats, _ = osmmod.read_pbf(pyrosm.get_data("test_pbf"))
    win = _extent_window(feats)
    b = osmmod.buildings_in_window(feats, win)
    W, H = win.width_m, win.height_m
    nx, ny = int(round(W)), int(round(H))
    work = Path(tempfile.mkdtemp(prefix="ctmap-scale-"))
    xml = scenemod.write_scene(work / "scene", b, (-40.0, -40.0, W + 40.0, H + 40.0))
    sc = scenemod.load(xml, 3.9e9)
    radio.configure_arrays(sc)
    height = rasterize_heights([x.polygon for x in b], [x.height_m for x in b], nx, ny, 1.0)
    bss = sites.plan_sites(height, 1.0, a.site_spacing or SCENARIOS["town"]["site_spacing_m"])
    return xml, sc, bss, (float(nx), float(ny)), work


def part_trace(a, town) -> None:
    from ctmap.twin import radio

    _, sc, bss, size, _ = town
    st = radio.RTSettings(samples_per_tx=int(a.rays))
    cx, cy = size[0] / 2, size[1] / 2
    b = min(bss, key=lambda s: (s.position_m[0] - cx) ** 2 + (s.position_m[1] - cy) ** 2)  # an interior site
    radio.trace_bs_window(sc, dataclasses.replace(b, trace_radius_m=20.0), size_m=size, cell_size=1.0, settings=st,
                          seed=1, samples=10_000)  # warm-up: kernels compiled
    t0 = time.perf_counter()
    iy0, ix0, w = radio.trace_bs_window(sc, b, size_m=size, cell_size=1.0, settings=st, seed=st.seed)
    tw = time.perf_counter() - t0
    t0 = time.perf_counter()
    full = radio.trace_bs(sc, dataclasses.replace(b, trace_radius_m=None), size_m=size, cell_size=1.0, settings=st,
                          seed=st.seed)
    tf = time.perf_counter() - t0
    inner = full[iy0:iy0 + w.shape[0], ix0:ix0 + w.shape[1]]
    outside = float(full.sum() - inner.sum()) / max(float(full.sum()), 1e-300)
    line("one BS trace, its window", f"{tw:.1f} s ({w.size / 1e6:.2f} M cells)", f"whole plane {tf:.1f} s "
         f"({full.size / 1e6:.2f} M cells)", f"{tf / tw:.2f}x faster", None)
    line("power outside the window", f"{outside:.2%} of its path gain", "whole-plane trace", "-", None)


def part_speedup(a, town) -> None:
    """The BS stage on 1 and on 2 workers: the cluster is started and each worker loads the scene
    (a warm-up task) before the clock starts, so the ratio is the tracing's; start-up is printed apart."""
    from ctmap.cluster import dask_client
    from ctmap.twin import radio
    from ctmap.twin.distbuild import trace_on_dask, trace_task

    xml, _, bss, size, work = town
    st = radio.RTSettings(samples_per_tx=int(a.rays), convergence_bs=-1)
    cx, cy = size[0] / 2, size[1] / 2
    sub = sorted(bss, key=lambda s: (s.position_m[0] - cx) ** 2 + (s.position_m[1] - cy) ** 2)[:a.speedup_bs]
    secs, start = {}, {}
    for w in (1, 2):
        t0 = time.perf_counter()
        with dask_client(w, None, progress) as client:
            tiny = dataclasses.replace(sub[0], trace_radius_m=10.0).to_dict()
            warm = [client.submit(trace_task, str(xml), 3.9e9, tiny, 0, list(size), 1.0,
                                  {**st.to_dict(), "samples_per_tx": 1000}, [0.0, 0.0, 0.0],
                                  str(work / f"warm{w}-{k}.npy"), pure=False) for k in range(4 * w)]
            client.gather(warm)
            start[w] = time.perf_counter() - t0
            t0 = time.perf_counter()
            trace_on_dask(xml, 3.9e9, sub, size_m=size, cell_size=1.0, settings=st, offset_m=(0.0, 0.0, 0.0),
                          work=work / f"w{w}", scheduler=client.scheduler.address, progress=progress)
            secs[w] = time.perf_counter() - t0
    line(f"BS stage, {len(sub)} BS, 2 workers", f"{secs[2]:.0f} s", f"1 worker {secs[1]:.0f} s",
         f">= 1.7x (got {secs[1] / secs[2]:.2f}x)", secs[1] / secs[2] >= 1.7)
    print(f"  not counted: cluster start-up and scene load {start[1]:.0f} s (1 worker), {start[2]:.0f} s (2 workers)")


# --------------------------------------------------------------------------- the built twin
_MEM = """
import resource, sys, time
from ctmap.twin.model import Twin
t0 = time.perf_counter()
t = Twin.load(sys.argv[1])
_ = t.rss_dbm, t.serving_bs, t.sinr_db, t.grid().route_cells
hwm = [int(x.split()[1]) * 1024 for x in open("/proc/self/status") if x.startswith("VmHWM:")]
peak = hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(t.path_gain.nbytes, peak, time.perf_counter() - t0)
"""  # VmHWM: this process's own peak (ru_maxrss keeps the forking parent's peak across exec)


def part_memory(a) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    out = subprocess.run([sys.executable, "-c", _MEM, a.twin], capture_output=True, text=True, env=env, check=True)
    arrays, peak, secs = out.stdout.split()[-3:]
    peak_gb = int(peak) / 2**30
    line("loaded town twin, peak RSS", f"{peak_gb:.2f} GB ({float(secs):.0f} s)", f"per-BS arrays {int(arrays) / 2**20:.0f} MB",
         "<= 2 GB", peak_gb <= 2)


def part_query(a, twin) -> None:
    import routing as rb  # benchmarks/routing.py: pairs, timing and the scipy peer

    grid = twin.grid()
    grid.prepare(("inverse-signal",))
    pairs = rb.random_pairs(grid, a.queries, seed=1, far=0.5)
    grid.route_cells(*pairs[0], "inverse-signal")
    ts, _, costs, _ = rb.time_queries(grid, pairs, "inverse-signal")
    build, sts, scost = rb.time_scipy(grid, pairs[:a.scipy_queries], "inverse-signal")
    p50, sp50 = float(np.median(ts)), float(np.median(sts))
    rel = max(abs(x - y) / max(abs(y), 1e-300) for x, y in zip(costs, scost))
    line("inverse-signal far query p50", f"{p50:.3f} s ({len(ts)} queries)", f"scipy Dijkstra {sp50:.3f} s "
         f"(+{build:.0f} s matrix)", f"<= 0.5 s and >= 5x (got {sp50 / p50:.1f}x)", p50 <= 0.5 and sp50 / p50 >= 5)
    print(f"  costs vs scipy: max relative difference {rel:.1e}")


def part_batch(a, twin) -> None:
    import batch as bb  # benchmarks/batch.py

    xy = bb.draw(twin, a.batch_sources, 20)
    ids = [f"p{i}" for i in range(len(xy))]
    t0 = time.perf_counter()
    twin.grid().route_many([((r[0], r[1]), (r[2], r[3])) for r in xy], objective="inverse-signal")
    peer = time.perf_counter() - t0
    _, secs, _ = bb.on_dask(a.twin, ids, xy, "inverse-signal", 2, mode="grid")
    line("route-batch grid, 2 workers", f"{len(xy) / secs:.0f} pairs/s", f"in-process route_many {len(xy) / peer:.0f} pairs/s",
         ">= 100 pairs/s", len(xy) / secs >= 100)
    if twin.has_network:  # the default mode of a twin with streets: one A* query per pair along them
        from network import query_points  # benchmarks/network.py: points within 5 m of random streets

        from ctmap.twin.planner import plan_routes

        xy = np.array([[*a, *b] for a, b in query_points(twin.network(), len(xy), 0)])
        t0 = time.perf_counter()
        for r in xy[:200]:
            plan_routes(twin, (r[0], r[1]), (r[2], r[3]), "inverse-signal", mode="network")[0].stats
        peer = min(200, len(xy)) / (time.perf_counter() - t0)
        _, secs, rows = bb.on_dask(a.twin, ids, xy, "inverse-signal", 2, mode="network")
        ok = sum(1 for r in rows if not r["error_code"])
        line("route-batch network, 2 w.", f"{len(xy) / secs:.0f} pairs/s ({ok}/{len(xy)} routed)",
             f"in-process plan_routes {peer:.0f} pairs/s", ">= 100 pairs/s", len(xy) / secs >= 100)


def part_update(a, twin, build_s: float | None) -> None:
    import updates as ub  # benchmarks/updates.py: routes and an open street spot

    from ctmap.twin.live import LiveTwin

    routes = [twin.route(p["start"], p["end"], objective="shortest") for p in ub.route_pairs(twin, 5)]
    cx, cy = ub.obstacle_on(twin, routes)
    live = LiveTwin(twin)
    ev = {"type": "add_obstacle", "name": "truck1", "box": {"center_m": [cx, cy], "size_m": [8, 8, 4]}, "material": "metal"}
    t0 = time.perf_counter()
    res = live.apply(ev, save=False)
    secs = time.perf_counter() - t0
    ref = build_s or twin.manifest["timings_s"]["total_s"]
    n = len(res["recomputed"]["traced_bs"])
    line("obstacle update", f"{secs:.0f} s ({n}/{twin.n_bs} BS re-traced)", f"full build {ref:.0f} s",
         f"<= 25 % (got {secs / ref:.0%})", secs / ref <= 0.25)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--twin", help="town twin directory (built with --build, else read)")
    ap.add_argument("--build", action="store_true", help="build the town twin into --twin first (about 15-25 min)")
    ap.add_argument("--only", default=",".join(PARTS), help=f"comma-separated parts: {', '.join(PARTS)}")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rays", type=float, default=5e6, help="rays per BS (the build's default 5e6)")
    ap.add_argument("--site-spacing", type=float, default=None, help="for trace/speedup (default: the scenario's)")
    ap.add_argument("--speedup-bs", type=int, default=8)
    ap.add_argument("--queries", type=int, default=20)
    ap.add_argument("--scipy-queries", type=int, default=3)
    ap.add_argument("--batch-sources", type=int, default=50)
    a = ap.parse_args(argv)
    parts = [p.strip() for p in a.only.split(",") if p.strip()]
    bad = set(parts) - set(PARTS)
    if bad:
        ap.error(f"unknown parts {sorted(bad)}; known: {', '.join(PARTS)}")
    needs_twin = {"build", "memory", "query", "batch", "update"} & set(parts)
    if needs_twin and not a.twin:
        ap.error(f"--twin DIR is needed for {', '.join(sorted(needs_twin))}")
    print(f"scale benchmark, parts {parts}, load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    build_s = None
    if "build" in parts:
        build_s = part_build(a)["total_s"]
    if {"trace", "speedup"} & set(parts):
        town = town_scene(a)
        try:
            if "trace" in parts:
                part_trace(a, town)
            if "speedup" in parts:
                part_speedup(a, town)
        finally:
            shutil.rmtree(town[4], ignore_errors=True)
    if "memory" in parts:
        part_memory(a)
    if {"query", "batch", "update"} & set(parts):
        from ctmap.twin.model import Twin

        twin = Twin.load(a.twin)
        if "query" in parts:
            part_query(a, twin)
        if "batch" in parts:
            part_batch(a, twin)
        if "update" in parts:
            part_update(a, twin, build_s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
