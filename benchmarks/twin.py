"""Twin build benchmark: the default ``ctmap twin build`` timed by phase, with its convergence and physics.

Builds the default twin (central Helsinki, 700 m x 600 m at 1 m, 4 BS, 3.9 GHz) into a temporary
directory and prints: time per phase (OSM, scene, tracing per BS, the convergence run, figures,
total) against the 90 s budget of the issue; the convergence report (share of walkable cells with a
ray, noise against the 4x denser run of one BS, overall and where that BS serves); and the LOS check
(median of twin path gain minus FSPL plus 38.901 BS gain, LOS walkable cells 20-150 m from each BS).
The named peer is the 4x denser run of one BS, traced in the same build: the ratio of the main
tracing time (all BS) to it shows what the convergence check costs.

    .venv/bin/python benchmarks/twin.py [--rays 6e6] [--threads 1] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from ctmap.twin.build import build_twin  # noqa: E402
from ctmap.twin.radio import RTSettings  # noqa: E402
from ctmap.twin.validate import los_fspl_check  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rays", type=float, default=RTSettings.samples_per_tx, help="rays per BS")
    ap.add_argument("--threads", type=int, default=RTSettings.threads, help="Dr.Jit threads (0 = all)")
    ap.add_argument("--keep", type=Path, help="keep the twin in this directory")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ctmap-bench-twin-"))
    out = args.keep or work / "twin"
    try:
        t, c0 = time.perf_counter(), time.process_time()
        twin = build_twin(out, settings=RTSettings(samples_per_tx=int(args.rays), threads=args.threads),
                          progress=lambda m: print("  " + m, flush=True))
        wall, cpu = time.perf_counter() - t, time.process_time() - c0
        tm = twin.manifest["timings_s"]
        print(f"\n{'phase':24s} {'seconds':>8s}")
        for k in ("osm_s", "scene_s", "trace_s", "convergence_s", "figures_s", "total_s"):
            if k in tm:
                print(f"{k[:-2]:24s} {tm[k]:8.2f}")
        print(f"{'wall (incl. save)':24s} {wall:8.2f}   budget 90 s -> {'met' if wall <= 90 else 'NOT met'}")
        print(f"{'CPU time of the build':24s} {cpu:8.2f}   (with 1 Dr.Jit thread: the wall time on an idle machine)")
        if "convergence_s" in tm:
            print(f"ratio main tracing ({twin.n_bs} BS) / peer (4x denser run of one BS): "
                  f"{tm['trace_s'] / tm['convergence_s']:.2f}")
        c = twin.manifest["convergence"]
        print(f"\ncoverage: {c['coverage_raw']:.2%} of walkable cells hit by a ray (goal >= 95%), "
              f"{c['coverage']:.2%} after post-processing")
        for key in ("noise", "noise_served", "noise_raw"):
            if key in c:
                n = c[key]
                print(f"{key:13s} mean |d| {n['mean_abs_db']:.2f} dB, median {n['median_abs_db']:.2f}, "
                      f"p90 {n['p90_abs_db']:.2f}, rms {n['rms_db']:.2f}, bias {n['bias_db']:+.2f} dB over {n['cells']} cells")
        los = los_fspl_check(twin)
        print("\nLOS check (twin path gain - (FSPL + BS gain)), LOS walkable cells 20-150 m:")
        for name, r in los["per_bs"].items():
            print(f"  {name}: median {r['median_diff_db']:+.2f} dB (IQR {r['p25_db']:+.2f}..{r['p75_db']:+.2f}) "
                  f"over {r['cells']} cells")
        print(f"  all: median {los['median_diff_db']:+.2f} dB over {los['cells']} cells (goal |median| <= 3 dB)")
        print(json.dumps({"timings_s": {k: v for k, v in tm.items() if k != "trace_per_bs_s"}}, default=float))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
