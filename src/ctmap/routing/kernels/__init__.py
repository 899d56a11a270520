"""Compiled search kernels over the implicit 8-connected grid (numba, ``cache=True``).

No graph is ever built: a kernel walks the grid arrays directly. All arrays are *padded* and flat:
the grid of ``nx x ny`` cells gets a one-cell border of blocked cells, so the padded width is
``W = nx + 2`` and cell ``(ix, iy)`` has flat index ``p = (iy + 1) * W + (ix + 1)``; neighbours are
``p + offset`` with no bounds checks. Moves follow :mod:`ctmap.routing.geometry` (code ``k`` in
``0..7``, straight moves first); a diagonal move needs both side cells walkable (no corner cutting).

Kernels release the GIL (``nogil=True``): searches with separate workspaces run in parallel threads.
Search state lives in a caller-owned workspace that is reused across queries: ``stamp`` marks the
cells touched by the current query (``stamp == gen`` open, ``gen + 1`` closed, anything smaller
untouched), so a new query costs nothing to reset. Predecessors are stored as the move code that
entered a cell (int8). Heaps are lazy binary heaps in fixed arrays; when one would overflow the
kernel returns ``HEAP_FULL`` and the caller grows it and runs the query again.

The kernels by family, one module each: :mod:`.moves` (move codes, segments, paths), :mod:`.heap`
(heaps, status codes, target marks), :mod:`.bounds` (A* lower bounds, landmark quantisation and
scale scans), :mod:`.search` (Dijkstra / A*, the paper's Algorithm 1, ``coverage``) and
:mod:`.bottleneck` (``widest``). Every name is re-exported here: ``from ctmap.routing.kernels import X``.
numba's on-disk cache of a kernel is invalidated only when its *own* file changes, not when a kernel
it calls in another file does: after editing one of these modules, clear ``__pycache__`` here.
"""

from .bottleneck import bottleneck, bottleneck_flood, bottleneck_tree
from .bounds import LM_INF, LM_MAX, TIE, any_greater, masked_min, max_closed, min_ratio, quantise_landmark
from .graph import best_first, chain_parts, lex_dijkstra, maximin, query_additive, snap_point
from .heap import DONE, HEAP_FULL
from .moves import SQRT2, backtrack, line_cells, move_offsets
from .search import coverage_search, dijkstra, paper_search

__all__ = ["lex_dijkstra", "best_first", "maximin", "snap_point", "chain_parts", "query_additive", "SQRT2", "HEAP_FULL", "DONE", "TIE", "LM_INF", "LM_MAX", "move_offsets", "line_cells", "backtrack",
           "quantise_landmark", "max_closed", "min_ratio", "masked_min", "any_greater", "dijkstra",
           "paper_search", "coverage_search", "bottleneck_flood", "bottleneck_tree", "bottleneck"]
