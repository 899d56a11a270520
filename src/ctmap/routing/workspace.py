"""What a :class:`ctmap.routing.Grid` shares between threads: search workspaces and made-once layers.

A search writes only its own :class:`Workspace` (distances, predecessors, stamps, heaps); the grid
keeps idle ones in a :class:`WorkspacePool` and lends one to each searching thread, at most
:func:`search_threads` at once (``CTMAP_THREADS``). Cost layers and other per-grid values are made
once, under a lock of their own key, in a :class:`LayerCache`. This module owns every lock, semaphore
and thread-local of routing but the landmark tables' own (:class:`ctmap.routing.prepare.Tables`).
"""

from __future__ import annotations

import contextlib
import os
import threading

import numpy as np

from ..errors import InvalidQuery

_DUMMY_I32 = np.zeros(1, np.int32)


def search_threads() -> int:
    """How many searches may run at once on one grid (and threads :func:`ctmap.twin.updates.replan`
    uses): ``CTMAP_THREADS`` when set (1 = everything serial), else ``min(2, cpu count)``."""
    env = os.environ.get("CTMAP_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise InvalidQuery(f"CTMAP_THREADS must be a whole number >= 1, got {env!r}") from None
    return max(1, min(2, os.cpu_count() or 1))


class Workspace:
    """Reusable search state for one grid of ``n`` padded cells (see :mod:`ctmap.routing.kernels`)."""

    def __init__(self, n: int):
        self.n = n
        self.dist = np.empty(n, np.float64)
        self.pred = np.zeros(n, np.int8)
        self.stamp = np.zeros(n, np.int32)
        self._tmark = None  # multi-target marks, allocated on first batch query
        self.gen = 0
        cap = int(min(n + 8, 1 << 16))
        self.hk = np.empty(cap, np.float64)
        self._hk2 = None  # second key of lexicographic heaps, allocated on first use
        self.hi = np.empty(cap, np.int64)
        self.counts = None  # coverage: four int32 arrays, allocated on first use
        self._stack = None  # widest flood: one int32 per cell, allocated on first use

    def next_gen(self) -> int:
        """Start a new query: a fresh stamp value (arrays are cleared only on int32 wrap-around)."""
        self.gen += 2
        if self.gen >= 2**31 - 4:
            self.stamp[:] = 0
            if self._tmark is not None:
                self._tmark[:] = 0
            self.gen = 2
        return self.gen

    def tmark(self, targets: np.ndarray) -> np.ndarray:
        """Target marks: a dummy for one target, a full int32 array (kept) for several."""
        if targets.shape[0] == 1:
            return _DUMMY_I32
        return self.stamp2()

    def stamp2(self) -> np.ndarray:
        """A second full int32 stamp array (multi-target marks, the second tree of a bidirectional
        search), allocated on first use; stamped with the same generations as ``stamp``."""
        if self._tmark is None:
            self._tmark = np.zeros(self.n, np.int32)
        return self._tmark

    def grow(self) -> None:
        """Double the heap capacity (called when a kernel reports HEAP_FULL)."""
        cap = 2 * self.hk.shape[0]
        self.hk = np.empty(cap, np.float64)
        self.hi = np.empty(cap, np.int64)
        if self._hk2 is not None:
            self._hk2 = np.empty(cap, np.float64)

    @property
    def hk2(self) -> np.ndarray:
        if self._hk2 is None or self._hk2.shape[0] != self.hk.shape[0]:
            self._hk2 = np.empty(self.hk.shape[0], np.float64)
        return self._hk2

    def stack(self) -> np.ndarray:
        """An int32 stack of one entry per cell (the widest flood), allocated on first use."""
        if self._stack is None:
            self._stack = np.empty(self.n, np.int32)
        return self._stack

    def coverage_counts(self):
        if self.counts is None:
            self.counts = tuple(np.zeros(self.n, np.int32) for _ in range(4))
        return self.counts


class WorkspacePool:
    """The search workspaces of one grid of ``n`` padded cells, lent one per searching thread.

    ``len(pool)`` is the number of idle workspaces. At most :func:`search_threads` are in use at once
    (further threads wait); a workspace is made only when none is idle."""

    def __init__(self, n: int):
        self.n = n
        self._idle: list[Workspace] = []
        self._lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(search_threads())
        self._tls = threading.local()

    def __len__(self) -> int:
        return len(self._idle)

    def current(self) -> Workspace:
        """The workspace this thread borrowed (every search runs inside :meth:`borrow`)."""
        ws = getattr(self._tls, "ws", None)
        if ws is None:
            raise RuntimeError("Grid search outside Grid._borrow()")  # a bug in routing
        return ws

    @contextlib.contextmanager
    def borrow(self):
        """Lend this thread a search workspace for the block (nested blocks share it).

        Idle workspaces wait in the pool; when none is idle a new one is made, up to
        :func:`search_threads` in use at once (further threads wait). A search touches no shared
        state but the read-only layers and its own workspace, and its result does not depend on which
        workspace it ran in (stamps only compare with the query's own generation), so searches in
        parallel threads give exactly the results of the same searches one after another."""
        tls = self._tls
        if getattr(tls, "ws", None) is not None:
            yield tls.ws
            return
        self._slots.acquire()
        try:
            with self._lock:
                ws = self._idle.pop() if self._idle else None
            if ws is None:
                ws = Workspace(self.n)
            tls.ws = ws
            try:
                yield ws
            finally:
                tls.ws = None
                with self._lock:
                    self._idle.append(ws)
        finally:
            self._slots.release()

    def adopt(self, old: "WorkspacePool") -> None:
        """Take ``old``'s idle workspaces of the same size (a live update's new grid): their arrays
        are already in memory, so the first searches pay no allocation or page faults. They are only
        scratch (generation stamps keep counting, so no cell looks touched by the new queries);
        ``old`` gives them up under its lock and makes a fresh one should it be searched again."""
        with old._lock:
            idle, old._idle = old._idle, []
        with self._lock:
            self._idle.extend(ws for ws in idle if ws.n == self.n)


class LayerCache(dict):
    """Per-grid values made once on first use (cost layers, labels, scales, the bottleneck tree).

    A plain dict of ``key -> value`` with thread-safe makers: a value is made under a lock of its own
    key, so two threads never build the same layer twice and building one does not hold up another."""

    def __init__(self):
        super().__init__()
        self._key_locks: dict = {}
        self._lock = threading.Lock()

    def key_lock(self, key) -> threading.RLock:
        """The lock under which the entry ``key`` (or a family of entries) is made."""
        lk = self._key_locks.get(key)
        if lk is None:
            with self._lock:
                lk = self._key_locks.setdefault(key, threading.RLock())
        return lk

    def made(self, key, make):
        """``self[key]``, made by ``make()`` on first use (thread-safe, made once)."""
        try:
            return self[key]
        except KeyError:
            pass
        with self.key_lock(key):
            if key not in self:
                self[key] = make()
            return self[key]

    def latest(self, family: str, key, make):
        """Like :meth:`made` for a family of entries of which only the latest is kept (one lambda of
        ``balanced``, one threshold of ``coverage``); ``key`` is a tuple starting with ``family``."""
        hit = self.get(key)
        if hit is not None:
            return hit
        with self.key_lock(family):
            hit = self.get(key)
            if hit is None:
                hit = make()
                for k in [k for k in list(self) if isinstance(k, tuple) and k[0] == family]:
                    self.pop(k, None)
                self[key] = hit
        return hit

    def per_table(self, key, table, make):
        """A value cached per ``key`` *and* landmark table (a table replaced by ``prepare`` gets its
        own), made on first use: a live update pays for it only when such a route is searched."""
        hit = self.get(key)
        if hit is not None and hit[0] is table:
            return hit[1]
        with self.key_lock(key):
            hit = self.get(key)
            if hit is None or hit[0] is not table:
                hit = (table, make())
                self[key] = hit
        return hit[1]
