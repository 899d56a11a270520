"""Live-update latency on the default twin, next to a full rebuild measured in the same run.

For each event kind (set_power, disable_bs, enable_bs, move_bs, add_obstacle, remove_obstacle) the
benchmark applies the event to the twin in memory (the Sionna scene already loaded; its one-off
load time is printed apart) and re-plans 10 active routes of mixed objectives
(``ctmap.twin.updates.replan``: the routing grid is rebuilt from the new maps, then each route is
searched again unless the update provably cannot change its optimum, ``kept``), then writes the new
version to disk (atomic directory replace, printed apart as ``save``). The peer is a full rebuild
of the same twin: same area, BS and ray settings, without the convergence check (a rebuild of the
maps), timed in the same process before and after the events (the peer is their mean; the CPU is
shared, so both samples are printed). The BS is moved twice (there and back).

Goals (issue "Live twin updates"): power / on-off + re-plan <= 100 ms; a moved BS <= 1/n_bs of a
full rebuild plus 20 %.

    .venv/bin/python benchmarks/updates.py                 # builds the default twin first
    .venv/bin/python benchmarks/updates.py --twin DIR      # an existing twin (copied; never changed)
    .venv/bin/python benchmarks/updates.py --twin DIR --power-only --rounds 7
                                   # only the power / on-off events (no ray tracing, no rebuild peer),
                                   # repeated; the table then gives medians over the rounds
    .venv/bin/python benchmarks/updates.py --twin DIR --power-only --rounds 7 --threads 1
                                   # the same with the routes re-planned one after another
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ctmap.raster import largest_component  # noqa: E402
from ctmap.twin.build import build_twin  # noqa: E402
from ctmap.twin.model import Twin  # noqa: E402
from ctmap.twin.radio import RTSettings  # noqa: E402
from ctmap.twin.updates import apply_event, replan, rt_scene  # noqa: E402


#: Objectives of the 10 active routes, cycled (as on screen: the strongest-signal route next to others).
OBJECTIVE_MIX = ("inverse-signal", "shortest", "widest", "coverage", "balanced")


def route_pairs(twin: Twin, n: int, seed: int = 0):
    """``n`` random (start, end) cell-centre pairs of the largest walkable area, >= 150 m apart."""
    iy, ix = np.nonzero(largest_component(twin.walkable))
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a, b = rng.integers(len(ix), size=2)
        if np.hypot(ix[a] - ix[b], iy[a] - iy[b]) * twin.cell_size >= 150:
            c = twin.cell_size
            out.append({"start": ((ix[a] + 0.5) * c, (iy[a] + 0.5) * c), "end": ((ix[b] + 0.5) * c, (iy[b] + 0.5) * c)})
    return out


def obstacle_on(twin: Twin, routes) -> list[float]:
    """A cell corner on the first route's middle with a 15 m open square around it (a parked truck)."""
    free = ndimage.binary_erosion(twin.walkable, np.ones((15, 15)))
    for r in routes:
        cells = r.cells[len(r.cells) // 4: 3 * len(r.cells) // 4]
        ok = [c for c in cells if free[c[1], c[0]]]
        if ok:
            return [float(v) for v in ok[len(ok) // 2]]
    raise SystemExit("no open spot on the routes for the obstacle")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--twin", type=Path, help="twin directory (default: build the default twin first)")
    ap.add_argument("--routes", type=int, default=10, help="active routes re-planned after each event")
    ap.add_argument("--power-only", action="store_true",
                    help="only set_power / disable_bs / enable_bs (no ray tracing, no rebuild peer)")
    ap.add_argument("--rounds", type=int, default=1, help="repeat the event sequence; medians are printed")
    ap.add_argument("--threads", type=int, default=None,
                    help="re-plan threads (default: CTMAP_THREADS, else up to 2; 1 = serial)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ctmap-bench-updates-"))
    try:
        if args.twin is None:
            print("building the default twin ...", flush=True)
            build_twin(work / "twin")
        else:
            shutil.copytree(args.twin, work / "twin")
        twin = Twin.load(work / "twin")
        n_bs = twin.n_bs
        print(repr(twin))

        settings = RTSettings.from_dict({**twin.manifest["raytracing"], "convergence_bs": -1})

        def rebuild() -> float:
            t = time.perf_counter()
            build_twin(None, size_m=tuple(twin.manifest["crs"]["window_size_m"]), bs=list(twin.base_stations),
                       settings=settings, figures=False)
            return time.perf_counter() - t

        full_a = rebuild() if not args.power_only else float("nan")
        print(f"full rebuild (same area, BS, {settings.samples_per_tx:.0e} rays/BS, no convergence check): {full_a:.2f} s")

        t = time.perf_counter()
        rt_scene(twin)
        print(f"scene load (once per process, cached): {time.perf_counter() - t:.2f} s")
        t = time.perf_counter()
        twin.grid().prepare()  # as the server does at start-up; updates inherit these bounds where exact
        print(f"routing preprocessing (once per twin): {time.perf_counter() - t:.2f} s")
        pairs = route_pairs(twin, args.routes)
        for k, p in enumerate(pairs):  # the routes on screen: a mix of objectives
            p["objective"] = OBJECTIVE_MIX[k % len(OBJECTIVE_MIX)]
        routes = [twin.route(p["start"], p["end"], objective=p["objective"]) for p in pairs]
        cx, cy = obstacle_on(twin, routes)
        b0 = twin.base_stations[0]
        x, y, z = b0.position_m
        moved = [min(twin.nx * twin.cell_size - 1, x + 12.0), y, z]
        events = [
            {"type": "set_power", "bs": b0.name, "power_dbm": b0.power_dbm - 6},
            {"type": "disable_bs", "bs": b0.name},
            {"type": "enable_bs", "bs": b0.name},
            {"type": "set_power", "bs": b0.name, "power_dbm": b0.power_dbm},  # back: the next round is alike
            {"type": "move_bs", "bs": b0.name, "position_m": moved},
            {"type": "move_bs", "bs": b0.name, "position_m": [x, y, z]},  # and back: a second sample
            {"type": "add_obstacle", "name": "truck1", "box": {"center_m": [cx, cy], "size_m": [8, 8, 4]},
             "material": "metal"},
            {"type": "remove_obstacle", "name": "truck1"},
        ]
        if args.power_only:
            events = [e for e in events if e["type"] in ("set_power", "disable_bs", "enable_bs")]
        rows = []
        for ev in events * max(1, args.rounds):
            t = time.perf_counter()
            res = apply_event(twin, ev)
            t_upd = time.perf_counter() - t
            t = time.perf_counter()
            rep = replan(twin, routes, threads=args.threads)
            t_replan = time.perf_counter() - t
            t = time.perf_counter()
            twin.save(work / "twin")
            t_save = time.perf_counter() - t
            kept = sum("kept" in r for r in rep["routes"])
            rows.append((ev["type"], t_upd, t_replan, t_save, rep["changed"], kept,
                         f"{res['recomputed']['what']}; grid {rep['timings_s']['grid_s'] * 1e3:.0f} ms"))
            routes = [twin.route(p["start"], p["end"], objective=p["objective"]) for p in pairs]  # now active
        full_b = rebuild() if not args.power_only else float("nan")
        full = (full_a + full_b) / 2
        print(f"full rebuild again after the events: {full_b:.2f} s; peer = mean {full:.2f} s")
        print(f"\n{'event':16s} {'update ms':>10s} {'re-plan ms':>11s} {'total ms':>9s} {'save ms':>8s} "
              f"{'changed':>8s} {'kept':>5s}  {'vs rebuild':>10s}  recomputed")
        if args.rounds > 1:
            rows = _medians(rows)
        for kind, u, r, s, ch, kept, what in rows:
            print(f"{kind:16s} {u * 1e3:10.1f} {r * 1e3:11.1f} {(u + r) * 1e3:9.1f} {s * 1e3:8.1f} "
                  f"{ch:5d}/{args.routes:<2d} {kept:5d}  {(u + r) / full:10.3f}  {what}")
        fast = max(u + r for k, u, r, *_ in rows if k in ("set_power", "disable_bs", "enable_bs"))
        print(f"\ngoal power/on-off + re-plan <= 100 ms: worst {fast * 1e3:.1f} ms -> {'met' if fast <= 0.1 else 'NOT met'}")
        if not args.power_only:
            move = min(u + r for k, u, r, *_ in rows if k == "move_bs")
            lim = full / n_bs * 1.2
            print(f"goal moved BS <= full/n_bs + 20% = {lim:.2f} s: best of two moves {move:.2f} s -> "
                  f"{'met' if move <= lim else 'NOT met'}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _medians(rows):
    """One row per event kind: the median update, re-plan (each on its own) and save times over the
    rounds, with the last round's counts and note; the total is the update + re-plan median sum."""
    out = {}
    for row in rows:
        out.setdefault(row[0], []).append(row)
    med = []
    for kind, rs in out.items():
        u, r, s = (float(np.median([x[i] for x in rs])) for i in (1, 2, 3))
        med.append((kind, u, r, s, *rs[-1][4:6], f"median of {len(rs)}; " + rs[-1][6]))
    return med


if __name__ == "__main__":
    main()
