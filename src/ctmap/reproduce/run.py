"""The driver :func:`reproduce`: checks the overrides, runs the chosen steps in order, and writes
``results.json`` and ``report.md``.
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from ..errors import InvalidQuery
from ..fileio import write_atomic
from ..jsonutil import json_default
from .config import PAPER, ReproduceConfig, _progress, unseen_area
from .report import write_report
from .steps import step_gains, step_pairs, step_timing, step_twin, step_update
from .steps_general import step_general
from .steps_model import step_model
from .steps_unseen import full_model, start_builds, step_unseen

STEPS = ("twin", "pairs", "gains", "model", "update", "timing", "unseen", "general")


def reproduce(out, quick: bool = False, seed: int = 0, twin_dir=None, steps=None, *, model_queries: int | None = None,
              beam: int | None = None, decode_limit_s: float | None = None, workers: int | None = None,
              samples: int | None = None, allow_capped: bool = False, unseen=None, seeds: int | None = None,
              region: bool | None = None) -> dict:
    """Run the reproduction into directory ``out``; return the results dict.

    ``steps`` (a set of names among twin, pairs, gains, model, update, timing, unseen, general) limits
    what runs; the twin is always loaded; step ``unseen`` needs step ``model``'s full model (run now or
    before into the same ``out``), step ``general`` step ``model`` in the same run. ``seeds``: training
    seeds of the full variant for step general's rows (the run's seed and the next ones; default 3 in
    full mode, 1 with quick: none added); ``region``: whether step general trains and scores on the
    region split (default: full mode only). ``unseen`` overrides the mode's unseen areas: names of
    :data:`~ctmap.reproduce.config.UNSEEN_AREAS` or twin directories. ``model_queries``, ``beam``, ``decode_limit_s``, ``workers`` and
    ``samples`` override the mode's route-model settings (test queries scored, constrained beam
    width, decoding cap per query in seconds, prediction processes, draws of the best-by-J rows; 0: no
    such rows). ``allow_capped`` scores route models whose training stopped on its wall-clock safety
    cap (refused by default: InvalidInput naming them, before any row is predicted).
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
    if allow_capped:
        cfg.allow_capped = True
        extra += " --allow-capped"
    if seeds is not None:
        if seeds < 1:
            raise InvalidQuery(f"--seeds must be 1 or more, got {seeds}")
        cfg.extra_seeds = tuple(range(seed + 1, seed + int(seeds)))
        extra += f" --seeds {seeds}"
    if region is not None:
        cfg.region_split = bool(region)
        extra += " --region" if region else " --no-region"
    if unseen is not None:
        cfg.unseen_areas = tuple(unseen_area(a, quick) for a in unseen)
        if not cfg.unseen_areas:
            raise InvalidQuery("--unseen names no area")
        extra += " --unseen " + ",".join(str(a.twin_dir or a.key) for a in cfg.unseen_areas)
    steps = set(steps or set(STEPS) - {"twin"})
    unknown = steps - set(STEPS)
    if unknown:
        raise InvalidQuery(f"unknown reproduce steps {sorted(unknown)}")
    if "general" in steps and "model" not in steps and cfg.general:
        raise InvalidQuery("step general needs step model in the same run (its dataset and its rows of the first "
                           "seed): add model to --steps")
    if "unseen" in steps and "model" not in steps:
        full_model(cfg)  # the model step 7 reads is there (else InvalidInput before anything is written)
    cfg.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    results: dict = {"paper": PAPER}
    cmd = "ctmap reproduce --out " + str(cfg.out) + (" --quick" if quick else "") + f" --seed {seed}" + extra
    results["run"] = {"command": cmd, "seed": seed, "quick": quick,
                      "machine": f"{platform.machine()} with {os.cpu_count()} cores"}
    step_s = results["run"]["step_s"] = {}  # wall time of each step, printed at the end

    def timed(name, fn, *args):
        t = time.perf_counter()
        got = fn(*args)
        step_s[name] = time.perf_counter() - t
        return got

    # the unseen areas' twins are built in the background while the first steps run (step_unseen waits)
    builds = start_builds(cfg) if "unseen" in steps else None
    try:
        _run_steps(cfg, steps, results, timed, builds)
    finally:
        if builds:
            builds[0].shutdown(wait=True, cancel_futures=True)
    results["run"]["total_s"] = time.perf_counter() - t_start
    write_atomic(cfg.out / "results.json", json.dumps(results, indent=2, default=json_default))
    write_atomic(cfg.out / "report.md", write_report(cfg, results))
    _progress("seconds per step: " + ", ".join(f"{k} {v:.0f}" for k, v in step_s.items())
              + (", of which in step 4: " + ", ".join(f"{k} {v:.0f}" for k, v in results["model"]["step_s"].items())
                 if "model" in results else "")
              + (", in step 7: " + ", ".join(f"{k} {v:.0f}" for k, v in results["unseen"]["step_s"].items())
                 if "unseen" in results else "")
              + (", in step 8: " + ", ".join(f"{k} {v:.0f}" for k, v in results["general"]["step_s"].items())
                 if "general" in results else ""))
    _progress(f"report: {cfg.out / 'report.md'}")
    return results


def _run_steps(cfg, steps: set, results: dict, timed, builds) -> None:
    """The chosen steps in order (the twin always), each timed into ``results["run"]["step_s"]``."""
    seed = cfg.seed
    twin = timed("twin", step_twin, cfg, results)
    t0 = time.perf_counter()
    twin.grid().prepare()  # landmark bounds and bottleneck tree, once per twin (as the server does)
    results["twin"]["routing_prepare_s"] = results["run"]["step_s"]["routing_prepare"] = time.perf_counter() - t0
    routes = None
    if "pairs" in steps or "update" in steps:
        _progress("step 2: three named pairs")
        routes = timed("pairs", step_pairs, cfg, twin, results, np.random.default_rng(seed))
    if "gains" in steps:
        _progress("step 3: gains over random pairs")
        timed("gains", step_gains, cfg, twin, results, np.random.default_rng(seed + 1))
    if "model" in steps:
        _progress("step 4: dataset, route model, Table I and ablations")
        timed("model", step_model, cfg, twin, results)
    if "update" in steps:
        _progress("step 5: live update")
        timed("update", step_update, cfg, twin, routes, results)
    if "timing" in steps:
        _progress("step 6: timing")
        timed("timing", step_timing, cfg, twin, results, np.random.default_rng(seed + 2))
    if "unseen" in steps:
        _progress("step 7: the full route model on unseen areas, zero-shot and adapted")
        timed("unseen", step_unseen, cfg, twin, results, builds)
    if "general" in steps and cfg.general:
        _progress("step 8: the full model over more training seeds and on the region split")
        timed("general", step_general, cfg, twin, results)
