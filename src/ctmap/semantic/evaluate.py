"""The evaluation harness of route models (the paper's Table I, as DESIGN.md defines it).

For each test record (start s, destination d, objective J = ``meta.objective``) with oracle route R*
and a model's raw text, the harness

1. parses the text leniently (:func:`ctmap.semantic.routetext.parse_route_text`);
2. validates strictly: the first waypoint is s and the last is d (``wrong_endpoints``); no polyline
   segment is longer than the record's waypoint spacing (``jump``: the output format promises
   waypoints at most that far apart; records without it allow any length); the polyline is
   rasterised with :func:`ctmap.routing.rasterize_polyline` and the cells checked with
   :func:`ctmap.routing.validate_cells` (``out_of_bounds``, ``through_building``, ``corner_cut``,
   ``jump``, ``loop``);
3. scores: success = share of valid routes; coverage = mean over *all* queries of J(R*)/J(R) for a
   valid R (1 when J(R) <= J(R*), including 0/0; 0 when invalid); optimality = share of valid R with
   J(R) <= 1.01 J(R*); edit distance = Levenshtein distance between the cell sequences of R and R*
   divided by the longer length, mean over valid R; discrete Fréchet distance between the cell
   centres of R and R* in metres, mean over valid R.

Built-in rows: ``oracle`` (the records' own answers: exactly 100 / 100 / 100 / 0), ``shortest``
(the shortest route), ``paper`` (the paper's Algorithm 1) and ``greedy`` (a greedy signal-following
walk, :func:`greedy_route`).

The checks of one text and the cost ``J`` of a record's route (:func:`check_route_text`,
:func:`record_cost`) belong to the route-text format (:mod:`ctmap.semantic.routetext`), which the
route model reads too; they stay importable from here.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from rapidfuzz.distance import Levenshtein

from ..errors import InvalidInput
from .routetext import assistant_text, check_route_text, cost_options, format_route_text, parse_route_text, record_cost

FAILURE_REASONS = ("missing", "unparseable", "wrong_endpoints", "out_of_bounds", "through_building", "jump",
                   "corner_cut", "loop")
BUILTINS = ("oracle", "shortest", "paper", "greedy")
OPTIMALITY_TOLERANCE = 0.01


# ---------------------------------------------------------------- distances
def edit_distance(a, b) -> float:
    """Normalised Levenshtein distance between two cell sequences (``N x 2`` ints): distance / max length."""
    a = np.asarray(a, dtype=np.int64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.int64).reshape(-1, 2)
    n = max(len(a), len(b))
    if n == 0:
        return 0.0
    # cells as single integers (a pairing that is injective for coordinates below 2**31)
    ka = (a[:, 1] << 32) + a[:, 0]
    kb = (b[:, 1] << 32) + b[:, 0]
    return Levenshtein.distance(ka.tolist(), kb.tolist()) / n


@numba.njit(cache=True)
def _frechet(p, q):
    n, m = p.shape[0], q.shape[0]
    prev = np.empty(m)
    cur = np.empty(m)
    for i in range(n):
        for j in range(m):
            d = math.hypot(p[i, 0] - q[j, 0], p[i, 1] - q[j, 1])
            if i == 0 and j == 0:
                best = d
            elif i == 0:
                best = max(cur[j - 1], d)
            elif j == 0:
                best = max(prev[j], d)
            else:
                best = max(min(prev[j], prev[j - 1], cur[j - 1]), d)
            cur[j] = best
        prev, cur = cur, prev
    return prev[m - 1]


def discrete_frechet(p, q) -> float:
    """Discrete Fréchet distance between two point sequences (``N x 2``, same units as the input)."""
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 2)
    q = np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0 or len(q) == 0:
        raise ValueError("discrete_frechet needs two non-empty sequences")
    return float(_frechet(p, q))


# ---------------------------------------------------------------- validation
def _record_cells(rec: dict, key: str) -> tuple[int, int]:
    try:
        v = rec["meta"][key]
        return int(v[0]), int(v[1])
    except (KeyError, TypeError, ValueError, IndexError):
        raise InvalidInput(f"record {rec.get('id')!r} has no meta.{key} [ix, iy]; is it a CTMap dataset record?") from None


def oracle_cells(twin, records: list[dict], warnings: list[str] | None = None) -> list[np.ndarray]:
    """The oracle route of every record: its own answer when that is valid on this twin, else replanned.

    A record's answer is the planner's route at dataset time (losslessly simplified); it is replanned
    with the record's objective when the twin's version differs or the answer does not validate.
    """
    grid = twin.grid()
    out = []
    for rec in records:
        s, d = _record_cells(rec, "start"), _record_cells(rec, "end")
        cells = None
        if rec.get("meta", {}).get("twin_version") in (None, twin.version):
            try:
                text = assistant_text(rec)
            except (StopIteration, KeyError, TypeError):
                text = None
            cells, _ = check_route_text(grid, text, s, d)
        if cells is None:
            objective = rec["meta"].get("objective", "inverse-signal")
            cells = grid.route_cells(s, d, objective, **cost_options(rec)).cells
            if warnings is not None:
                warnings.append(f"record {rec.get('id')}: oracle replanned on twin version {twin.version}")
        out.append(np.asarray(cells, dtype=np.int64))
    return out


# ---------------------------------------------------------------- scoring
def score(twin, records: list[dict], texts: dict, stars: list[np.ndarray], *, model: str = "model",
          max_segment_m: float | None = None, details: list | None = None) -> tuple[dict, dict]:
    """Score one model's texts (``{id: text}``) against the oracle routes ``stars``.

    Returns ``(row, failures)``: the table row ``{model, success, coverage, optimality,
    edit_distance, frechet_m, n, valid, revisits}`` (percentages 0..100; distances None when nothing
    is valid) with a 95 % bootstrap interval per metric (:func:`bootstrap_ci95`: ``coverage_ci95``, ...)
    and the failure counts ``{reason: count}`` over :data:`FAILURE_REASONS`. ``revisits`` counts the
    invalid answers whose waypoints come back to one of their own (a walk in a loop), whatever their
    first failing check: the reasons name one check each, and a free answer that went round in
    circles fails ``wrong_endpoints`` first.
    """
    grid = twin.grid()
    failures = {r: 0 for r in FAILURE_REASONS}
    ratios, optimal, edits, frechets = [], 0, [], []
    valid_flags, optimal_flags = [], []  # per query / per valid route, for the bootstrap intervals
    revisits = 0
    c = grid.cell_size
    for rec, star in zip(records, stars):
        rid = rec.get("id")
        s, d = tuple(star[0]), tuple(star[-1])
        seg = max_segment_m if max_segment_m is not None else rec.get("meta", {}).get("waypoint_spacing_m")
        if rid not in texts:
            cells, reason = None, "missing"
        else:
            cells, reason = check_route_text(grid, texts[rid], s, d, max_segment_m=seg)
        entry = {"id": rid, "model": model, "valid": cells is not None, "reason": reason}
        valid_flags.append(cells is not None)
        if cells is None:
            failures[reason] += 1
            ratios.append(0.0)
            revisits += reason not in ("missing", "unparseable") and _revisits(texts[rid])
        else:
            j_star, j = record_cost(grid, star, rec), record_cost(grid, cells, rec)
            ratio = 1.0 if j <= j_star else j_star / j
            ratios.append(ratio)
            optimal_flags.append(bool(j <= (1.0 + OPTIMALITY_TOLERANCE) * j_star + 1e-12))
            optimal += optimal_flags[-1]
            edits.append(edit_distance(cells, star))
            frechets.append(discrete_frechet((cells + 0.5) * c, (star + 0.5) * c))
            entry.update(j=j, j_star=j_star, ratio=ratio, edit_distance=edits[-1], frechet_m=frechets[-1])
        if details is not None:
            details.append(entry)
    n = len(records)
    valid = len(edits)
    row = {
        "model": model,
        "success": 100.0 * valid / n if n else None,
        "coverage": 100.0 * float(np.mean(ratios)) if n else None,
        "optimality": 100.0 * optimal / valid if valid else None,
        "edit_distance": float(np.mean(edits)) if valid else None,
        "frechet_m": float(np.mean(frechets)) if valid else None,
        "n": n,
        "valid": valid,
        "revisits": revisits,
        **bootstrap_ci95(ratios, valid_flags, optimal_flags, edits),
    }
    return row, failures


def _revisits(text: str) -> bool:
    """Whether a route text's waypoints come back to one of their own."""
    wp = [tuple(w) for w in parse_route_text(text).tolist()]
    return len(set(wp)) < len(wp)


BOOTSTRAP_RESAMPLES = 2000


def bootstrap_ci95(ratios, valid, optimal, edits, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> dict:
    """95 % percentile-bootstrap intervals of the row's metrics, resampling queries with replacement
    (``resamples`` times, a fixed seed, so a row's intervals are reproducible): ``coverage_ci95``,
    ``success_ci95``, ``optimality_ci95`` (over the valid routes of each resample) and
    ``edit_distance_ci95``; ``[lo, hi]`` in the row's units, None where the metric is undefined."""
    n = len(ratios)
    keys = ("coverage_ci95", "success_ci95", "optimality_ci95", "edit_distance_ci95")
    if n == 0:
        return dict.fromkeys(keys)
    ratio = np.asarray(ratios, np.float64)
    ok = np.asarray(valid, bool)
    opt = np.zeros(n)
    opt[ok] = np.asarray(optimal, np.float64)
    edit = np.zeros(n)
    edit[ok] = np.asarray(edits, np.float64)
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    n_ok = ok[idx].sum(axis=1)
    has = n_ok > 0

    def ci(values, scale=1.0):
        if values is None or len(values) == 0:
            return None
        lo, hi = np.percentile(values, [2.5, 97.5])
        return [float(scale * lo), float(scale * hi)]

    return {
        "coverage_ci95": ci(ratio[idx].mean(axis=1), 100.0),
        "success_ci95": ci(n_ok / n, 100.0),
        "optimality_ci95": ci(opt[idx].sum(axis=1)[has] / n_ok[has], 100.0) if ok.any() else None,
        "edit_distance_ci95": ci(edit[idx].sum(axis=1)[has] / n_ok[has]) if ok.any() else None,
    }


# ---------------------------------------------------------------- built-in rows
def greedy_route(grid, start, end, max_steps: int | None = None) -> np.ndarray:
    """A greedy signal-following walk from ``start`` to ``end`` (cells), the heuristic baseline.

    At each step, among the legal unvisited neighbours (walkable, no corner cutting) it steps to
    ``end`` when adjacent, else to the strongest-signal neighbour among those that bring it closer
    (straight-line) to ``end``, else to the strongest-signal unvisited neighbour. It stops when it
    arrives, is stuck, or after ``max_steps`` (default 4 x the octile distance + 100). The returned
    path need not reach ``end``: the harness then counts it as ``wrong_endpoints``.
    """
    walk = grid.walkable
    ny, nx = walk.shape
    S = grid.rss_dbm if grid.rss_dbm is not None else np.zeros(walk.shape, np.float32)
    cur = (int(start[0]), int(start[1]))
    end = (int(end[0]), int(end[1]))
    dx0, dy0 = abs(end[0] - cur[0]), abs(end[1] - cur[1])
    if max_steps is None:
        max_steps = int(4 * (max(dx0, dy0) + 0.5 * min(dx0, dy0)) + 100)
    path, seen = [cur], {cur}
    while cur != end and len(path) <= max_steps:
        cands = []
        for ddx in (-1, 0, 1):
            for ddy in (-1, 0, 1):
                if ddx == 0 and ddy == 0:
                    continue
                x, y = cur[0] + ddx, cur[1] + ddy
                if not (0 <= x < nx and 0 <= y < ny) or not walk[y, x] or (x, y) in seen:
                    continue
                if ddx and ddy and not (walk[cur[1], x] and walk[y, cur[0]]):
                    continue
                cands.append((x, y))
        if not cands:
            break
        if end in cands:
            nxt = end
        else:
            here = math.hypot(end[0] - cur[0], end[1] - cur[1])
            closer = [p for p in cands if math.hypot(end[0] - p[0], end[1] - p[1]) < here]
            pool = closer or cands
            nxt = max(pool, key=lambda p: (float(S[p[1], p[0]]), -math.hypot(end[0] - p[0], end[1] - p[1])))
        path.append(nxt)
        seen.add(nxt)
        cur = nxt
    return np.asarray(path, dtype=np.int64)


def builtin_texts(twin, records: list[dict], name: str, stars: list[np.ndarray] | None = None) -> dict:
    """``{id: text}`` of a built-in row: ``oracle``, ``shortest``, ``paper`` or ``greedy``."""
    if name not in BUILTINS:
        raise InvalidInput(f"unknown built-in row '{name}'; choose from {', '.join(BUILTINS)}")
    if name == "oracle":
        out = {}
        for rec, star in zip(records, stars if stars is not None else oracle_cells(twin, records)):
            out[rec.get("id")] = assistant_text(rec) if stars is None or rec.get("meta", {}).get("twin_version") in (None, twin.version) else format_route_text(star)
        return out
    grid = twin.grid()
    ends = [(_record_cells(r, "start"), _record_cells(r, "end")) for r in records]
    if name == "greedy":
        return {r.get("id"): format_route_text(greedy_route(grid, s, d)) for r, (s, d) in zip(records, ends)}
    c = grid.cell_size
    routes = grid.route_many([(((s[0] + 0.5) * c, (s[1] + 0.5) * c), ((d[0] + 0.5) * c, (d[1] + 0.5) * c))
                              for s, d in ends], objective=name)
    return {r.get("id"): format_route_text(rt.cells) for r, rt in zip(records, routes)}


def _as_texts(preds) -> dict:
    """``{id: text}`` from a list of ``{"id", "text"}`` lines or a mapping."""
    if isinstance(preds, dict):
        return {str(k): v for k, v in preds.items()}
    out = {}
    for n, p in enumerate(preds, 1):
        if not isinstance(p, dict) or "id" not in p:
            raise InvalidInput(f"prediction {n} is not an object with 'id' and 'text'")
        out[str(p["id"])] = p.get("text")
    return out


def _n_capped(preds) -> int:
    """How many prediction lines say their query stopped at the decoder's time cap (``"capped": true``)."""
    return 0 if isinstance(preds, dict) else sum(1 for p in preds if isinstance(p, dict) and p.get("capped"))


def _astar_answers(preds, ids: set) -> dict | None:
    """``{exact, greedy, unfinished}`` counts of the A* pass that answered each scored query (the
    predictions' ``astar_pass``, written by ``search="astar"``); None when no prediction says (not an
    A* row). A query without a prediction counts as unfinished."""
    if isinstance(preds, dict) or not any(isinstance(p, dict) and "astar_pass" in p for p in preds):
        return None
    got = {str(p.get("id")): p.get("astar_pass") for p in preds if isinstance(p, dict)}
    out = {"exact": 0, "greedy": 0, "unfinished": 0}
    for i in ids:
        out[got.get(str(i)) if got.get(str(i)) in out else "unfinished"] += 1
    return out


def evaluate(twin, records: list[dict], predictions=None, *, builtin=(), max_segment_m: float | None = None,
             details: bool = False) -> dict:
    """Score route models on dataset ``records`` over ``twin``.

    ``predictions``: one model's outputs (a list of ``{"id", "text"}`` or ``{id: text}``; row name
    ``model``), or ``{model_name: outputs}`` for several. ``builtin``: names from :data:`BUILTINS`
    (True = all) for reference rows computed here. A row whose predictions say which A* pass answered
    (``astar_pass``) carries ``exact_share`` (share of its queries, 0..1, answered by the exact pass:
    the model's most likely route; a greedy pass is not admissible) and ``astar_answers`` (the counts). Returns ``{"rows": [...], "failures": {model:
    {reason: count}}, "warnings": [...]}`` (plus ``"queries"`` per-query entries when ``details``).
    """
    if not records:
        raise InvalidInput("no test records to evaluate")
    ids = [r.get("id") for r in records]
    if len(set(ids)) != len(ids):
        raise InvalidInput("test records have duplicate ids")
    warnings: list[str] = []
    stars = oracle_cells(twin, records, warnings)
    models: dict[str, dict] = {}
    names = list(BUILTINS) if builtin is True else list(builtin or ())
    for name in names:
        models[name] = builtin_texts(twin, records, name, stars)
    capped: dict[str, int] = {}  # predictions whose query stopped at the decoder's time cap, per model
    passes: dict[str, dict | None] = {}  # the A* pass that answered each query, per A* row
    if predictions is not None:
        if isinstance(predictions, dict) and predictions and all(isinstance(v, (list, dict)) for v in predictions.values()):
            named = predictions
        else:
            named = {"model": predictions}
        for name, preds in named.items():
            models[name] = _as_texts(preds)
            capped[name] = _n_capped(preds)
            passes[name] = _astar_answers(preds, ids)
    if not models:
        raise InvalidInput("nothing to evaluate: give predictions or built-in rows")
    rows, failures, queries = [], {}, []
    known = set(ids)
    for name, texts in models.items():
        extra = set(texts) - known
        if extra:
            warnings.append(f"{name}: {len(extra)} predictions have ids not in the test records (ignored)")
        row, fails = score(twin, records, texts, stars, model=name, max_segment_m=max_segment_m,
                           details=queries if details else None)
        if capped.get(name):
            fails["capped"] = row["capped"] = capped[name]  # beside the reasons: how many ran out of time
        if passes.get(name) is not None:  # an A* row: the share of its queries the exact pass answered
            row["astar_answers"] = passes[name]
            row["exact_share"] = passes[name]["exact"] / len(records)
        rows.append(row)
        failures[name] = fails
    out = {"rows": rows, "failures": failures, "warnings": warnings}
    if details:
        out["queries"] = queries
    return out


def markdown_table(result: dict) -> str:
    """The rows of :func:`evaluate` as a Markdown table (Table I layout plus failure counts)."""
    def f(v, nd=1):
        return "-" if v is None else f"{v:.{nd}f}"

    def ci(v, nd=1):
        return "-" if v is None else f"{v[0]:.{nd}f}-{v[1]:.{nd}f}"

    lines = ["| Model | Success (%) | Coverage (%) | Optimality (%) | Edit dist. | Fréchet (m) | n | Failures | "
             "95 % CI: success / coverage |",
             "|---|---:|---:|---:|---:|---:|---:|---|---|"]
    for row in result["rows"]:
        fails = result["failures"].get(row["model"], {})
        ftxt = ", ".join(f"{k} {v}" for k, v in fails.items() if v) or "none"
        if row.get("revisits"):
            ftxt += f"; {row['revisits']} revisit a waypoint"
        if row.get("astar_answers"):  # an A* row: which pass answered
            ftxt += "; A* answered by " + ", ".join(f"{k} {v}" for k, v in row["astar_answers"].items() if v)
        lines.append(f"| {row['model']} | {f(row['success'])} | {f(row['coverage'])} | {f(row['optimality'])} | "
                     f"{f(row['edit_distance'], 3)} | {f(row['frechet_m'], 1)} | {row['n']} | {ftxt} | "
                     f"{ci(row.get('success_ci95'))} / {ci(row.get('coverage_ci95'))} |")
    return "\n".join(lines) + "\n"


def table_figure(rows: list[dict], path) -> str:
    """Bar chart of success, coverage and optimality per model; returns the file name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["model"] for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(rows)), 3.6))
    for k, (key, label) in enumerate((("success", "success"), ("coverage", "coverage"), ("optimality", "optimality"))):
        ax.bar(x + (k - 1) * 0.27, [r[key] or 0 for r in rows], 0.27, label=label + " (%)")
    ax.set_xticks(x, names, rotation=25, ha="right", fontsize=8)
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    ax.set_title("Route models on the test split (Table I)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name
