"""The paper's fine-tuning dataset (Section III-B): route records in OpenAI's chat format.

A record is one JSON line::

    {"id": "p000123",
     "messages": [{"role": "system", "content": SYSTEM_PROMPT},
                  {"role": "user", "content": "Find the strongest-signal path from (40, 60) to (620, 410) using mmWave coverage data."},
                  {"role": "assistant", "content": "Route (x, y, RSS dBm): (40, 60, -78.1) (45, 62, -77.0) ... (620, 410, -80.2)"}],
     "meta": {"start": [ix, iy], "end": [ix, iy], "objective": ..., "length_m": ..., "total_rss_dbm": ...,
              "cum_power_mw": ..., "n_cells": ..., "n_waypoints": ..., "twin_version": ..., "seed": ..., "variant": ...}}

Coordinates in the texts are integer cell indices ``(ix, iy)`` (= metres in the local frame at 1 m
cells). The assistant's waypoints are a *lossless* simplification of the route's cells: joining them
with :func:`ctmap.routing.rasterize_polyline` (8-connected Bresenham lines) reproduces the route cell
for cell, so the harness and the route model read a short text and still judge the exact route.

:func:`format_route_text` and :func:`parse_route_text` are the one writer and the one (lenient) reader
of route texts, shared by the dataset, the evaluation harness and the route language model.
"""

from __future__ import annotations

import re

import numpy as np

SYSTEM_PROMPT = "You are a navigation assistant specialized in wireless connectivity optimization."
USER_TEMPLATE = "Find the strongest-signal path from ({xs}, {ys}) to ({xd}, {yd}) using mmWave coverage data."
ROUTE_HEADER_RSS = "Route (x, y, RSS dBm):"
ROUTE_HEADER_XY = "Route (x, y):"
VARIANTS = ("full", "no_system", "no_rss", "shortest_targets")

# one coordinate group: "(40, 60)", "(40, 60, -78.1)", "[40,60]", with optional spaces/signs/decimals
_NUM = r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
_GROUP = re.compile(rf"[\(\[]\s*({_NUM})\s*[,;\s]\s*({_NUM})(?:\s*[,;\s]\s*({_NUM}))?\s*[\)\]]")


_HEADER = re.compile(r"route\s*\(\s*x\s*,\s*y\s*(?:,\s*rss(?:\s*dbm)?\s*)?\)\s*:?", re.IGNORECASE)


def user_query(start_cell, end_cell) -> str:
    """The user message of a record: the paper's query template with integer cell coordinates.

    Every variant asks the same question (the ``shortest_targets`` ablation changes only the
    targets), so one test split serves all variants.
    """
    return USER_TEMPLATE.format(xs=int(start_cell[0]), ys=int(start_cell[1]), xd=int(end_cell[0]), yd=int(end_cell[1]))


def format_route_text(waypoints, rss_dbm=None) -> str:
    """Write a route as the assistant's text.

    Parameters
    ----------
    waypoints : array-like ``N x 2`` of integer cell indices ``(ix, iy)``.
    rss_dbm : optional sequence of ``N`` floats, the signal in dBm at each waypoint (one decimal).
        When None the RSS-free form is written (the ``no_rss`` ablation).

    Returns
    -------
    ``"Route (x, y, RSS dBm): (40, 60, -78.1) (45, 62, -77.0) ..."`` or ``"Route (x, y): (40, 60) ..."``.
    """
    pts = np.asarray(waypoints).reshape(-1, 2)
    if rss_dbm is None:
        body = " ".join(f"({int(x)}, {int(y)})" for x, y in pts)
        return f"{ROUTE_HEADER_XY} {body}"
    rss = np.asarray(rss_dbm, dtype=float).reshape(-1)
    if len(rss) != len(pts):
        raise ValueError(f"{len(pts)} waypoints but {len(rss)} RSS values")
    body = " ".join(f"({int(x)}, {int(y)}, {float(s):.1f})" for (x, y), s in zip(pts, rss))
    return f"{ROUTE_HEADER_RSS} {body}"


def parse_route_text(text: str) -> np.ndarray:
    """Read the waypoints of a route text, leniently.

    Accepts the format of :func:`format_route_text` and the usual deviations of a language model:
    any prose before or after, square brackets instead of parentheses, semicolons or spaces as
    separators, a third (RSS) value or none, decimals, an echo of the question before the answer
    (when a ``Route (x, y ...):`` header is present, only the text after the last one is read). Every parenthesised/bracketed group of two
    or three numbers counts as one waypoint, in order; the column header ``(x, y, RSS dBm)`` has no
    numbers and is skipped. Decimal coordinates are floored to the cell that contains them (cell
    indices equal metres at 1 m cells).

    Returns an ``N x 2`` int64 array of ``(ix, iy)``; ``N == 0`` when the text holds no coordinates
    (the harness counts that as "unparseable"). Never raises on a string.
    """
    if not isinstance(text, str):
        return np.zeros((0, 2), dtype=np.int64)
    header = list(_HEADER.finditer(text))
    if header:  # a model that echoes the question before its answer: read after the last header
        text = text[header[-1].end():]
    pts = []
    for m in _GROUP.finditer(text):
        try:
            x, y = float(m.group(1)), float(m.group(2))
        except ValueError:  # pragma: no cover - the regex only matches numbers
            continue
        if not (np.isfinite(x) and np.isfinite(y)) or abs(x) > 1e9 or abs(y) > 1e9:
            continue
        pts.append((int(np.floor(x)), int(np.floor(y))))
    if not pts:
        return np.zeros((0, 2), dtype=np.int64)
    return np.asarray(pts, dtype=np.int64)


def route_text_cells(text: str) -> np.ndarray:
    """The cells of a route text: its waypoints joined by :func:`ctmap.routing.rasterize_polyline`."""
    from ..routing.geometry import rasterize_polyline

    return rasterize_polyline(parse_route_text(text))


# ====================================================================== waypoint simplification
DEFAULT_WAYPOINT_SPACING_M = 10.0
N_DISTANCE_BINS = 5
DESTINATIONS_PER_SOURCE = 20


def simplify_route(cells, cell_size: float = 1.0, waypoint_spacing: float = DEFAULT_WAYPOINT_SPACING_M) -> np.ndarray:
    """Lossless waypoints of a cell route: ``rasterize_polyline(waypoints)`` equals ``cells``.

    Rule (documented for the route model and the harness):

    1. keep the first and last cell and every cell where the step direction changes (a straight or
       diagonal run is exactly its own Bresenham line);
    2. greedily drop a kept waypoint when the Bresenham line from the previous kept waypoint to the
       next one reproduces the cells in between exactly, as long as that segment stays within
       ``waypoint_spacing`` metres (Euclidean, between cell centres);
    3. split any run still longer than ``waypoint_spacing`` into chunks of as many steps as fit
       (a run is a straight or diagonal line, so every split of it is lossless).

    ``waypoint_spacing <= cell_size`` keeps every cell. Returns an ``M x 2`` int64 array.
    """
    from ..routing.geometry import bresenham  # the segment rule of rasterize_polyline

    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    n = len(cells)
    if n <= 2 or waypoint_spacing <= cell_size:
        return cells.copy()
    max_len = waypoint_spacing / cell_size  # in cells
    d = np.diff(cells, axis=0)
    turn = np.nonzero(np.any(d[1:] != d[:-1], axis=1))[0] + 1
    keys = np.concatenate([[0], turn, [n - 1]])
    # (2) greedy merge over the turning points
    kept = [0]
    k = 0
    while k < len(keys) - 1:
        a = keys[k]
        j = k + 1
        while j + 1 < len(keys):
            b = keys[j + 1]
            if np.hypot(*(cells[b] - cells[a])) > max_len + 1e-9:
                break
            line = bresenham(cells[a, 0], cells[a, 1], cells[b, 0], cells[b, 1])
            if len(line) != b - a + 1 or not (line == cells[a:b + 1]).all():
                break
            j += 1
        kept.append(keys[j])
        k = j
    # (3) split long runs: a segment between kept waypoints is a pure run unless it was merged, and
    # merged segments are within the spacing already
    out = [cells[0]]
    for a, b in zip(kept[:-1], kept[1:]):
        seg_len = float(np.hypot(*(cells[b] - cells[a])))
        if seg_len > max_len + 1e-9:  # a pure run: equal chunks of as many steps as fit the spacing
            unit = float(np.hypot(*(cells[a + 1] - cells[a])))
            chunk = max(1, int(np.floor(max_len / unit + 1e-9)))
            out.extend(cells[a + chunk:b:chunk])
        out.append(cells[b])
    wp = np.asarray(out, dtype=np.int64)
    return wp


# ====================================================================== pair sampling
def _component_cells(grid, rng) -> np.ndarray:
    """Walkable cells ``(ix, iy)`` of the largest 4-connected walkable component (all mutually reachable)."""
    if not grid.walkable.any():
        from ..errors import InvalidQuery

        raise InvalidQuery("the twin has no walkable cell; a dataset needs walkable routes")
    iy, ix = np.nonzero(grid.main_component)
    return np.stack([ix, iy], axis=1).astype(np.int64)


def sample_pairs(grid, pairs: int, seed: int = 0, *, min_distance_m: float | None = None,
                 per_source: int = DESTINATIONS_PER_SOURCE, n_bins: int = N_DISTANCE_BINS):
    """Draw ``pairs`` distinct source-destination cell pairs, stratified over straight-line distance.

    Both cells of a pair are walkable and in the largest 4-connected walkable component (so a route
    exists under the move rule). Distance bins: ``n_bins`` equal-width bins between
    ``min_distance_m`` (default: 5 % of the map diagonal, at least 5 cells) and the 95th percentile of
    random pair distances; each source gets ``per_source`` destinations spread evenly over the bins
    (so the batch router shares one search tree per source). No pair repeats, in either direction.

    Returns ``(pairs_list, info)``: a list of ``((ix, iy), (jx, jy))`` tuples and a dict with the bin
    edges (metres) and counts per bin.
    """
    from ..errors import InvalidQuery

    if pairs < 1:
        raise InvalidQuery("--pairs must be at least 1")
    rng = np.random.default_rng(seed)
    cells = _component_cells(grid, rng)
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
    from ..routing import path_length
    from ..routing.stats import cum_power_mw

    if variant not in VARIANTS:
        from ..errors import InvalidQuery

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


def user_text(record: dict) -> str:
    """The user message of a record."""
    return next(m["content"] for m in record["messages"] if m["role"] == "user")


def assistant_text(record: dict) -> str:
    """The assistant message of a record (its target route text)."""
    return next(m["content"] for m in record["messages"] if m["role"] == "assistant")


def build_dataset(twin, pairs: int = 1000, seed: int = 0, out=None, *, objective: str = "inverse-signal",
                  waypoint_spacing: float = DEFAULT_WAYPOINT_SPACING_M, variant: str = "full",
                  test_fraction: float = 0.2) -> dict:
    """Build the fine-tuning dataset of the paper's Section III-B from ``twin``.

    Draws ``pairs`` pairs (:func:`sample_pairs`, depends only on the twin and ``seed``, so every
    variant shares the same pairs and the same split), routes them in one batch
    (:meth:`ctmap.routing.Grid.route_many`) under ``objective`` (``shortest`` for the
    ``shortest_targets`` variant), writes records, and splits them ``1 - test_fraction`` /
    ``test_fraction`` by pair. With ``out``, writes ``out/train.jsonl``, ``out/test.jsonl`` and
    ``out/metadata.json`` atomically (the directory is replaced only when complete).

    Returns the metadata dict (counts, bins, timings in seconds, per-pair summaries).
    """
    import time

    from ..errors import InvalidQuery
    from ..routing import OBJECTIVES

    if variant not in VARIANTS:
        raise InvalidQuery(f"unknown dataset variant '{variant}'; choose one of {', '.join(VARIANTS)}")
    if objective not in OBJECTIVES:
        raise InvalidQuery(f"unknown objective '{objective}'; choose one of {', '.join(OBJECTIVES)}")
    if not 0.0 < test_fraction < 1.0:
        raise InvalidQuery("test_fraction must be between 0 and 1")
    if not np.isfinite(waypoint_spacing) or waypoint_spacing <= 0:
        raise InvalidQuery("waypoint spacing must be a positive number of metres")
    t0 = time.perf_counter()
    grid = twin.grid()
    pair_cells, info = sample_pairs(grid, pairs, seed)
    t1 = time.perf_counter()
    target = "shortest" if variant == "shortest_targets" else objective
    c = grid.cell_size
    routes = grid.route_many([(((a[0] + 0.5) * c, (a[1] + 0.5) * c), ((b[0] + 0.5) * c, (b[1] + 0.5) * c))
                              for a, b in pair_cells], objective=target)
    t2 = time.perf_counter()
    records = [route_record(f"p{i:05d}", grid, r.cells, objective=target, variant=variant, seed=seed,
                            twin_version=twin.version, waypoint_spacing=waypoint_spacing)
               for i, r in enumerate(routes)]
    order = np.random.default_rng(seed + 1).permutation(len(records))
    n_test = max(1, int(round(test_fraction * len(records)))) if len(records) > 1 else 0
    test_idx = set(order[:n_test].tolist())
    train = [r for i, r in enumerate(records) if i not in test_idx]
    test = [r for i, r in enumerate(records) if i in test_idx]
    t3 = time.perf_counter()
    meta = {
        "twin": twin.manifest.get("name", ""), "twin_version": twin.version, "seed": int(seed),
        "pairs": len(records), "train": len(train), "test": len(test), "objective": target,
        "requested_objective": objective, "variant": variant, "waypoint_spacing_m": float(waypoint_spacing),
        "system_prompt": None if variant == "no_system" else SYSTEM_PROMPT, "user_template": USER_TEMPLATE,
        "simplification": "direction changes, greedily merged while the Bresenham line reproduces the cells "
                          "and the segment is within waypoint_spacing_m; rasterize_polyline(waypoints) == cells",
        **info,
        "mean_length_m": float(np.mean([r["meta"]["length_m"] for r in records])),
        "mean_cells": float(np.mean([r["meta"]["n_cells"] for r in records])),
        "mean_waypoints": float(np.mean([r["meta"]["n_waypoints"] for r in records])),
        "timings_s": {"sample": t1 - t0, "route": t2 - t1, "records": t3 - t2, "total": t3 - t0},
        "records": [{"id": r["id"], "split": "test" if i in test_idx else "train", "start": r["meta"]["start"],
                     "end": r["meta"]["end"], "length_m": r["meta"]["length_m"],
                     "total_rss_dbm": r["meta"]["total_rss_dbm"], "cum_power_mw": r["meta"]["cum_power_mw"]}
                    for i, r in enumerate(records)],
    }
    if out is not None:
        write_dataset(out, train, test, meta)
    return meta


def write_dataset(out, train: list[dict], test: list[dict], meta: dict):
    """Write ``train.jsonl``, ``test.jsonl`` and ``metadata.json`` into directory ``out`` atomically."""
    import json
    from pathlib import Path

    from ..twin.store import atomic_directory

    def fill(tmp: Path):
        for name, recs in (("train.jsonl", train), ("test.jsonl", test)):
            with open(tmp / name, "w") as f:
                for r in recs:
                    f.write(json.dumps(r, separators=(",", ":")) + "\n")
        (tmp / "metadata.json").write_text(json.dumps(meta, indent=1))

    return atomic_directory(Path(out), fill)


def read_jsonl(path) -> list[dict]:
    """Read a JSON-lines file; raise InvalidInput naming the file and line on a bad line."""
    import json
    from pathlib import Path

    from ..errors import InvalidInput

    p = Path(path)
    if not p.is_file():
        raise InvalidInput(f"'{p}' does not exist or is not a file")
    out = []
    with open(p, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise InvalidInput(f"{p}:{n} is not valid JSON ({e.msg})") from None
            if not isinstance(obj, dict):
                raise InvalidInput(f"{p}:{n} is not a JSON object")
            out.append(obj)
    return out
