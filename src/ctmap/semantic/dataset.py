"""The paper's fine-tuning dataset (Section III-B): route records in OpenAI's chat format.

A record is one JSON line::

    {"id": "p000123",
     "messages": [{"role": "system", "content": SYSTEM_PROMPT},
                  {"role": "user", "content": "Find the strongest-signal path from (40, 60) to (620, 410) using mmWave coverage data."},
                  {"role": "assistant", "content": "Route (x, y, RSS dBm): (40, 60, -78.1) (45, 62, -77.0) ... (620, 410, -80.2)"}],
     "meta": {"start": [ix, iy], "end": [ix, iy], "objective": ..., "length_m": ..., "total_rss_dbm": ...,
              "cum_power_mw": ..., "n_cells": ..., "n_waypoints": ..., "twin_version": ..., "seed": ..., "variant": ...}}

The texts of a record (system prompt, user query, route text, its lossless waypoints) are the
format of :mod:`ctmap.semantic.routetext`, which owns them; this module owns the dataset: drawing
source-destination pairs (:func:`sample_pairs`), one record per route (:func:`route_record`), the
whole dataset with its split and metadata (:func:`build_dataset`, :func:`write_dataset`). The
route-text names and :func:`read_jsonl` (:mod:`ctmap.fileio`) stay importable from here.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..errors import InvalidQuery
from ..fileio import read_jsonl
from ..routing import OBJECTIVES, path_length
from ..routing.stats import cum_power_mw
from ..twin.batch import route_batch
from ..twin.store import atomic_directory
from .routetext import (DEFAULT_WAYPOINT_SPACING_M, ROUTE_HEADER_RSS, ROUTE_HEADER_XY, SYSTEM_PROMPT, USER_TEMPLATE,
                        assistant_text, format_route_text, parse_route_text, route_text_cells, simplify_route,
                        user_query, user_text)
from .splits import (DEFAULT_MIN_SEPARATION_M, DEFAULT_SPLIT, DEFAULT_VAL_FRACTION, check_split, pair_split,
                     region_box, region_mask, source_split)

__all__ = ["VARIANTS", "N_DISTANCE_BINS", "DESTINATIONS_PER_SOURCE", "sample_pairs", "route_record", "build_dataset",
           "write_dataset",
           # re-exported: the route-text format (ctmap.semantic.routetext) and the JSONL reader (ctmap.fileio)
           "SYSTEM_PROMPT", "USER_TEMPLATE", "ROUTE_HEADER_RSS", "ROUTE_HEADER_XY", "DEFAULT_WAYPOINT_SPACING_M",
           "user_query", "format_route_text", "parse_route_text", "route_text_cells", "simplify_route", "user_text",
           "assistant_text", "read_jsonl"]

VARIANTS = ("full", "no_system", "no_rss", "shortest_targets")
N_DISTANCE_BINS = 5
DESTINATIONS_PER_SOURCE = 20


# ====================================================================== pair sampling
def _component_cells(grid, within=None) -> np.ndarray:
    """Walkable cells ``(ix, iy)`` of the largest 4-connected walkable component (all mutually reachable),
    only those in the mask ``within`` when given."""
    if not grid.walkable.any():
        raise InvalidQuery("the twin has no walkable cell; a dataset needs walkable routes")
    iy, ix = np.nonzero(grid.main_component if within is None else grid.main_component & within)
    return np.stack([ix, iy], axis=1).astype(np.int64)


def sample_pairs(grid, pairs: int, seed: int = 0, *, min_distance_m: float | None = None,
                 per_source: int = DESTINATIONS_PER_SOURCE, n_bins: int = N_DISTANCE_BINS, within=None):
    """Draw ``pairs`` distinct source-destination cell pairs, stratified over straight-line distance.

    Both cells of a pair are walkable and in the largest 4-connected walkable component (so a route
    exists under the move rule). Distance bins: ``n_bins`` equal-width bins between
    ``min_distance_m`` (default: 5 % of the map diagonal, at least 5 cells) and the 95th percentile of
    random pair distances; each source gets ``per_source`` destinations spread evenly over the bins
    (so the batch router shares one search tree per source). No pair repeats, in either direction.

    ``within`` (a ``[ny, nx]`` mask) keeps both cells of every pair inside it (the ``region`` split).

    Returns ``(pairs_list, info)``: a list of ``((ix, iy), (jx, jy))`` tuples and a dict with the bin
    edges (metres) and counts per bin.
    """
    if pairs < 1:
        raise InvalidQuery("--pairs must be at least 1")
    rng = np.random.default_rng(seed)
    cells = _component_cells(grid, within)
    c = grid.cell_size
    if len(cells) < 2:
        raise InvalidQuery("the walkable area is a single cell; no pairs can be drawn")
    diag = float(np.hypot(grid.walkable.shape[0], grid.walkable.shape[1]) * c)
    lo = float(min_distance_m) if min_distance_m is not None else max(5 * c, 0.05 * diag)
    probe = cells[rng.integers(0, len(cells), size=(4000, 2))]
    pd = np.hypot(*(probe[:, 0] - probe[:, 1]).T) * c
    hi = max(float(np.percentile(pd, 95)), lo + c)
    edges = np.linspace(lo, hi, n_bins + 1)
    max_pairs = len(cells) * (len(cells) - 1) // 2
    if pairs > max_pairs:
        raise InvalidQuery(f"{pairs} pairs asked but the walkable area only has {max_pairs} distinct pairs")
    seen: set = set()
    out: list = []
    counts = np.zeros(n_bins, dtype=np.int64)
    attempts = 0
    while len(out) < pairs:
        attempts += 1
        if attempts > 50 * pairs + 1000:
            raise InvalidQuery(f"could only draw {len(out)} distinct pairs at {lo:.0f}-{hi:.0f} m; "
                               "ask for fewer pairs or a larger twin")
        s = cells[rng.integers(len(cells))]
        dist = np.hypot(cells[:, 0] - s[0], cells[:, 1] - s[1]) * c
        k = min(per_source, pairs - len(out))
        # destinations spread evenly over the bins, starting at a random bin
        order = (np.arange(k) + rng.integers(n_bins)) % n_bins
        for b in order:
            cand = np.nonzero((dist >= edges[b]) & (dist < edges[b + 1] if b < n_bins - 1 else dist <= edges[b + 1]))[0]
            for _ in range(8):
                if len(cand) == 0:
                    break
                t = cells[cand[rng.integers(len(cand))]]
                key = frozenset(((int(s[0]), int(s[1])), (int(t[0]), int(t[1]))))
                if key in seen or len(key) < 2:
                    continue
                seen.add(key)
                out.append(((int(s[0]), int(s[1])), (int(t[0]), int(t[1]))))
                counts[b] += 1
                break
    return out, {"distance_bins_m": [float(e) for e in edges], "pairs_per_bin": [int(v) for v in counts],
                 "component_cells": int(len(cells))}


# ====================================================================== records
def route_record(rid: str, grid, cells, *, objective: str, variant: str = "full", seed: int = 0,
                 twin_version=None, waypoint_spacing: float = DEFAULT_WAYPOINT_SPACING_M) -> dict:
    """One chat fine-tuning record (see the module docstring) for the route ``cells`` on ``grid``."""
    if variant not in VARIANTS:
        raise InvalidQuery(f"unknown dataset variant '{variant}'; choose one of {', '.join(VARIANTS)}")
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    wp = simplify_route(cells, grid.cell_size, waypoint_spacing)
    rss = grid.rss_dbm[wp[:, 1], wp[:, 0]] if grid.rss_dbm is not None and variant != "no_rss" else None
    messages = [] if variant == "no_system" else [{"role": "system", "content": SYSTEM_PROMPT}]
    messages += [{"role": "user", "content": user_query(cells[0], cells[-1])},
                 {"role": "assistant", "content": format_route_text(wp, rss)}]
    s_all = grid.rss_dbm[cells[:, 1], cells[:, 0]].astype(np.float64) if grid.rss_dbm is not None else None
    meta = {
        "start": [int(cells[0][0]), int(cells[0][1])], "end": [int(cells[-1][0]), int(cells[-1][1])],
        "objective": objective, "length_m": path_length(cells, grid.cell_size),
        "total_rss_dbm": float(s_all.sum()) if s_all is not None else None,
        "cum_power_mw": float(cum_power_mw(grid, cells)) if s_all is not None else None,
        "n_cells": int(len(cells)), "n_waypoints": int(len(wp)), "waypoint_spacing_m": float(waypoint_spacing),
        "twin_version": twin_version, "seed": int(seed), "variant": variant,
    }
    return {"id": rid, "messages": messages, "meta": meta}


def build_dataset(twin, pairs: int = 1000, seed: int = 0, out=None, *, objective: str = "inverse-signal",
                  waypoint_spacing: float = DEFAULT_WAYPOINT_SPACING_M, variant: str = "full",
                  test_fraction: float = 0.2, split: str = DEFAULT_SPLIT, val_fraction: float = DEFAULT_VAL_FRACTION,
                  min_separation_m: float = DEFAULT_MIN_SEPARATION_M, region=None, workers: int | None = None,
                  scheduler: str | None = None, progress=None) -> dict:
    """Build the fine-tuning dataset of the paper's Section III-B from ``twin``.

    Draws ``pairs`` pairs (:func:`sample_pairs`, depends only on the twin and ``seed``, so every
    variant shares the same pairs and the same split), routes them in one batch
    (:meth:`ctmap.routing.Grid.route_many`) under ``objective`` (``shortest`` for the
    ``shortest_targets`` variant), writes records, and splits them into train, validation
    (``val_fraction``) and test (``test_fraction``) by the ``split`` rule (:mod:`ctmap.semantic.splits`:
    ``source``, ``region`` or ``pair``), recorded in the metadata and in every record's ``meta.split``.
    With ``out``, writes ``out/train.jsonl``, ``out/val.jsonl``, ``out/test.jsonl`` and
    ``out/metadata.json`` atomically (the directory is replaced only when complete). With ``workers``
    or ``scheduler`` the routes are searched on Dask by the batch engine (:func:`ctmap.twin.batch.route_batch`:
    partitions by source, so each source's tree is grown whole on one worker, giving the same routes).

    Returns the metadata dict (counts, bins, timings in seconds, per-pair summaries).
    """
    if variant not in VARIANTS:
        raise InvalidQuery(f"unknown dataset variant '{variant}'; choose one of {', '.join(VARIANTS)}")
    if objective not in OBJECTIVES:
        raise InvalidQuery(f"unknown objective '{objective}'; choose one of {', '.join(OBJECTIVES)}")
    check_split(split, test_fraction, val_fraction)
    if not np.isfinite(waypoint_spacing) or waypoint_spacing <= 0:
        raise InvalidQuery("waypoint spacing must be a positive number of metres")
    t0 = time.perf_counter()
    grid = twin.grid()
    pair_cells, sides, info = _split_pairs(grid, pairs, seed, split, test_fraction, val_fraction, min_separation_m,
                                           region)
    t1 = time.perf_counter()
    target = "shortest" if variant == "shortest_targets" else objective
    c = grid.cell_size
    metres = [(((a[0] + 0.5) * c, (a[1] + 0.5) * c), ((b[0] + 0.5) * c, (b[1] + 0.5) * c)) for a, b in pair_cells]
    if workers is None and scheduler is None:
        paths = [r.cells for r in grid.route_many(metres, objective=target)]
    else:
        paths = _dask_paths(twin, metres, target, workers, scheduler, progress)
    t2 = time.perf_counter()
    records = [route_record(f"p{i:05d}", grid, cells, objective=target, variant=variant, seed=seed,
                            twin_version=twin.version, waypoint_spacing=waypoint_spacing)
               for i, cells in enumerate(paths)]
    for r, side in zip(records, sides):
        r["meta"]["split"] = side
    parts = {side: [r for r, s in zip(records, sides) if s == side] for side in ("train", "val", "test")}
    train, test = parts["train"], parts["test"]
    t3 = time.perf_counter()
    meta = {
        "twin": twin.manifest.get("name", ""), "twin_version": twin.version, "seed": int(seed),
        "pairs": len(records), "train": len(train), "val": len(parts["val"]), "test": len(test),
        "split": info.pop("split"), "objective": target,
        "requested_objective": objective, "variant": variant, "waypoint_spacing_m": float(waypoint_spacing),
        "system_prompt": None if variant == "no_system" else SYSTEM_PROMPT, "user_template": USER_TEMPLATE,
        "simplification": "direction changes, greedily merged while the Bresenham line reproduces the cells "
                          "and the segment is within waypoint_spacing_m; rasterize_polyline(waypoints) == cells",
        **info,
        "mean_length_m": float(np.mean([r["meta"]["length_m"] for r in records])),
        "mean_cells": float(np.mean([r["meta"]["n_cells"] for r in records])),
        "mean_waypoints": float(np.mean([r["meta"]["n_waypoints"] for r in records])),
        "timings_s": {"sample": t1 - t0, "route": t2 - t1, "records": t3 - t2, "total": t3 - t0},
        "records": [{"id": r["id"], "split": r["meta"]["split"], "start": r["meta"]["start"],
                     "end": r["meta"]["end"], "length_m": r["meta"]["length_m"],
                     "total_rss_dbm": r["meta"]["total_rss_dbm"], "cum_power_mw": r["meta"]["cum_power_mw"]}
                    for i, r in enumerate(records)],
    }
    if out is not None:
        write_dataset(out, train, test, meta, val=parts["val"])
    return meta


def _split_pairs(grid, pairs: int, seed: int, split: str, test_fraction: float, val_fraction: float,
                 min_separation_m: float, region) -> tuple[list, list[str], dict]:
    """The pairs (cells), their sides and the sampling facts with ``info["split"]`` describing the rule."""
    rule = {"rule": split, "test_fraction": float(test_fraction), "val_fraction": float(val_fraction)}
    if split == "region":
        box = region_box(grid.walkable.shape, grid.cell_size, region)
        inside = region_mask(grid.walkable.shape, grid.cell_size, box)
        n_test = max(1, int(round(test_fraction * pairs)))
        test, info_t = sample_pairs(grid, n_test, seed, within=inside)
        rest, info = sample_pairs(grid, pairs - n_test, seed + 7, within=~inside) if pairs > n_test else ([], {})
        sides = ["test"] * len(test) + _val_of(len(rest), seed, val_fraction / (1.0 - test_fraction))
        rule.update(region_box_m=list(box), test_component_cells=info_t["component_cells"])
        return test + rest, sides, {**info_t, **info, "split": rule}
    per_source = DESTINATIONS_PER_SOURCE if split == "pair" else min(DESTINATIONS_PER_SOURCE, max(2, pairs // 10))
    cells, info = sample_pairs(grid, pairs, seed, per_source=per_source)
    if split == "pair":
        return cells, pair_split(len(cells), seed, test_fraction, val_fraction), {**info, "split": rule}
    sides, facts = source_split(cells, grid.cell_size, seed, test_fraction, val_fraction, min_separation_m)
    rule.update(facts, destinations_per_source=per_source)
    return cells, sides, {**info, "split": rule}


def _val_of(n: int, seed: int, share: float) -> list[str]:
    """``n`` training-side pairs with a seeded ``share`` of them marked for validation."""
    order = np.random.default_rng(seed + 2).permutation(n)
    k = int(round(share * n))
    sides = ["train"] * n
    for i in order[:k]:
        sides[i] = "val"
    return sides


def _dask_paths(twin, metres, objective: str, workers, scheduler, progress) -> list[np.ndarray]:
    """The routes' cells, searched on Dask by the batch engine over the twin's directory."""
    if twin.path is None:
        raise InvalidQuery("routing a dataset on Dask needs a saved twin (its workers load it from its "
                           "directory): save it first, or leave out --workers/--scheduler")
    xy = np.array([[a[0], a[1], b[0], b[1]] for a, b in metres], np.float64)
    rows = route_batch(twin.path, [str(i) for i in range(len(metres))], xy, objective, workers=workers,
                       scheduler=scheduler, progress=progress, mode="grid")
    bad = next((r for r in rows if r["error_code"]), None)
    if bad is not None:  # sampled pairs are connected walkable cells: only a twin changed meanwhile gets here
        raise InvalidQuery(f"pair {bad['id']}: {bad['error_code']}: {bad['error_message']}")
    return [np.floor(r["geometry"] / twin.cell_size).astype(np.int64) for r in rows]


def write_dataset(out, train: list[dict], test: list[dict], meta: dict, val: list[dict] | None = None):
    """Write ``train.jsonl``, ``val.jsonl``, ``test.jsonl`` and ``metadata.json`` into directory ``out`` atomically."""
    def fill(tmp: Path):
        for name, recs in (("train.jsonl", train), ("val.jsonl", val or []), ("test.jsonl", test)):
            with open(tmp / name, "w") as f:
                for r in recs:
                    f.write(json.dumps(r, separators=(",", ":")) + "\n")
        (tmp / "metadata.json").write_text(json.dumps(meta, indent=1))

    return atomic_directory(Path(out), fill)
