"""What every search over waypoints shares: hypotheses, their length budgets, their legal moves.

A constrained search (beam, greedy with back-up, sampling, A*) starts from :func:`_search_root`
(the reader, the constraints and the start hypothesis of one query, :class:`_Search`), grows
hypotheses (:class:`_Hyp`) by the model's legal moves (:func:`_legal_moves`, :func:`_expand`) and
writes each waypoint's tokens (:func:`_waypoint_ids`, :func:`_grow`). The length budgets
(:func:`_waypoint_budget`, :func:`_answer_budget`) bound every decoder, free decoding included.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from ...errors import CTMapError
from ..tokenizer import RouteTokenizer
from .constraints import RouteConstraints, RouteState
from .loading import RouteModel
from .options import DecodeOptions, Query, _need_twin
from .reader import _Reader


@dataclass(order=True)
class _Hyp:
    score: float
    ids: list[int] = field(compare=False)
    state: RouteState = field(compare=False)
    cache: object = field(compare=False)
    lp: np.ndarray = field(compare=False)  # log-probs of the next token (an X)
    done: bool = field(default=False, compare=False)


# a route may be this many times longer (in waypoints) than the longest detour of the training routes:
# at 1.5, 1 of the first 40 test queries failed on it, where the same search with 4.5 reached the end
BUDGET_FACTOR = 4.5


def _waypoint_budget(rm: RouteModel, start, end, walk_cells: float | None = None) -> int:
    """Most waypoints a decoder writes: ``BUDGET_FACTOR`` x the training routes' largest detour
    ratio (segments over their straight-line lower bound) times this query's lower bound, plus 10.
    The bound is ``max_segment`` segments over the straight line, or over ``walk_cells`` (the
    walkable shortest distance, cells) when given: a query behind a building needs the room."""
    seg = rm.max_segment
    lb = np.ceil(max(np.hypot(start[0] - end[0], start[1] - end[1]), walk_cells or 0.0) / seg)
    return int(np.ceil(rm.run.detour * BUDGET_FACTOR * lb)) + 10


def _answer_budget(rm: RouteModel) -> int:
    """Most answer tokens a decoder writes: 1.5 x the longest training record (tokens)."""
    if rm.tok is None:
        return rm.n_positions
    return int(1.5 * (rm.n_positions if rm.run.max_tokens is None else rm.run.max_tokens))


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
    """The reader, the constraints and the start hypothesis of a constrained search (the package docstring)."""
    tok = rm.tok
    seg = rm.max_segment
    with_rss = rm.run.answer_rss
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
    lps = sr.reader.after_many([(cache, ids, ns.pos, ns.waypoints[:-1]) for _, _, ns, cache, ids in grown])
    return [_Hyp(score, ids, ns, cache, lp) for (score, ids, ns, cache, _), lp in zip(grown, lps)], finished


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


def _waypoint_ids(tok: RouteTokenizer, x: int, y: int, prev, end, rss_dbm, with_rss: bool) -> list[int]:
    """Tokens of one waypoint as the decoder writes it: ``M X Y DX DY (R)`` (R = the twin's RSS)."""
    return tok.waypoint_ids(x, y, end, rss_dbm[y, x] if with_rss else None, prev=prev)


def _walk_distance(twin, start, end) -> float | None:
    """The walkable shortest distance from ``start`` to ``end`` in cells (None when there is none):
    the length budget's scale only, never a choice of the decoder."""
    grid = twin.grid()
    try:
        return grid.route_cells(tuple(start), tuple(end), "shortest").cost / grid.cell_size  # cost: metres
    except CTMapError:
        return None  # the decoder's own checks then say what is wrong


def _constrained_start(rm: RouteModel, q: Query, opts: DecodeOptions) -> tuple[tuple, float | None, float | None]:
    """What a constrained strategy starts with: the searches' first arguments ``(rm, prompt,
    walkable, rss_dbm, start, end)``, the deadline of ``opts.time_limit_s`` (a ``time.perf_counter()``
    value, None without a cap; the walkable distance is computed within it) and that distance."""
    _need_twin(q.twin, rm)
    deadline = None if opts.time_limit_s is None else time.perf_counter() + opts.time_limit_s
    args = (rm, q.prompt, q.twin.walkable, q.twin.rss_dbm, q.start, q.end)
    return args, deadline, _walk_distance(q.twin, q.start, q.end)
