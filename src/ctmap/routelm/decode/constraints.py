"""The validity rules of constrained decoding: :class:`RouteConstraints` and :class:`RouteState`.

What a waypoint may be, given the route so far (in bounds, walkable, no corner cut, no cell twice,
never over the destination, the destination still 4-connected reachable), checked per move
(:meth:`RouteConstraints.segment`, :meth:`RouteConstraints.advance`) or for every move of a cell at
once on the map alone (:meth:`RouteConstraints.map_moves`, from the per-model move table
:func:`_move_table`). Connectivity only: no cost, no distance, no signal enters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage

from ...errors import InvalidQuery, NoRoute
from ...routing.geometry import bresenham


_FOUR = ndimage.generate_binary_structure(2, 1)


@dataclass
class RouteState:
    """A partial route during constrained decoding."""

    pos: tuple[int, int]
    waypoints: list[tuple[int, int]]
    cells: np.ndarray  # N x 2: every cell of the route so far
    visited: np.ndarray | None  # bool [ny, nx]: cells on the route so far (None: not materialised)
    labels: np.ndarray | None  # int [ny, nx]: 4-connected components of walkable & ~visited (0 = not free)

    def light(self) -> "RouteState":
        """The same state without its grids (kept on a backtracking stack; see ``materialise``)."""
        return RouteState(self.pos, self.waypoints, self.cells, None, None)


class RouteConstraints:
    """Validity rules of constrained decoding on one twin, for one destination.

    walkable : bool ``[ny, nx]``; end : destination cell ``(ix, iy)``; max_segment : longest segment
    (Euclidean, cells) a waypoint may be from the previous one; max_waypoints : length budget of the
    route in waypoints (a waypoint is refused when even straight segments of ``max_segment`` could
    no longer reach the end within the budget; a geometric bound, no search).
    """

    def __init__(self, walkable: np.ndarray, end: tuple[int, int], max_segment: float, max_waypoints: int = 10**9):
        self.walk = np.asarray(walkable, bool)
        self.ny, self.nx = self.walk.shape
        self.end = (int(end[0]), int(end[1]))
        self.max_segment = float(max_segment)
        self.max_waypoints = int(max_waypoints)
        self._fresh = self.nx * self.ny  # labels given to closed-off pockets (above any full labelling's)
        self._map_table = None  # what map_moves reads: its moves' table and the padded walkable grid
        if not self.inside(self.end) or not self.walk[self.end[1], self.end[0]]:
            raise InvalidQuery(f"destination {self.end} is not a walkable cell of the map")

    def inside(self, c) -> bool:
        return 0 <= c[0] < self.nx and 0 <= c[1] < self.ny

    def _labels(self, visited: np.ndarray) -> np.ndarray:
        return ndimage.label(self.walk & ~visited, structure=_FOUR)[0]

    def start(self, start: tuple[int, int]) -> RouteState:
        """The state at the start cell; NoRoute when the destination cannot be reached from it."""
        s = (int(start[0]), int(start[1]))
        if not self.inside(s) or not self.walk[s[1], s[0]]:
            raise InvalidQuery(f"start {s} is not a walkable cell of the map")
        if s == self.end:
            raise InvalidQuery("start and destination are the same cell")
        visited = np.zeros_like(self.walk)
        visited[s[1], s[0]] = True
        labels = self._labels(visited)
        # the start itself is visited: the destination must touch a component the start borders
        st = RouteState(s, [s], np.array([s], dtype=np.int64), visited, labels)
        if not self._touches_end_component(st):
            raise NoRoute(f"no walkable route joins {s} and {self.end}")
        return st

    def materialise(self, st: RouteState) -> RouteState:
        """Rebuild the visited and component grids of a light state (in place; returns it)."""
        if st.visited is None:
            st.visited = np.zeros_like(self.walk)
            st.visited[st.cells[:, 1], st.cells[:, 0]] = True
            st.labels = self._labels(st.visited)
        return st

    def _touches_end_component(self, st: RouteState) -> bool:
        lab = st.labels[self.end[1], self.end[0]]
        x, y = st.pos
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            c = (x + dx, y + dy)
            if self.inside(c) and st.labels[c[1], c[0]] == lab:
                return True
        return False

    def hops_to_end(self, w) -> int:
        """Fewest segments of at most ``max_segment`` that could join ``w`` to the end (straight-line bound)."""
        return int(np.ceil(np.hypot(w[0] - self.end[0], w[1] - self.end[1]) / self.max_segment - 1e-9))

    def segment(self, st: RouteState, w: tuple[int, int]) -> np.ndarray | None:
        """Cells of ``p -> w`` (``p`` excluded) when the segment is legal and ``w`` can still reach the end.

        Legal: in bounds, walkable, no corner cut, no visited cell, not over the end (only onto
        it); reachable: ``w`` is the end or
        lies in the end's component of the free cells (the exact check after using the segment's
        cells up is :meth:`advance`).
        """
        if w == st.pos or not self.inside(w):
            return None
        if np.hypot(w[0] - st.pos[0], w[1] - st.pos[1]) > self.max_segment + 1e-6:
            return None
        if len(st.waypoints) + self.hops_to_end(w) >= self.max_waypoints:
            return None  # could not finish within the length budget
        if w != self.end and st.labels[w[1], w[0]] != st.labels[self.end[1], self.end[0]]:
            return None
        line = bresenham(st.pos[0], st.pos[1], w[0], w[1])
        cells = line[1:]
        xs, ys = cells[:, 0], cells[:, 1]
        if not np.all(self.walk[ys, xs]) or np.any(st.visited[ys, xs]):
            return None
        if w != self.end and np.any((xs == self.end[0]) & (ys == self.end[1])):
            return None  # it would pass over the destination, which the route then could never end on
        d = np.diff(line, axis=0)
        diag = (d[:, 0] != 0) & (d[:, 1] != 0)
        if np.any(diag):
            a, dd = line[:-1][diag], d[diag]
            if not np.all(self.walk[a[:, 1], a[:, 0] + dd[:, 0]] & self.walk[a[:, 1] + dd[:, 1], a[:, 0]]):
                return None
        return cells

    def map_moves(self, pos, moves: tuple) -> np.ndarray:
        """Indices of ``moves`` (``(dx, dy)`` pairs) legal from ``pos`` on the map alone, all at once:
        the rules of :meth:`segment` without the route's own cells, the budget or the reachability
        (the graph of :func:`decode_most_likely`, where no route is built yet)."""
        if self._map_table is None or self._map_table[0] is not moves:  # once per search
            ok, need, inner = _move_table(moves, self.max_segment)
            pad = int(np.abs(need).max()) + 1
            self._map_table = (moves, ok, need, inner, pad, np.pad(self.walk, pad))  # out of bounds: not walkable
        _, ok, need, inner, pad, walk = self._map_table
        x, y = pos
        legal = ok & walk[need[..., 1] + y + pad, need[..., 0] + x + pad].all(axis=1)
        ex, ey = self.end
        if abs(ex - x) <= pad and abs(ey - y) <= pad:  # never over the destination, only onto it
            legal &= ~((inner[..., 0] + x == ex) & (inner[..., 1] + y == ey)).any(axis=1)
        return np.flatnonzero(legal)

    def advance(self, st: RouteState, w: tuple[int, int], cells: np.ndarray,
                in_place: bool = False) -> RouteState | None:
        """The state after moving along ``cells`` to ``w``; None if the end became unreachable.

        ``in_place``: the new state takes over ``st``'s grids (``st`` is spent unless None is
        returned, in which case its grids are as they were): for a search that never goes back."""
        visited = st.visited if in_place else st.visited.copy()
        visited[cells[:, 1], cells[:, 0]] = True
        route = np.concatenate([st.cells, cells])
        if w == self.end:
            return RouteState(w, st.waypoints + [w], route, visited, st.labels)
        before = st.labels[cells[:, 1], cells[:, 0]] if in_place else None
        labels = self._labels_after(st.labels, visited, cells, in_place)
        nxt = RouteState(w, st.waypoints + [w], route, visited, labels)
        if self._touches_end_component(nxt):
            return nxt
        if in_place:  # undo
            visited[cells[:, 1], cells[:, 0]] = False
            st.labels[cells[:, 1], cells[:, 0]] = before
        return None

    def _labels_after(self, labels: np.ndarray, visited: np.ndarray, cells: np.ndarray, in_place: bool = False,
                      margin: int = 3) -> np.ndarray:
        """The component labels once ``cells`` are used up (``visited`` includes them).

        The free cells of a small window around ``cells`` are labelled. When the cells' free
        4-neighbours all fall in one piece of the window, removing the cells splits nothing (any
        path through them can go round): the labels stay, the cells become 0. When they fall in
        several pieces but at most one of those reaches the window's sides (inside the map), the
        others are pockets the route has closed off, whole components now: they get new labels
        and the rest stays. Otherwise (a possible split farther out) the free cells are labelled
        afresh. Each gives the components of a full labelling. ``in_place``: ``labels`` may be
        changed when nothing splits (the cells' labels are written into it).
        """
        x0, y0 = np.maximum(cells.min(axis=0) - margin, 0)
        x1, y1 = np.minimum(cells.max(axis=0) + margin + 1, (self.nx, self.ny))
        win = self.walk[y0:y1, x0:x1] & ~visited[y0:y1, x0:x1]
        used = np.zeros_like(win)
        used[cells[:, 1] - y0, cells[:, 0] - x0] = True
        near = ndimage.binary_dilation(used, structure=_FOUR) & win
        sub = ndimage.label(win, structure=_FOUR)[0]
        pieces = np.unique(sub[near])
        pockets = pieces
        if len(pieces) > 1:
            sides = np.zeros_like(win)  # the window's sides that are not the map's edge
            sides[0, :] |= y0 > 0
            sides[-1, :] |= y1 < self.ny
            sides[:, 0] |= x0 > 0
            sides[:, -1] |= x1 < self.nx
            pockets = np.setdiff1d(pieces, sub[sides & win])
            if len(pieces) - len(pockets) > 1 or len(np.unique(labels[cells[:, 1], cells[:, 0]])) > 1:
                return self._labels(visited)
        out = labels if in_place and len(pieces) <= 1 else labels.copy()  # (advance undoes only the cells)
        out[cells[:, 1], cells[:, 0]] = 0
        if len(pieces) > 1:
            view = out[y0:y1, x0:x1]
            for p in pockets:
                self._fresh += 1
                view[sub == p] = self._fresh
        return out


@lru_cache(maxsize=8)
def _move_table(moves: tuple, max_segment: float):
    """Per move ``(dx, dy)``, relative to the waypoint it leaves: whether it is a move at all
    (non-zero, within ``max_segment``), the cells that must be walkable (its Bresenham cells after
    the start and the two side cells of each diagonal step: the corner rule of
    :meth:`RouteConstraints.segment`), and its cells before its end (the destination may not be
    among them). Padding repeats ``(0, 0)``, the waypoint itself. The same for every query of a model."""
    ok = np.zeros(len(moves), bool)
    need, inner = [], []
    for i, (dx, dy) in enumerate(moves):
        line = bresenham(0, 0, dx, dy)
        d = np.diff(line, axis=0)
        diag = (d[:, 0] != 0) & (d[:, 1] != 0)
        a, dd = line[:-1][diag], d[diag]
        ok[i] = (dx or dy) and math.hypot(dx, dy) <= max_segment + 1e-6
        need.append(np.concatenate([line[1:], a + dd * [1, 0], a + dd * [0, 1]]))
        inner.append(line[1:-1])
    pad = lambda rows: np.stack([np.pad(r, ((0, max(map(len, rows)) - len(r)), (0, 0))) for r in rows])
    return ok, pad(need), pad(inner)
