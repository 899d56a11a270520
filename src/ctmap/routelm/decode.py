"""Decoding routes from a trained route model: free, constrained and waypoint modes.

Three ways to turn the model's token distribution into a route, each reported as its own row:

``free``
    Plain greedy generation (argmax over the whole vocabulary until ``[EOS]``), the analogue of what
    the paper measured. Nothing checks the output; the harness does.

``constrained``
    Generation restricted, token by token, to continuations that keep the route valid, so the
    result is valid by construction. The model writes one move token per waypoint (the step from
    the current waypoint ``p`` to the next ``w``); a move is allowed only when the straight segment
    ``p -> w`` (the dataset's Bresenham rasterisation) stays in bounds, on walkable cells, cuts no
    building corner and touches no cell already on the route, and when the destination is still
    reachable from ``w`` once the segment's cells are used up (4-connected components of the free
    cells: a 4-connected path is always a legal continuation, so the check never lets a route into a
    dead end). ``[EOS]`` follows the move that reaches the destination; the first waypoint is the
    start; the derived ``X Y DX DY`` are written by the decoder and ``R`` tokens are set to the
    twin's RSS at the waypoint (rounded to the token's whole dBm), so the stated signal is the true
    one. Moves are checked in the model's order, so only the few best candidates are ever checked.
    Segments are limited to the longest one in the training answers (``max_segment``, Euclidean
    cells): a learned bound, not a planner's. The choice among valid moves is the model's alone:
    beam search over waypoints scored by the sum of the model's log-probabilities of its moves
    (``beam=1`` is greedy, backing up at proven dead ends). No planner cost, distance or signal
    value enters the score; the reachability check is connectivity only. A valid move always exists
    (the first step of a 4-connected path to the end), and when none of the model's likeliest
    moves passes, every legal one is tried. If the length budget (:func:`_waypoint_budget`, a
    bound from the query's walkable shortest distance, never a move), the caller's time cap or, in
    context ``route``, the model's context runs out before the destination, the route is returned
    unfinished and the harness counts it invalid: those are the ways this mode can fail.

    With ``search="astar"`` (``--search astar``), the choice among valid moves is instead the
    model's *most likely route*, found exactly (:func:`decode_most_likely`). A model trained with
    Markov attention and read in context ``step`` gives each move a probability that depends on
    the current waypoint alone, so a route's log-probability is a sum of edge costs
    ``-log p(move | waypoint)`` over a graph of the map's cells, and the most likely route is a
    shortest path: A* over cells, each read by the model once, a greedy pass and then the exact
    one within the time cap. It cannot wander the way a beam can once all its hypotheses share a
    dead-end prefix (a courtyard filled waypoint by waypoint): a partial route dearer than one
    still open is never extended. Still no planner cost: only the model's probabilities.

    With ``samples`` (``--samples N``), the model also *draws* ``N`` routes under the same rules
    (:func:`sample_constrained`: at each waypoint a move sampled from the model's distribution
    restricted to the valid moves), and the answer is the cheapest of the search's route (beam or A*) and the
    draws under the query's objective (:func:`cheapest_route`: the cost ``J`` the harness scores,
    read off the twin's RSS map along each finished route). The model writes every candidate; the
    objective only chooses among whole routes, as a verifier would, and no planner searches. It
    is reported as its own row.

``waypoints``
    The model proposes waypoints (free generation); the exact planner of :mod:`ctmap.routing`
    joins consecutive proposals under the record's objective, unusable proposals (outside the
    map, in a building, unreachable) are skipped, and loops formed where joins overlap are cut.
    This is where the planner does the work: the LLM-A* idea, reported separately.

What the model reads before each move is the decoding ``context`` (:class:`_Reader`): ``step``
(the default) asks it afresh at every waypoint, "from here to the destination", with that
waypoint's tokens only, exactly the start of a training answer; ``route`` gives it the query and
the whole route so far, as one growing answer. The model is trained the same way for both. With
the route so far in context, a model imitating optimal routes repeats its last move after a
forced deviation and drifts off (the compounding error of behaviour cloning); asked from where it
stands, it heads for the destination again (numbers in ``docs/RESULTS.md``). A model trained with
Markov attention (preset ``markov``) is read in context ``step`` exactly as it was trained: the
record's query and the route header once (their key/value cache kept), then the current
waypoint's ``X Y DX DY (R)`` alone at the positions after them.
"""

from __future__ import annotations

import copy
import heapq
import json
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import ndimage

from ..errors import CTMapError, InvalidInput, InvalidQuery, NoRoute
from ..routing.geometry import bresenham
from ..semantic.routetext import (SYSTEM_PROMPT, check_route_text, format_route_text, parse_route_text, record_cost,
                                  route_text_cells, simplify_route, user_query)
from .tokenizer import RouteTokenizer

DECODINGS = ("free", "constrained", "waypoints")
SEARCHES = ("beam", "astar")  # how constrained decoding chooses among valid moves
CONTEXTS = ("step", "route")
_FOUR = ndimage.generate_binary_structure(2, 1)


# ---------------------------------------------------------------------- loading
@dataclass
class RouteModel:
    """A trained route model loaded from its directory ``M``."""

    model: object
    tok: RouteTokenizer | None
    run: dict
    path: Path
    hf_tok: object = None

    seen: object = None  # the RSS map whose observations the model reads now

    @property
    def observes(self) -> bool:
        return bool(self.run.get("observe"))

    def see(self, twin) -> None:
        """Let an observing model read ``twin`` (its cell observations; recomputed when the map changes)."""
        if self.observes and self.seen is not twin.rss_dbm:
            from .observe import cell_features

            self.model.set_features(cell_features(twin.walkable, twin.rss_dbm))
            self.seen = twin.rss_dbm

    @property
    def markov(self) -> bool:
        """Trained with Markov attention (each waypoint reads the query and itself only)."""
        return self.tok is not None and bool(self.run.get("preset", {}).get("markov"))

    @property
    def n_positions(self) -> int:
        return int(getattr(self.model.config, "n_positions", 0) or self.run.get("n_positions", 2048))


def load_model(model_dir) -> RouteModel:
    """Load ``M/`` written by :func:`ctmap.routelm.train.train` (cached per resolved path)."""
    return _load_cached(str(Path(model_dir).resolve()))


@lru_cache(maxsize=4)
def _load_cached(path: str) -> RouteModel:
    p = Path(path)
    if not (p / "run.json").is_file() or not (p / "model").is_dir():
        raise InvalidInput(f"{p} is not a trained route model (no run.json / model/; train one with `ctmap train`)")
    run = json.loads((p / "run.json").read_text())
    from .model import set_threads

    set_threads(1)  # one-token steps gain nothing from threads, and lose much on a shared CPU
    if run.get("base_model"):
        from peft import PeftModel
        from transformers import AutoModelForCausalLM, AutoTokenizer

        base = AutoModelForCausalLM.from_pretrained(run["base_model"], local_files_only=True)
        model = PeftModel.from_pretrained(base, str(p / "model"))
        hf_tok = AutoTokenizer.from_pretrained(str(p / "hf_tokenizer"), local_files_only=True)
        model.eval()
        return RouteModel(model, None, run, p, hf_tok)
    from transformers import GPT2LMHeadModel

    model = GPT2LMHeadModel.from_pretrained(str(p / "model"))
    tok = RouteTokenizer.load(p / "tokenizer.json")
    if run.get("observe"):
        from .observe import VERSION, ObservingLM

        if run.get("observe_version") != VERSION:
            raise InvalidInput(f"{p} was trained on observations of version {run.get('observe_version')}, "
                               f"this CTMap computes version {VERSION}: train the model again")
        model = ObservingLM(model, tok.x0, tok.y0, tok.r0, tok.nx, tok.ny)
        model.load_projection(p / "model")
    model.eval()
    return RouteModel(model, tok, run, p)


def untuned_copy(rm: RouteModel, seed: int = 0) -> RouteModel:
    """The same architecture and tokenizer with fresh (untrained) weights: the zero-shot analogue."""
    from .model import Preset, build_model

    if rm.tok is None:
        raise InvalidQuery("the untuned copy is defined for task-tokenizer models only")
    preset = Preset(**{**rm.run["preset"], "observe": rm.observes})
    model = build_model(rm.tok, preset, n_positions=rm.n_positions, seed=seed)
    model.eval()
    return RouteModel(model, rm.tok, {**rm.run, "untuned": True}, rm.path)


# ---------------------------------------------------------------------- model stepping
class _Stepper:
    """Incremental forward passes with a key/value cache; log-probabilities as numpy arrays."""

    def __init__(self, model):
        self.model = model

    def start(self, ids: list[int]):
        """Run the prompt; returns ``(cache, logprobs of the next token)``."""
        import torch
        from transformers import DynamicCache

        cache = DynamicCache()
        with torch.no_grad():
            out = self.model(input_ids=torch.tensor([ids]), cache=cache, use_cache=True, logits_to_keep=1)
        return cache, _logsoftmax(out.logits[0, -1])

    def feed(self, cache, ids: list[int]):
        """Append ``ids`` to ``cache`` (in place); returns the log-probabilities after the last one."""
        import torch

        with torch.no_grad():
            out = self.model(input_ids=torch.tensor([ids]), cache=cache, use_cache=True, logits_to_keep=1)
        return _logsoftmax(out.logits[0, -1])


def _logsoftmax(logits) -> np.ndarray:
    import torch

    return torch.log_softmax(logits.float(), dim=-1).numpy()


class _Reader:
    """What the model reads before each move (the decoding context).

    Without ``prompt_at`` (context ``route``): the query and the route so far, one growing
    key/value cache. With it (context ``step``): before each move, the query *from the current
    waypoint* (``prompt_at(pos)``: the record's messages with that start) and that waypoint's tokens
    only, the start of a training answer; the route so far is not in the context (the cache is None).
    """

    def __init__(self, rm: "RouteModel", prompt: list[int], prompt_at=None):
        self.st = _Stepper(rm.model)
        self.prompt = prompt
        self.prompt_at = prompt_at
        self.stepwise = prompt_at is not None
        # a model trained with Markov attention reads, in context step, the query and the waypoint
        # alone, the waypoint at the positions after the query (as in its training)
        self.markov = self.stepwise and rm.markov
        self.base = None

    def begin(self, head: list[int]):
        """``(cache, logprobs)`` at the start; ``head`` is ``[HDR] X Y DX DY (R)`` of the start."""
        if self.markov:  # the query and the header are read once; a waypoint is X Y DX DY (R)
            if self.base is None or self.hdr != head[0]:
                self.base = self.st.start(self.prompt + [head[0]])[0]
            self.hdr = head[0]
            return None, self.after(None, head, None)
        self.hdr = head[0]
        cache, lp = self.st.start(self.prompt + head)
        return (None if self.stepwise else cache), lp

    def after(self, cache, ids: list[int], pos):
        """Log-probabilities of the next token after writing ``ids`` (``M X Y DX DY (R)``) to ``pos``."""
        if self.markov:  # the waypoint alone: without the move into it (or the header)
            lp = self.st.feed(self.base, ids[1:])
            self.base.crop(-(len(ids) - 1))  # back to the query and the header
            return lp
        if not self.stepwise:
            return self.st.feed(cache, ids)
        return self.st.start(self.prompt_at(pos) + [self.hdr] + ids[1:])[1]

    def after_many(self, items: list[tuple]) -> list[np.ndarray]:
        """:meth:`after` for several ``(cache, ids, pos)`` (a beam's new waypoints). A Markov reader
        reads them in one batched call: every waypoint reads the same query cache."""
        if not self.markov or len(items) < 2 or len({len(ids) for _, ids, _ in items}) > 1:
            return [self.after(cache, ids, pos) for cache, ids, pos in items]
        import torch
        from transformers import DynamicCache

        b = len(items)
        cache = DynamicCache(ddp_cache_data=[(la.keys.expand(b, -1, -1, -1), la.values.expand(b, -1, -1, -1))
                                             for la in self.base.layers])
        with torch.no_grad():
            out = self.st.model(input_ids=torch.tensor([ids[1:] for _, ids, _ in items]), cache=cache, use_cache=True,
                                logits_to_keep=1)
        return [_logsoftmax(out.logits[i, -1]) for i in range(b)]


# ---------------------------------------------------------------------- constraints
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


# ---------------------------------------------------------------------- decoders
@dataclass(order=True)
class _Hyp:
    score: float
    ids: list[int] = field(compare=False)
    state: RouteState = field(compare=False)
    cache: object = field(compare=False)
    lp: np.ndarray = field(compare=False)  # log-probs of the next token (an X)
    done: bool = field(default=False, compare=False)


def decode_free(rm: RouteModel, prompt: list[int], start, end, max_new: int | None = None,
                prompt_at=None) -> list[int]:
    """Greedy generation over the whole vocabulary until ``[EOS]`` or the context is full.

    The model writes the moves (and the ``R`` values); the decoder writes the derived tokens, as in
    training: the start's ``X Y DX DY`` after the header, and after every move the ``X Y`` it leads
    to and the ``DX DY`` offset to ``end`` (the query's destination). A move that leaves the grid
    ends the answer there (the harness then judges the unfinished route). With ``prompt_at``
    (context ``step``, :class:`_Reader`) the model is asked afresh from each waypoint; the answer
    ends when a move reaches ``end`` or the model writes something other than a move, within the
    waypoint budget of :func:`_waypoint_budget`.
    """
    tok = rm.tok
    st = _Stepper(rm.model)
    cache, lp = st.start(prompt)
    t = int(np.argmax(lp))
    out = [t] if t in (tok.hdr_rss_id, tok.hdr_xy_id) else [tok.hdr_rss_id]
    pos = (int(start[0]), int(start[1]))
    if prompt_at is not None:
        return _free_stepwise(rm, _Reader(rm, prompt, prompt_at), out[0], pos, end)
    budget = min(max_new or _answer_budget(rm), rm.n_positions - len(prompt))
    feed = out + tok.waypoint_ids(pos[0], pos[1], end)
    out = feed[:]
    while len(out) < budget:
        lp = st.feed(cache, feed)
        t = int(np.argmax(lp))
        feed = [t]
        if tok.kind(t) == "m":
            dx, dy = tok.move(t)
            nxt = (pos[0] + dx, pos[1] + dy)
            if not (0 <= nxt[0] < tok.nx and 0 <= nxt[1] < tok.ny):
                break
            pos = nxt
            feed = tok.waypoint_ids(pos[0], pos[1], end, prev=(pos[0] - dx, pos[1] - dy))
        out += feed
        if t == tok.eos_id or len(prompt) + len(out) >= rm.n_positions:
            break
    return out


def _free_stepwise(rm: RouteModel, reader: _Reader, hdr: int, pos, end) -> list[int]:
    """Free generation in context ``step``: at each waypoint, the model's argmax move, then (when it
    writes RSS) its argmax ``R`` read at the waypoint reached, then the next move from there."""
    tok = rm.tok
    end = (int(end[0]), int(end[1]))
    rss = hdr == tok.hdr_rss_id
    head = [hdr] + tok.waypoint_ids(pos[0], pos[1], end)
    if rss:  # the start's R
        r = int(np.argmax(reader.begin(head)[1]))
        head += [r] if tok.kind(r) == "r" else []
    out = head
    lp = reader.begin(head)[1]
    for _ in range(_waypoint_budget(rm, pos, end)):
        t = int(np.argmax(lp))
        if tok.kind(t) != "m":
            break
        dx, dy = tok.move(t)
        nxt = (pos[0] + dx, pos[1] + dy)
        if not (0 <= nxt[0] < tok.nx and 0 <= nxt[1] < tok.ny) or (dx, dy) == (0, 0):
            break
        ids = tok.waypoint_ids(nxt[0], nxt[1], end, prev=pos)
        if rss:
            r = int(np.argmax(reader.after(None, ids, nxt)))
            ids += [r] if tok.kind(r) == "r" else []
        out += ids
        pos = nxt
        if pos == end:
            break
        lp = reader.after(None, ids, pos)
    return out + [tok.eos_id]


# a route may be this many times longer (in waypoints) than the longest detour of the training routes:
# at 1.5, 1 of the first 40 test queries failed on it, where the same search with 4.5 reached the end
BUDGET_FACTOR = 4.5


def _waypoint_budget(rm: RouteModel, start, end, walk_cells: float | None = None) -> int:
    """Most waypoints a decoder writes: ``BUDGET_FACTOR`` x the training routes' largest detour
    ratio (segments over their straight-line lower bound) times this query's lower bound, plus 10.
    The bound is ``max_segment`` segments over the straight line, or over ``walk_cells`` (the
    walkable shortest distance, cells) when given: a query behind a building needs the room."""
    seg = float(rm.run.get("max_segment", rm.tok.max_step))
    lb = np.ceil(max(np.hypot(start[0] - end[0], start[1] - end[1]), walk_cells or 0.0) / seg)
    return int(np.ceil(rm.run.get("detour", 4.0) * BUDGET_FACTOR * lb)) + 10


def _answer_budget(rm: RouteModel) -> int:
    """Most answer tokens a decoder writes: 1.5 x the longest training record (tokens)."""
    return int(1.5 * rm.run.get("max_tokens", rm.n_positions)) if rm.tok is not None else rm.n_positions


@dataclass
class _Search:
    """What every constrained search of one query starts from: the reader, the rules, the start."""

    reader: _Reader
    cons: RouteConstraints
    root: _Hyp
    limit: int  # most prompt + answer tokens (context ``route``; unlimited in context step)
    per_wp: int  # tokens per waypoint
    with_rss: bool
    n_prompt: int  # tokens of the query

    def fits(self, h: _Hyp) -> bool:
        """Whether ``h`` can take one more waypoint and its ``[EOS]`` within the context."""
        return self.n_prompt + len(h.ids) + self.per_wp + 1 <= self.limit


def _search_root(rm: RouteModel, prompt: list[int], walkable: np.ndarray, rss_dbm: np.ndarray, start, end,
                 prompt_at=None, walk_cells: float | None = None) -> _Search:
    """The reader, the constraints and the start hypothesis of a constrained search (the module docstring)."""
    tok = rm.tok
    seg = float(rm.run.get("max_segment", tok.max_step))
    with_rss = bool(rm.run.get("answer_rss", True))
    per_wp = 6 if with_rss else 5
    st = _Reader(rm, prompt, prompt_at)
    budget_wp = _waypoint_budget(rm, start, end, walk_cells)
    limit = 10**9  # in context step the model reads one waypoint at a time
    if not st.stepwise:
        limit = min(rm.n_positions, len(prompt) + _answer_budget(rm))
        budget_wp = min(budget_wp, (limit - len(prompt) - 2) // per_wp)
    cons = RouteConstraints(walkable, end, seg, max_waypoints=budget_wp)
    s0 = cons.start(start)
    head = [tok.hdr_rss_id if with_rss else tok.hdr_xy_id,
            *tok.waypoint_ids(s0.pos[0], s0.pos[1], cons.end, rss_dbm[s0.pos[1], s0.pos[0]] if with_rss else None)]
    cache, lp = st.begin(head)
    return _Search(st, cons, _Hyp(0.0, head, s0, cache, lp), limit, per_wp, with_rss, len(prompt))


def _grow(rm: RouteModel, sr: _Search, cands: list, rss_dbm) -> tuple[list[_Hyp], list[_Hyp]]:
    """Write the chosen next waypoints ``cands`` (``(score, parent, x, y, state)``, :func:`_expand`)
    and read them (one batched call): ``(hypotheses that go on, hypotheses that reached the end)``."""
    tok = rm.tok
    grown, finished = [], []  # grown: (score, answer ids, state, cache, the new waypoint's ids)
    for k, (score, h, x, y, ns) in enumerate(cands):
        ids = _waypoint_ids(tok, x, y, h.state.pos, sr.cons.end, rss_dbm, sr.with_rss)
        if (x, y) == sr.cons.end:
            finished.append(_Hyp(score, h.ids + ids + [tok.eos_id], ns, None, None, True))
            continue
        cache = h.cache if all(c[1] is not h for c in cands[k + 1:]) else copy.deepcopy(h.cache)
        grown.append((score, h.ids + ids, ns, cache, ids))
    lps = sr.reader.after_many([(cache, ids, ns.pos) for _, _, ns, cache, ids in grown])
    return [_Hyp(score, ids, ns, cache, lp) for (score, ids, ns, cache, _), lp in zip(grown, lps)], finished


def decode_constrained(rm: RouteModel, prompt: list[int], walkable: np.ndarray, rss_dbm: np.ndarray,
                       start, end, beam: int = 4, deadline: float | None = None,
                       prompt_at=None, walk_cells: float | None = None) -> tuple[list[int], bool]:
    """Constrained beam search (see the module docstring). Returns ``(answer ids, reached the end)``.

    ``deadline`` (a ``time.perf_counter()`` value) stops the search: the best partial route is
    returned unfinished (the harness counts it as a failure, ``wrong_endpoints``). ``prompt_at``:
    the prompt from a given waypoint, for context ``step`` (:class:`_Reader`); ``walk_cells``: the
    walkable shortest distance of the query, for its length budget (:func:`_waypoint_budget`)."""
    sr = _search_root(rm, prompt, walkable, rss_dbm, start, end, prompt_at, walk_cells)
    if beam == 1:
        return _greedy_backtracking(rm, sr, rss_dbm, deadline=deadline)
    alive = [sr.root]
    finished: list[_Hyp] = []
    last = alive[0]
    while alive and (deadline is None or time.perf_counter() < deadline):
        last = max(alive, key=lambda h: h.score)
        # a hypothesis out of context cannot finish
        alive, done = _grow(rm, sr, _expand(rm, sr.cons, [h for h in alive if sr.fits(h)], beam),
                            rss_dbm)
        finished += done
        if finished:
            best = max(f.score for f in finished)
            alive = [h for h in alive if h.score > best]  # scores only fall: these can no longer win
        if len(finished) >= beam:
            break
    if finished:
        return max(finished, key=lambda f: f.score).ids, True
    return last.ids + [rm.tok.eos_id], False


def sample_constrained(rm: RouteModel, prompt: list[int], walkable: np.ndarray, rss_dbm: np.ndarray, start, end,
                       n: int, temperature: float = 1.0, seed: int = 0, deadline: float | None = None,
                       prompt_at=None, walk_cells: float | None = None) -> list[list[int]]:
    """``n`` routes drawn from the model under the same constraints (valid by construction).

    At every waypoint each draw takes the first valid move in the order of its move log-probabilities
    over ``temperature`` plus Gumbel noise: a sample of the model's tempered move distribution
    restricted to the valid moves (the Gumbel-max trick), so ``temperature`` 1 draws from the
    model itself. The draws advance together and their waypoints are read in one batched call.
    Returns the answer ids of the draws that reached the destination within their length budget
    and ``deadline``, in the order they finished."""
    if n < 1:
        return []
    _check_temperature(temperature)
    sr = _search_root(rm, prompt, walkable, rss_dbm, start, end, prompt_at, walk_cells)
    rng = np.random.default_rng(seed)
    m0, w0 = rm.tok.m0, rm.tok.w0
    s0, cache = sr.root.state, sr.root.cache
    # every draw owns its grids (advanced in place) and, reading its own route, its cache
    alive = [_Hyp(0.0, sr.root.ids, RouteState(s0.pos, s0.waypoints, s0.cells, s0.visited.copy(), s0.labels.copy()),
                  cache if sr.reader.stepwise else copy.deepcopy(cache), sr.root.lp) for _ in range(n)]
    routes: list[list[int]] = []
    while alive and (deadline is None or time.perf_counter() < deadline):
        cands = []
        for h in alive:
            if not sr.fits(h):
                continue
            lp = h.lp.copy()
            lp[m0:w0] = lp[m0:w0] / temperature + rng.gumbel(size=w0 - m0)
            got = _expand(rm, sr.cons, [_Hyp(h.score, h.ids, h.state, h.cache, lp)], 1, in_place=True)
            cands += [(score, h, x, y, ns) for score, _, x, y, ns in got]
        alive, done = _grow(rm, sr, cands, rss_dbm)
        routes += [f.ids for f in done]
    return routes


def _check_temperature(temperature: float) -> None:
    if not temperature > 0:
        raise InvalidQuery(f"the sampling temperature must be positive, got {temperature}")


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


# greediness of the successive A* passes (nats per cell of straight-line distance to the destination):
# a very greedy pass, so that a route exists within seconds, a greedy one, then the exact one (measured
# on the first 20 test queries, full model, default twin: 0.05 alone 92.9 % coverage at 4.2 s per
# query, with the exact pass after it 94.5 % at 8.8 s; 0.2 found p00055's route in 2.3 s, 0.63 of the
# oracle's coverage against 0.95 exact: it follows the straight line into a courtyard)
ASTAR_PASSES = (0.2, 0.05, 0.0)


def decode_most_likely(rm: RouteModel, prompt: list[int], walkable: np.ndarray, rss_dbm: np.ndarray, start, end,
                       deadline: float | None = None, prompt_at=None, walk_cells: float | None = None,
                       passes: tuple[float, ...] = ASTAR_PASSES, batch: int = 32) -> tuple[list[int], bool]:
    """The route the model finds most likely, by A* search over waypoints (``search="astar"``).

    Needs a model read in context ``step`` with Markov attention: its move distribution at a
    waypoint then depends on that waypoint alone, so the log-probability of a route is a sum of
    costs ``-log p(move | waypoint)`` on the edges of a graph whose nodes are the map's cells and
    whose edges are the legal moves (the segment rules of :meth:`RouteConstraints.segment`), and the
    most likely route is a shortest path in it. A cell is read by the model when the search first
    settles it (with the next ``batch`` open cells, in one batched call) and never again. Each of
    ``passes`` is one search whose heuristic is that many nats per cell of straight-line distance
    to the destination: a positive one is greedier (fewer cells read, no longer exact), ``0`` is
    exact (Dijkstra). The passes share the cells read; the answer is the last one that reached the
    destination before the ``deadline``, so by default the exact most likely route whenever it is
    found in time, else the greedy pass's. Unlike the beam, a search cannot wander: a partial route
    dearer than one still open is never extended.

    A waypoint is never visited twice, but a segment may cross an earlier one; such loops are cut
    (:func:`remove_loops`) and the cells written as waypoints again (:func:`simplify_route`, within
    ``max_segment``), so the answer is valid by construction as in the beam. Returns ``(answer ids,
    reached the end)``; when no pass reached it, the route to the settled cell nearest the destination."""
    from ..routing.geometry import rasterize_polyline

    if not (rm.markov and prompt_at is not None):
        raise InvalidQuery("the A* search needs a model trained with Markov attention, read in context "
                           "step (preset 'markov'); use the beam search")
    sr = _search_root(rm, prompt, walkable, rss_dbm, start, end, prompt_at, walk_cells)
    tok, cons = rm.tok, sr.cons
    moves = np.asarray(tok.moves, dtype=np.int64)
    move_key = tuple(map(tuple, moves.tolist()))
    ex, ey = cons.end
    lp: dict = {tuple(start): sr.root.lp[tok.m0:tok.w0]}  # move log-probabilities of each cell read

    def read(cells):
        lp.update(zip(cells, read_cells(rm, sr, cells, rss_dbm)))

    def search(kappa: float):
        """One A* pass: ``(parent grid, tip, reached the end)``."""
        h = lambda x, y: kappa * math.hypot(x - ex, y - ey)
        g = np.full(cons.walk.shape, np.inf)
        parent = np.full(cons.walk.shape + (2,), -1, dtype=np.int64)
        closed = np.zeros(cons.walk.shape, bool)
        sx, sy = start
        g[sy, sx] = 0.0
        heap = [(h(sx, sy), sx, sy)]
        nearest = (np.inf, tuple(start))
        while heap and (deadline is None or time.perf_counter() < deadline):
            _, x, y = heapq.heappop(heap)
            if closed[y, x]:
                continue
            closed[y, x] = True
            if (x, y) == cons.end:
                return parent, cons.end, True
            d = math.hypot(x - ex, y - ey)
            if d < nearest[0]:
                nearest = (d, (x, y))
            if (x, y) not in lp:  # read it with the next open cells, in one call
                more, back = [(x, y)], []
                while heap and len(more) < batch:
                    back.append(heapq.heappop(heap))
                    c = (back[-1][1], back[-1][2])
                    if not closed[c[1], c[0]] and c not in lp and c != cons.end and c not in more:
                        more.append(c)
                read(more)
                for e in back:
                    heapq.heappush(heap, e)
            idx = cons.map_moves((x, y), move_key)
            qx, qy = x + moves[idx, 0], y + moves[idx, 1]
            cost = g[y, x] - lp[(x, y)][idx].astype(np.float64)
            better = ~closed[qy, qx] & (cost < g[qy, qx])
            for qx_, qy_, c in zip(qx[better].tolist(), qy[better].tolist(), cost[better].tolist()):
                g[qy_, qx_] = c
                parent[qy_, qx_] = (x, y)
                heapq.heappush(heap, (c + h(qx_, qy_), qx_, qy_))
        return parent, nearest[1], False

    best = None
    for kappa in passes:
        got = search(kappa)
        if got[2] or best is None:
            best = got
        if not got[2]:
            break  # out of time
    parent, tip, reached = best
    wps = [tip]
    while wps[-1] != tuple(start):
        px, py = parent[wps[-1][1], wps[-1][0]]
        wps.append((int(px), int(py)))
    wps = np.array(wps[::-1], dtype=np.int64)
    cells = rasterize_polyline(wps)
    if len(np.unique(cells, axis=0)) < len(cells):  # a segment crossed an earlier one
        wps = simplify_route(remove_loops(cells), 1.0, cons.max_segment)
    ids = list(sr.root.ids)
    for prev, (x, y) in zip(map(tuple, wps[:-1].tolist()), wps[1:].tolist()):
        ids += _waypoint_ids(tok, x, y, prev, cons.end, rss_dbm, sr.with_rss)
    return ids + [tok.eos_id], reached


def read_cells(rm: RouteModel, sr: _Search, cells: list, rss_dbm: np.ndarray) -> list[np.ndarray]:
    """The move log-probabilities (one row over ``tok.moves`` per cell) of a Markov model read at
    each of ``cells`` alone, in one batched call: the edge costs ``-log p(move | waypoint)`` of
    :func:`decode_most_likely`. The reader skips the move into a waypoint, so any first id will do."""
    tok = rm.tok
    items = [(None, [tok.eos_id, *_waypoint_ids(tok, x, y, None, sr.cons.end, rss_dbm, sr.with_rss)], (x, y))
             for x, y in cells]
    return [row[tok.m0:tok.w0] for row in sr.reader.after_many(items)]


def _waypoint_ids(tok: RouteTokenizer, x: int, y: int, prev, end, rss_dbm, with_rss: bool) -> list[int]:
    """Tokens of one waypoint as the decoder writes it: ``M X Y DX DY (R)`` (R = the twin's RSS)."""
    return tok.waypoint_ids(x, y, end, rss_dbm[y, x] if with_rss else None, prev=prev)


def _greedy_backtracking(rm: RouteModel, sr: _Search, rss_dbm, branch: int = 4,
                         max_expansions: int | None = None, deadline: float | None = None):
    """Greedy constrained decoding that backs up at dead ends (``beam == 1``).

    At each waypoint the model's best valid move is taken; the next ``branch - 1`` legal ones are
    kept on a stack, and once those are spent, every other legal move, best first. When a partial
    route has no valid continuation (its length budget is spent, or every legal segment leads away
    from the end) the search returns to the most recent waypoint with an untried alternative. The
    choice is always the model's (highest log-probability first); the stack only undoes choices
    the constraints proved hopeless. The reachability check of a move (the expensive part) is made
    only when the move is taken. Returns ``(answer ids, reached the end)``; the search gives up
    after ``max_expansions`` expansions (default: 2 x the waypoint budget).
    """
    tok, cons = rm.tok, sr.cons
    max_expansions = max_expansions or 2 * cons.max_waypoints
    frames: list[list] = [[sr.root, None, False]]  # [hypothesis, untried legal moves, all moves listed]
    best = sr.root
    n_exp = 0
    while frames and n_exp < max_expansions and (deadline is None or time.perf_counter() < deadline):
        fr = frames[-1]
        h = fr[0]
        cons.materialise(h.state)
        if fr[1] is None:
            fr[1] = _legal_moves(rm, cons, h, branch) if sr.fits(h) else []
            n_exp += 1
            if len(h.state.waypoints) > len(best.state.waypoints):
                best = h
        if not fr[1] and not fr[2] and sr.fits(h):
            fr[1], fr[2] = _legal_moves(rm, cons, h, None)[branch:], True  # the model's other moves
        if not fr[1]:
            frames.pop()  # dead end: back up to the last waypoint with an alternative
            continue
        score, x, y, cells = fr[1].pop(0)
        ns = cons.advance(h.state, (x, y), cells)
        if ns is None:
            continue  # the end is cut off behind this move: try the next one
        ids = _waypoint_ids(tok, x, y, h.state.pos, cons.end, rss_dbm, sr.with_rss)
        if (x, y) == cons.end:
            return h.ids + ids + [tok.eos_id], True
        cache = copy.deepcopy(h.cache) if fr[1] else h.cache  # siblings left: keep the parent's cache
        lp = sr.reader.after(cache, ids, (x, y))
        h.state = h.state.light()  # parents on the stack keep no grids (rebuilt if we back up to them)
        frames.append([_Hyp(score, h.ids + ids, ns, cache, lp), None, False])
    return best.ids + [tok.eos_id], False


def _legal_moves(rm: RouteModel, cons: RouteConstraints, h: _Hyp, k: int | None) -> list:
    """The ``k`` most likely legal moves of ``h`` (``None``: all) as ``(score, x, y, cells)``, best first.

    Legal: :meth:`RouteConstraints.segment` (the reachability after the move is checked when it is
    taken, :meth:`RouteConstraints.advance`)."""
    tok = rm.tok
    lpm = h.lp[tok.m0:tok.w0]
    x0, y0 = h.state.pos
    out: list = []
    for mi in np.argsort(-lpm, kind="stable"):
        dx, dy = tok.moves[mi]
        if dx == 0 and dy == 0:
            continue
        w = (x0 + int(dx), y0 + int(dy))
        cells = cons.segment(h.state, w)
        if cells is not None:
            out.append((h.score + float(lpm[mi]), w[0], w[1], cells))
            if k is not None and len(out) >= k:
                break
    return out


def _expand(rm: RouteModel, cons: RouteConstraints, alive: list[_Hyp], k: int, in_place: bool = False):
    """The ``k`` best valid next waypoints over the hypotheses ``alive`` (beam search), as ``(score,
    parent, x, y, state)``: the legal moves of all of them (each one's ``4 k`` most likely), in the
    order of the summed log-probability, with the reachability check (:meth:`RouteConstraints.advance`,
    the expensive part) made in that order until ``k`` pass. Each hypothesis can place at most ``k``
    in the top ``k``, so this is the top ``k`` of each one's best valid moves, checked lazily.
    ``in_place`` (one hypothesis, ``k`` 1): the chosen state takes over the hypothesis's grids."""
    out: list = []
    for first, n in ((0, 4 * k), (4 * k, None)):  # when none of those passes, every other legal move (one will)
        legal = [(score, h, x, y, cells) for h in alive
                 for score, x, y, cells in _legal_moves(rm, cons, h, n)[first:]]
        legal.sort(key=lambda c: -c[0])
        for score, h, x, y, cells in legal:
            ns = cons.advance(h.state, (x, y), cells, in_place)
            if ns is not None:
                out.append((score, h, x, y, ns))
                if len(out) >= k:
                    return out
        if out:
            break
    return out


def join_waypoints(grid, start, end, proposals, objective: str) -> np.ndarray:
    """Join ``start``, the usable model proposals and ``end`` with the exact planner; cut loops.

    A proposal is skipped when it is outside the map, not walkable, equal to the previous point, or
    unreachable from it. Returns the route's cells (``N x 2``).
    """
    c = float(grid.cell_size)
    walk = grid.walkable
    pts = [tuple(map(int, start))]
    for q in proposals:
        q = (int(q[0]), int(q[1]))
        if 0 <= q[0] < walk.shape[1] and 0 <= q[1] < walk.shape[0] and walk[q[1], q[0]] and q != pts[-1] \
                and q != tuple(end):
            pts.append(q)
    pts.append(tuple(map(int, end)))
    cells = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        a = cells[-1]
        j = i + 1
        while True:
            b = pts[j]
            try:
                r = grid.route(((a[0] + .5) * c, (a[1] + .5) * c), ((b[0] + .5) * c, (b[1] + .5) * c),
                               objective=objective)
                break
            except NoRoute:
                if j == len(pts) - 1:
                    raise
                j += 1  # unreachable proposal: skip it
        cells += [tuple(map(int, v)) for v in np.asarray(r.cells)[1:]]
        i = j
    return remove_loops(cells)


def remove_loops(cells) -> np.ndarray:
    """Cut every cycle out of a cell path: on reaching a cell seen before, return to its first visit."""
    out: list[tuple[int, int]] = []
    where: dict[tuple[int, int], int] = {}
    for c in map(tuple, np.asarray(cells).tolist()):
        if c in where:
            k = where[c]
            for d in out[k + 1:]:
                del where[d]
            del out[k + 1:]
            continue
        where[c] = len(out)
        out.append(c)
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


# ---------------------------------------------------------------------- public entry points
def _hf_generate(rm: RouteModel, messages: list[dict], system: bool) -> str:
    """Greedy text generation of a LoRA-tuned pretrained model."""
    import torch

    from .pretrained import chat_prompt_text

    enc = rm.hf_tok(chat_prompt_text(rm.hf_tok, messages, system=system), return_tensors="pt",
                    add_special_tokens=False)
    with torch.no_grad():
        out = rm.model.generate(**enc, max_new_tokens=int(rm.run.get("max_tokens", 512)), do_sample=False,
                                pad_token_id=rm.hf_tok.pad_token_id)
    return rm.hf_tok.decode(out[0, enc["input_ids"].shape[1]:], skip_special_tokens=True)


def predict_record(rm: RouteModel, record: dict, decoding: str = "constrained", twin=None, *, system: bool = True,
                   beam: int = 4, time_limit_s: float | None = None, context: str = "step", samples: int = 0,
                   temperature: float = 1.0, seed: int = 0, search: str = "beam") -> str:
    """The model's route text for one record's query (the ``text`` of a prediction line).

    ``time_limit_s`` caps constrained decoding per query (an unfinished route is returned);
    ``context``: what the model reads before each move (module docstring); ``search``: ``beam``
    (:func:`decode_constrained`, width ``beam``) or ``astar``, the model's most likely route
    (:func:`decode_most_likely`). With ``samples``,
    constrained decoding also draws that many routes from the model (:func:`sample_constrained`,
    at ``temperature``, seeded by ``seed``, within the same time cap) and returns the one of the
    search's route and the draws that costs least under the query's objective
    (:func:`cheapest_route`): the model writes every candidate, the objective only chooses."""
    if decoding not in DECODINGS:
        raise InvalidQuery(f"unknown decoding '{decoding}'; choose one of {', '.join(DECODINGS)}")
    if context not in CONTEXTS:
        raise InvalidQuery(f"unknown context '{context}'; choose one of {', '.join(CONTEXTS)}")
    if search not in SEARCHES:
        raise InvalidQuery(f"unknown search '{search}'; choose one of {', '.join(SEARCHES)}")
    if samples < 0 or (samples and decoding != "constrained"):
        raise InvalidQuery(f"samples={samples}: draws are a count (0 or more) and apply to constrained decoding only")
    if samples:
        _check_temperature(temperature)  # before the beam runs
    meta = record.get("meta", {})
    start, end = meta.get("start"), meta.get("end")
    msgs = record["messages"]
    if rm.tok is None:  # pretrained + LoRA: text in, text out
        if decoding == "constrained":
            raise InvalidQuery("constrained decoding needs the task tokenizer (a model trained without "
                               "--base-model); use --decoding free or waypoints")
        text = _hf_generate(rm, msgs, system)
    else:
        if rm.observes:
            _need_twin(twin, rm)
            rm.see(twin)
        prompt = rm.tok.encode_prompt(msgs, system=system)
        start, end = start or rm.tok.origin(msgs), end or rm.tok.destination(msgs)  # a record without meta
        prompt_at = _prompt_from(rm, msgs, end, system) if context == "step" else None
        if decoding == "constrained":
            _need_twin(twin, rm)
            deadline = None if time_limit_s is None else time.perf_counter() + time_limit_s
            args = (rm, prompt, twin.walkable, twin.rss_dbm, start, end)
            walk = _walk_distance(twin, start, end)
            if search == "astar":
                ids, _ = decode_most_likely(*args, deadline=deadline, prompt_at=prompt_at, walk_cells=walk)
            else:
                ids, _ = decode_constrained(*args, beam=beam, deadline=deadline, prompt_at=prompt_at, walk_cells=walk)
            texts = [rm.tok.decode_route(ids)]
            if samples:
                texts += [rm.tok.decode_route(d) for d in sample_constrained(
                    *args, samples, temperature, seed, deadline=deadline, prompt_at=prompt_at, walk_cells=walk)]
            return cheapest_route(twin.grid(), texts, start, end, record) if len(texts) > 1 else texts[0]
        text = rm.tok.decode_route(decode_free(rm, prompt, start, end, prompt_at=prompt_at))
    if decoding == "free":
        return text
    _need_twin(twin, rm)
    cells = join_waypoints(twin.grid(), start, end, parse_route_text(text), meta.get("objective", "inverse-signal"))
    return format_route_text(cells, twin.rss_dbm[cells[:, 1], cells[:, 0]]) if rm.run.get("answer_rss", True) \
        else format_route_text(cells)


def cheapest_route(grid, texts: list[str], start, end, record: dict) -> str:
    """The route text of ``texts`` with the least ``J`` under the record's objective
    (:func:`ctmap.semantic.evaluate.record_cost`, the cost the harness scores), among those the
    harness's checks pass (with its segment limit, the record's waypoint spacing); the first text
    on ties, and when none passes."""
    seg = record.get("meta", {}).get("waypoint_spacing_m")
    best, best_j = texts[0], float("inf")
    for text in texts:
        cells, _ = check_route_text(grid, text, start, end, max_segment_m=seg)
        if cells is not None and (j := record_cost(grid, cells, record)) < best_j:
            best, best_j = text, j
    return best


def _walk_distance(twin, start, end) -> float | None:
    """The walkable shortest distance from ``start`` to ``end`` in cells (None when there is none):
    the length budget's scale only, never a choice of the decoder."""
    grid = twin.grid()
    try:
        return grid.route_cells(tuple(start), tuple(end), "shortest").cost / grid.cell_size  # cost: metres
    except CTMapError:
        return None  # the decoder's own checks then say what is wrong


def _prompt_from(rm: RouteModel, messages: list[dict], end, system: bool):
    """``pos -> prompt ids`` of the record's query asked from ``pos`` instead of its start (same
    system message, the dataset's user template): what the model reads at each waypoint in context step."""
    sys_msgs = [m for m in messages if m.get("role") == "system"]
    return lambda pos: rm.tok.encode_prompt(sys_msgs + [{"role": "user", "content": user_query(pos, end)}],
                                            system=system)


def _need_twin(twin, rm: RouteModel) -> None:
    if twin is None:
        raise InvalidQuery("constrained and waypoint decoding, and models that observe the twin, need the twin "
                           "(pass --twin DIR)")
    if rm.tok is not None and (twin.nx, twin.ny) != (rm.tok.nx, rm.tok.ny):
        raise InvalidQuery(f"the twin is {twin.nx} x {twin.ny} cells but the model was trained on "
                           f"{rm.tok.nx} x {rm.tok.ny}: use the twin the model was trained on")


def predict(records: list[dict], model_dir, decoding: str = "constrained", twin=None, *, system: bool = True,
            beam: int = 4, progress=None, model: RouteModel | None = None,
            time_limit_s: float | None = None, context: str = "step", samples: int = 0,
            temperature: float = 1.0, seed: int = 0, search: str = "beam") -> list[dict]:
    """Predictions ``[{"id", "text"}]`` for dataset records (feed them to the evaluation harness).

    ``twin`` (Twin or directory; default: the one recorded at training) is needed by the
    constrained and waypoint modes; ``system=False`` drops the system prompt at inference; ``beam``
    is the constrained beam width; ``model`` overrides ``model_dir`` (e.g. an untuned copy);
    ``context`` is what the model reads before each move (``step`` or ``route``, module docstring);
    ``samples``, ``temperature``, ``seed``: draws of constrained decoding; ``search``: ``beam`` or
    ``astar`` (:func:`predict_record`).
    """
    rm = model or load_model(model_dir)
    if isinstance(twin, (str, Path)) or (twin is None and (decoding != "free" or rm.observes)
                                         and rm.run.get("twin_dir")):
        from ..twin.model import Twin

        twin = Twin.load(twin or rm.run["twin_dir"])
    out = []
    t0 = last = time.time()
    for n, rec in enumerate(records, 1):
        out.append({"id": rec.get("id"), "text": predict_record(rm, rec, decoding, twin, system=system, beam=beam,
                                                                time_limit_s=time_limit_s, context=context,
                                                                samples=samples, temperature=temperature,
                                                                seed=seed, search=search)})
        if progress and (time.time() - last > 10 or n == len(records)):
            progress(f"{decoding}: {n}/{len(records)} queries, {time.time() - t0:.0f}s")
            last = time.time()
    return out


def generate_route(model_dir, twin, start_cell, end_cell, decoding: str = "constrained", *, beam: int = 4,
                   search: str | None = None, time_limit_s: float | None = 30.0) -> list:
    """The model's route from ``start_cell`` to ``end_cell`` (cells ``(ix, iy)``), as a list of cells.

    The product path of ``ctmap ask --provider routelm``: the query is written as the dataset's
    system and user messages, decoded, parsed and rasterised. The caller validates it (a free
    decode may be invalid, an unfinished one ends short) and falls back to the planner when needed.
    ``search``: ``None`` takes the model's most likely route (``astar``) from a model trained with
    Markov attention, else the beam of width ``beam``; ``time_limit_s`` caps constrained decoding.
    """
    rec = {"id": "ask", "messages": [{"role": "system", "content": SYSTEM_PROMPT},
                                     {"role": "user", "content": user_query(start_cell, end_cell)}],
           "meta": {"start": [int(start_cell[0]), int(start_cell[1])], "end": [int(end_cell[0]), int(end_cell[1])],
                    "objective": "inverse-signal"}}
    rm = load_model(model_dir)
    if search is None:
        search = "astar" if rm.markov else "beam"
    text = predict_record(rm, rec, decoding, twin, beam=beam, search=search, time_limit_s=time_limit_s)
    return [tuple(map(int, c)) for c in route_text_cells(text)]

