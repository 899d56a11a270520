"""Fixed-array binary heaps of the search kernels, their status codes, and target marking.

Heaps are lazy binary min-heaps held in caller-owned arrays (keys ``hk`` / ``hk1, hk2``, items
``hi``); when one would overflow, a kernel returns :data:`HEAP_FULL` and the caller grows the arrays
and runs the query again (:mod:`ctmap.routing.runners`).
"""

from __future__ import annotations

from numba import njit

HEAP_FULL = -1
DONE = 0


# --------------------------------------------------------------------------- heaps
@njit(cache=True, inline="always")
def _push1(hk, hi, size, key, item):
    """Push ``(key, item)`` on a binary min-heap held in ``hk``/``hi`` of ``size`` entries."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if hk[parent] <= key:
            break
        hk[i] = hk[parent]
        hi[i] = hi[parent]
        i = parent
    hk[i] = key
    hi[i] = item
    return size + 1


@njit(cache=True, inline="always")
def _pop1(hk, hi, size):
    """Remove the minimum of the heap; returns ``(key, item, new_size)``."""
    key = hk[0]
    item = hi[0]
    size -= 1
    lk = hk[size]
    li = hi[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if hk[c] >= lk:
            break
        hk[i] = hk[c]
        hi[i] = hi[c]
        i = c
    hk[i] = lk
    hi[i] = li
    return key, item, size


@njit(cache=True, inline="always")
def _less2(a1, a2, b1, b2):
    """Lexicographic ``(a1, a2) < (b1, b2)``."""
    return a1 < b1 or (a1 == b1 and a2 < b2)


@njit(cache=True, inline="always")
def _push2(hk1, hk2, hi, size, k1, k2, item):
    """Push on a binary min-heap ordered lexicographically by ``(k1, k2)``."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if not _less2(k1, k2, hk1[parent], hk2[parent]):
            break
        hk1[i] = hk1[parent]
        hk2[i] = hk2[parent]
        hi[i] = hi[parent]
        i = parent
    hk1[i] = k1
    hk2[i] = k2
    hi[i] = item
    return size + 1


@njit(cache=True, inline="always")
def _pop2(hk1, hk2, hi, size):
    """Remove the lexicographic minimum; returns ``(item, new_size)``."""
    item = hi[0]
    size -= 1
    l1 = hk1[size]
    l2 = hk2[size]
    li = hi[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _less2(hk1[c + 1], hk2[c + 1], hk1[c], hk2[c]):
            c += 1
        if not _less2(hk1[c], hk2[c], l1, l2):
            break
        hk1[i] = hk1[c]
        hk2[i] = hk2[c]
        hi[i] = hi[c]
        i = c
    hk1[i] = l1
    hk2[i] = l2
    hi[i] = li
    return item, size


# --------------------------------------------------------------------------- targets
@njit(cache=True, inline="always")
def _mark_targets(targets, tmark, gen):
    """``(remaining, single)``: one target is compared directly (``single``, no ``tmark`` needed, which
    may then be a 1-element dummy); several are marked in ``tmark`` with ``gen``."""
    if targets.shape[0] == 1:
        return 1, targets[0]
    remaining = 0
    for t in targets:
        if tmark[t] != gen:
            tmark[t] = gen
            remaining += 1
    return remaining, -1
