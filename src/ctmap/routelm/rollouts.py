"""Rollout records: the model's own free walks, and the expert's way on from where they stand.

A Markov route model learns the expert's move from the expert's own waypoints. Walking freely, it
reaches waypoints the expert never visits, and from there it has learned nothing. Worse, its memory
of the way (``Preset.visited``) was only ever trained on loop-free expert routes, where the only
"visited" move is the step back. So it has never learned what a loop looks like. Imitation on the
learner's own states (DAgger: Ross, Gordon and Bagnell, 2011) fixes the first problem. Labelling those
states *with the walk as their memory* fixes the second.

A rollout record is a chat record in the dataset's format. Its answer is a prefix of the model's
free walk, ``walk[0..j]``, followed by the *way on* from ``walk[j]``: the exact planner's route,
under the record's objective, from that waypoint to the goal that crosses no cell of the walk so far
(:func:`way_on`). Walk and way on together are a valid route: the best one that keeps the walk.
``meta.teach_from = j``. Training (:func:`ctmap.routelm.train.train`) learns the moves from waypoint
``j`` on and reads the walk before it only as the waypoints' memory and previous move
(:func:`ctmap.routelm.batches.pack_markov`). So the model is taught how to leave its own state, not
the moves that led it there. A model with ``visited`` then meets, in training, loops of its own and
the way out of them.

This is training data, not a constraint: free decoding still takes the model's argmax over every move.
"""

from __future__ import annotations

import numpy as np

from ..errors import NoRoute
from ..routing import Grid, rasterize_polyline
from ..semantic.routetext import ROUTE_HEADER_RSS, assistant_text, format_route_text, parse_route_text, user_query
from .targets import Compactor


def way_on(grid, walk: np.ndarray, j: int, goal, objective: str = "inverse-signal", lam: float = 1.0):
    """``(cells, scratch grid)`` of the exact route from ``walk[j]`` to ``goal`` that keeps off
    every other cell of the polyline ``walk[0..j]``; ``(None, grid)`` when there is none (also when
    the walk already crossed the goal: no valid route keeps it). The scratch grid is the twin's with
    those cells closed (compact the way on with it, so that it stays off them)."""
    here, goal = tuple(int(v) for v in walk[j]), tuple(int(v) for v in goal)
    cells = rasterize_polyline(walk[:j + 1])
    if goal in set(map(tuple, cells.tolist())):
        return None, grid
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < grid.nx) & (cells[:, 1] >= 0) & (cells[:, 1] < grid.ny)
    open_ = grid.walkable.copy()
    open_[cells[inside, 1], cells[inside, 0]] = False
    open_[here[1], here[0]] = open_[goal[1], goal[0]] = True
    scratch = Grid(open_, grid.rss_dbm, grid.cell_size, serving=grid.serving, sinr_db=grid.sinr_db,
                   floor_dbm=grid.floor_dbm)
    try:
        return np.asarray(scratch.route_cells(here, goal, objective, lam=lam).cells), scratch
    except NoRoute:
        return None, scratch


def rollout_states(grid, rec: dict, walk: np.ndarray, k: int, rng: np.random.Generator) -> list[int]:
    """Up to ``k`` waypoint indices of ``walk`` to label: its last state that can go on (a walkable
    waypoint on the map, not the goal, none repeated before it) and random others off the record's
    route. ``walk``: the waypoints of the model's free answer to ``rec``'s query."""
    goal = tuple(rec["meta"]["end"])
    route = set(map(tuple, rasterize_polyline(parse_route_text(assistant_text(rec))).tolist()))
    ok, seen = [], set()
    for j, (x, y) in enumerate(map(tuple, walk.tolist())):
        if (x, y) in seen:  # the loop closes: decoding stops here
            break
        seen.add((x, y))
        if 0 <= x < grid.nx and 0 <= y < grid.ny and grid.walkable[y, x] and (x, y) != goal:
            ok.append(j)
    if not ok or k < 1:
        return []
    last, off = ok[-1], [j for j in ok[:-1] if tuple(walk[j]) not in route]
    pick = rng.choice(len(off), min(k - 1, len(off)), replace=False) if off else []
    return sorted({last, *(off[int(i)] for i in pick)})


def rollout_records(grid, rec: dict, walk_text: str, k: int, rng: np.random.Generator, tag: str,
                    tol: float = 0.005) -> list[dict]:
    """The rollout records of one free answer ``walk_text`` to ``rec``'s query (see the module docstring):
    one per state of :func:`rollout_states` with a way on. The way on is compacted within the
    record's waypoint spacing, as the training targets are; ids ``"{tag}_{i}"``."""
    meta = rec["meta"]
    walk = parse_route_text(walk_text)
    if len(walk) == 0 or tuple(walk[0]) != tuple(meta["start"]):
        return []
    objective = meta.get("objective", "inverse-signal")
    lam = float(meta["lam"]) if meta.get("lam") is not None else 1.0
    spacing = float(meta.get("waypoint_spacing_m", 10.0) or 10.0) / grid.cell_size
    with_rss = assistant_text(rec).strip().startswith(ROUTE_HEADER_RSS) and grid.rss_dbm is not None
    system = [m for m in rec["messages"] if m.get("role") == "system"]
    out = []
    for j in rollout_states(grid, rec, walk, k, rng):
        cells, scratch = way_on(grid, walk, j, meta["end"], objective, lam)
        if cells is None or len(cells) < 2:
            continue
        wp = np.vstack([walk[:j + 1], Compactor(scratch, objective, tol, spacing, lam)(cells)[1:]])
        inside = (wp[:, 0] >= 0) & (wp[:, 0] < grid.nx) & (wp[:, 1] >= 0) & (wp[:, 1] < grid.ny)
        if with_rss and not inside.all():
            continue
        rss = grid.rss_dbm[wp[:, 1], wp[:, 0]] if with_rss else None
        out.append({"id": f"{tag}_{len(out)}", "messages": system + [
            {"role": "user", "content": user_query(wp[0], wp[-1])},
            {"role": "assistant", "content": format_route_text(wp, rss)}],
            "meta": {"start": [int(v) for v in wp[0]], "end": [int(v) for v in wp[-1]], "objective": objective,
                     "waypoint_spacing_m": float(meta.get("waypoint_spacing_m", 10.0) or 10.0),
                     "lam": meta.get("lam"), "teach_from": int(j), "source": "rollout", "of": rec.get("id")}})
    return out
