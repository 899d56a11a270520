"""A* lower bounds (octile and ALT landmarks), landmark quantisation, and the landmark-scale scans.

See :func:`_heuristic` for the landmark tables' layout and why the quantised bounds stay consistent;
the tables are built and inherited by :mod:`ctmap.routing.prepare`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: A* weighs its lower bound by ``TIE`` so that among equal ``f = g + h`` the deepest cell pops first
#: (far fewer expansions on open grids). The result can exceed the optimum by at most
#: ``(TIE - 1) * h`` (a relative 1e-11), below the float rounding of the path sums themselves; for
#: ``shortest`` it is exact, since two different grid path lengths ``c (a + b sqrt 2)`` differ by far more.
TIE = 1.0 + 1e-11
#: Stored landmark potential meaning "unreached" (another component).
LM_INF = np.uint32(0xFFFFFFFF)
LM_MAX = 0xFFFFFFFE


# --------------------------------------------------------------------------- heuristics
@njit(cache=True, inline="always")
def _octile(vx, vy, tx, ty, cs, cd):
    """Lower bound on the cost from cell ``(vx, vy)`` to cell ``(tx, ty)`` (padded coordinates).

    ``cs`` / ``cd`` are lower bounds on the cost of one straight / diagonal move. A path covering
    ``a = max(|dx|, |dy|)`` and ``b = min(|dx|, |dy|)`` needs ``n_s + n_d >= a`` and
    ``n_s + 2 n_d >= a + b`` moves; the least cost over those constraints is the minimum over the
    vertices of that region.
    """
    dx = abs(vx - tx)
    dy = abs(vy - ty)
    a = max(dx, dy)
    b = min(dx, dy)
    h = cd * b + cs * (a - b)
    h2 = cd * a
    if h2 < h:
        h = h2
    h3 = cs * (a + b)
    if h3 < h:
        h = h3
    return h


@njit(cache=True, inline="always")
def _heuristic(v, vx, vy, tx, ty, cs, cd, nlm, lm, delta, qt, sym, Ah, At, lm_to, delta_to, qt_to, scale):
    """Admissible, consistent lower bound on the cost ``v -> t``: octile bound and ALT landmarks.

    ``lm[v, k]`` is the quantised potential of landmark ``k`` (see :func:`quantise_landmark`): the
    distance ``d(L_k -> v)`` times ``(1 - eps_k)``, rounded *down* to a multiple of ``delta[k]``, as
    uint32 (cell-major, so the ``k`` values of one cell share a cache line; ``LM_INF`` = unreached).
    ``qt[k]`` is the target's value. Forward term: ``d(L, t) - d(L, v) <= d(v, t)``. Backward term,
    the distance *to* the landmark: ``sym == 1`` for symmetric costs (d(v -> L) = d(L -> v)),
    ``sym == 2`` for entering costs, where d(v -> L) = d(L -> v) + A[L] - A[v] (``A[L]`` cancels;
    ``Ah`` is the entering-cost field the tables were computed under, which after a live update is
    not the field searched, see ``Grid.inherit_bounds``; ``At = Ah[t]``),
    ``sym == 0``: from ``lm_to`` (distances to the landmark, from a reverse search); ``sym == 3``:
    forward term only.
    Rounding down after scaling by ``1 - eps`` with ``delta <= eps * (least move cost)`` keeps every
    term consistent: a move changes the stored potential by at most its own cost. Landmark terms are
    multiplied by ``scale`` <= 1 (a bound for a cheaper cost, e.g. ``balanced`` at a smaller lambda, or
    costs changed by a live update); the whole term is scaled, so the backward term is
    ``scale * ((q_v - q_t) delta - Ah[v] + At)``.
    """
    h = _octile(vx, vy, tx, ty, cs, cd)
    for k in range(nlm):
        qv = lm[v, k]
        if qv != LM_INF and qt[k] != LM_INF:
            diff = (np.float64(qt[k]) - np.float64(qv)) * delta[k] * scale
            if diff > h:
                h = diff
            if sym == 3:
                continue
            if sym == 0:
                rv = lm_to[v, k]
                if rv != LM_INF and qt_to[k] != LM_INF:
                    h2 = (np.float64(rv) - np.float64(qt_to[k])) * delta_to[k] * scale
                else:
                    h2 = 0.0
            else:
                h2 = -diff
                if sym == 2:
                    h2 = h2 + (At - Ah[v]) * scale
            if h2 > h:
                h = h2
    return h


@njit(cache=True, nogil=True)
def quantise_landmark(dist, stamp, closed, eps, delta, col, score, ok, first):
    """Store one landmark's distances ``dist`` (valid where ``stamp == closed``) into ``col`` as
    ``floor(dist * (1 - eps) / delta)`` (uint32, ``LM_INF`` where unreached), and fold them into the
    farthest-first ``score`` (float32 min over landmarks; ``-inf`` where ``ok == 0``)."""
    f = (1.0 - eps) / delta
    for i in range(dist.shape[0]):
        if stamp[i] == closed:
            d = dist[i]
            col[i] = np.uint32(math.floor(d * f))
        else:
            d = np.inf
            col[i] = LM_INF
        if ok[i] == 0:
            score[i] = -np.inf
        elif first or d < score[i]:
            score[i] = d


@njit(cache=True, nogil=True)
def max_closed(dist, stamp, closed):
    """Largest ``dist`` over cells with ``stamp == closed`` (0 when none)."""
    m = 0.0
    for i in range(dist.shape[0]):
        if stamp[i] == closed and dist[i] > m:
            m = dist[i]
    return m


# --------------------------------------------------------------------------- landmark scales
@njit(cache=True, nogil=True)
def min_ratio(a, b, walk):
    """``min(a[i] / b[i])`` over cells with ``walk[i] != 0``, and 1 when that is larger (or none is
    walkable): ``np.min(a[w] / b[w], initial=1.0)`` in one pass, without the gathered temporaries."""
    m = 1.0
    for i in range(walk.shape[0]):
        if walk[i] != 0:
            r = a[i] / b[i]
            if r < m:
                m = r
    return m


@njit(cache=True, nogil=True)
def masked_min(a, walk, initial):
    """``min(initial, min(a[i]))`` over cells with ``walk[i] != 0`` (``a[w].min(initial=...)``)."""
    m = initial
    for i in range(walk.shape[0]):
        if walk[i] != 0 and a[i] < m:
            m = a[i]
    return m


@njit(cache=True, nogil=True)
def any_greater(a, b):
    """``np.any(a > b)`` for two equal-length flat arrays, stopping at the first hit."""
    for i in range(a.shape[0]):
        if a[i] > b[i]:
            return True
    return False
