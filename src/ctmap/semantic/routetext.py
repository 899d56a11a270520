"""The route-text format of CTMap's chat records: the one home of what a record's texts say.

A record (:mod:`ctmap.semantic.dataset`) asks, in its system and user messages, for a route from
one cell to another, and answers with a route text, ``"Route (x, y, RSS dBm): (40, 60, -78.1) ..."``
(or ``"Route (x, y): (40, 60) ..."`` without RSS). This module owns that format, for the dataset
builder, the evaluation harness and the route language model alike:

* the messages: :data:`SYSTEM_PROMPT`, :func:`user_query` (the user template), :func:`user_text` /
  :func:`assistant_text` (a record's messages), :func:`chat_record_problem` (is it a chat record);
* the route text: :func:`format_route_text` (the one writer), :func:`parse_route_text` (the one,
  lenient, reader), :func:`simplify_route` (the lossless waypoints a route text holds) and
  :func:`route_text_cells` (the cells of a route text: its waypoints rasterised);
* what a reader of an answer needs of the record: :func:`check_route_text` (the harness's strict
  validation of a text against the query's ends and spacing) and :func:`record_cost` (the cost
  ``J`` of a route's cells under the record's objective and options, :func:`cost_options`).

Coordinates in the texts are integer cell indices ``(ix, iy)`` (= metres in the local frame at 1 m
cells). The waypoints are a *lossless* simplification of the route's cells: joining them with
:func:`ctmap.routing.rasterize_polyline` (8-connected Bresenham lines) reproduces the route cell for
cell, so the harness and the route model read a short text and still judge the exact route.
"""

from __future__ import annotations

import math
import re

import numpy as np

from ..routing import path_cost, rasterize_polyline, validate_cells
from ..routing.geometry import bresenham

SYSTEM_PROMPT = "You are a navigation assistant specialized in wireless connectivity optimization."
USER_TEMPLATE = "Find the strongest-signal path from ({xs}, {ys}) to ({xd}, {yd}) using mmWave coverage data."
ROUTE_HEADER_RSS = "Route (x, y, RSS dBm):"
ROUTE_HEADER_XY = "Route (x, y):"
DEFAULT_WAYPOINT_SPACING_M = 10.0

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
    return rasterize_polyline(parse_route_text(text))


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


def user_text(record: dict) -> str:
    """The user message of a record."""
    return next(m["content"] for m in record["messages"] if m["role"] == "user")


def assistant_text(record: dict) -> str:
    """The assistant message of a record (its target route text)."""
    return next(m["content"] for m in record["messages"] if m["role"] == "assistant")


def chat_record_problem(record: dict) -> str | None:
    """What keeps ``record`` from being a chat record (``None`` when it has a ``messages`` list)."""
    if not isinstance(record, dict) or not isinstance(record.get("messages"), list):
        return "is not a chat record (no 'messages' list)"
    return None


# ---------------------------------------------------------------------- reading an answer
def check_route_text(grid, text: str, start, end, *, max_segment_m: float | None = None):
    """Parse and validate one model output. Returns ``(cells, None)`` or ``(None, reason)``.

    ``start`` / ``end`` are the expected end cells ``(ix, iy)``; ``max_segment_m`` the longest allowed
    polyline segment (Euclidean, metres; never below one diagonal step), None for no limit. Reasons: :data:`FAILURE_REASONS`.
    """
    if not isinstance(text, str):
        return None, "unparseable"
    wp = parse_route_text(text)
    if len(wp) == 0:
        return None, "unparseable"
    if tuple(wp[0]) != tuple(start) or tuple(wp[-1]) != tuple(end):
        return None, "wrong_endpoints"
    if len(wp) > 1 and max_segment_m is not None:
        seg = np.hypot(*np.diff(wp, axis=0).T) * grid.cell_size
        limit = max(float(max_segment_m), math.sqrt(2.0) * grid.cell_size)  # one diagonal step always allowed
        if np.any(seg > limit + 1e-6):
            return None, "jump"
    cells = rasterize_polyline(wp)
    reason = validate_cells(grid, cells)
    if reason is not None:
        return None, reason
    return cells, None


def cost_options(rec: dict) -> dict:
    """The cost options of a record's objective (``meta.threshold_dbm``, default -100 dBm;
    ``meta.lam``, default 1; a missing or null value takes the default, a zero is kept: ``lam = 0``
    is the balanced objective's shortest end, as in training): what the planner and
    :func:`record_cost` are given."""
    m = rec.get("meta", {})
    threshold, lam = m.get("threshold_dbm"), m.get("lam")
    return {"threshold_dbm": -100.0 if threshold is None else float(threshold),
            "lam": 1.0 if lam is None else float(lam)}


def record_cost(grid, cells, rec: dict) -> float:
    """``J`` of a route's cells under the record's objective and its options (``meta``; the
    inverse-signal objective when the record names none): the cost every row is scored by."""
    return path_cost(grid, cells, rec.get("meta", {}).get("objective", "inverse-signal"), **cost_options(rec))
