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
SHORTEST_USER_TEMPLATE = "Find the shortest path from ({xs}, {ys}) to ({xd}, {yd}) using mmWave coverage data."
ROUTE_HEADER_RSS = "Route (x, y, RSS dBm):"
ROUTE_HEADER_XY = "Route (x, y):"
VARIANTS = ("full", "no_system", "no_rss", "shortest_targets")

# one coordinate group: "(40, 60)", "(40, 60, -78.1)", "[40,60]", with optional spaces/signs/decimals
_NUM = r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
_GROUP = re.compile(rf"[\(\[]\s*({_NUM})\s*[,;\s]\s*({_NUM})(?:\s*[,;\s]\s*({_NUM}))?\s*[\)\]]")


def user_query(start_cell, end_cell, variant: str = "full") -> str:
    """The user message of a record: the paper's query template with integer cell coordinates.

    The ``shortest_targets`` ablation asks for the shortest path, matching its targets.
    """
    tpl = SHORTEST_USER_TEMPLATE if variant == "shortest_targets" else USER_TEMPLATE
    return tpl.format(xs=int(start_cell[0]), ys=int(start_cell[1]), xd=int(end_cell[0]), yd=int(end_cell[1]))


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
    separators, a third (RSS) value or none, decimals. Every parenthesised/bracketed group of two
    or three numbers counts as one waypoint, in order; the column header ``(x, y, RSS dBm)`` has no
    numbers and is skipped. Decimal coordinates are floored to the cell that contains them (cell
    indices equal metres at 1 m cells).

    Returns an ``N x 2`` int64 array of ``(ix, iy)``; ``N == 0`` when the text holds no coordinates
    (the harness counts that as "unparseable"). Never raises on a string.
    """
    if not isinstance(text, str):
        return np.zeros((0, 2), dtype=np.int64)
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
