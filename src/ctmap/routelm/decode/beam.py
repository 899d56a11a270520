"""Constrained decoding by beam search, greedy search with back-up, and sampling (``search="beam"``).

:func:`decode_constrained` (a beam of width ``beam``; ``beam == 1`` is :func:`_greedy_backtracking`)
and :func:`sample_constrained` (``samples`` draws from the model restricted to the valid moves);
:func:`beam_texts` is the strategy, :func:`draw_texts` the draws every constrained strategy adds,
:func:`draws_only_texts` the draws alone (``search="draws"``).
"""

from __future__ import annotations

import copy
import time

import numpy as np

from ...semantic.routetext import format_route_text
from .constraints import RouteState
from .loading import RouteModel
from .options import DecodeOptions, Query, _check_temperature
from .search import _constrained_start, _expand, _grow, _Hyp, _legal_moves, _Search, _search_root, _waypoint_ids


def decode_constrained(rm: RouteModel, prompt: list[int], walkable: np.ndarray, rss_dbm: np.ndarray,
                       start, end, beam: int = 4, deadline: float | None = None,
                       prompt_at=None, walk_cells: float | None = None) -> tuple[list[int], bool]:
    """Constrained beam search (the package docstring, :mod:`ctmap.routelm.decode`). Returns
    ``(answer ids, reached the end)``.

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
        lp = sr.reader.after(cache, ids, (x, y), ns.waypoints[:-1])
        h.state = h.state.light()  # parents on the stack keep no grids (rebuilt if we back up to them)
        frames.append([_Hyp(score, h.ids + ids, ns, cache, lp), None, False])
    return best.ids + [tok.eos_id], False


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


def draw_texts(rm: RouteModel, q: Query, opts: DecodeOptions, args: tuple, deadline: float | None,
               walk: float | None) -> list[str]:
    """The ``opts.samples`` draws of a constrained strategy (:func:`sample_constrained`, within the
    same ``deadline``) as route texts; none without samples."""
    if not opts.samples:
        return []
    return [rm.tok.decode_route(d) for d in sample_constrained(
        *args, opts.samples, opts.temperature, opts.seed, deadline=deadline, prompt_at=q.prompt_at, walk_cells=walk)]


def beam_texts(rm: RouteModel, q: Query, opts: DecodeOptions) -> list[str]:
    """The strategy of ``search="beam"``: the beam's route (width ``opts.beam``), then the draws."""
    args, deadline, walk = _constrained_start(rm, q, opts)
    ids, _ = decode_constrained(*args, beam=opts.beam, deadline=deadline, prompt_at=q.prompt_at, walk_cells=walk)
    return [rm.tok.decode_route(ids)] + draw_texts(rm, q, opts, args, deadline, walk)


def draws_only_texts(rm: RouteModel, q: Query, opts: DecodeOptions) -> list[str]:
    """The strategy of ``search="draws"``: the ``opts.samples`` draws alone, no search's route (the
    cheapest of them under the query's objective answers, as in a search + draws row, which holds the
    same draws when neither runs into the cap). When no draw finishes, the start alone (unfinished)."""
    args, deadline, walk = _constrained_start(rm, q, opts)
    texts = draw_texts(rm, q, opts, args, deadline, walk)
    return texts or [format_route_text(np.array([q.start], dtype=np.int64))]
