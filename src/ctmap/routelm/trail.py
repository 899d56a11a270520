"""The trail: the cells of the route so far around a waypoint, as a model with ``Preset.trail`` sees them.

A valid route repeats no cell (``DESIGN.md``), and the harness checks the cells of the polyline, not
the waypoints. A walker that remembers only its waypoints (``Preset.visited``: "this move ends within
half the longest move of an earlier waypoint") cannot tell a move that lands back on its own way from
a short step that passes beside it. After a short move, every way forward is "near" the previous
waypoint. So that memory blocks the right move as often as the wrong one, and a model learns to
trust it little: measured on the default twin's validation walks, a move straight back onto the
previous waypoint lost only 0.6 nats to it. The trail is exact instead: the cells of
:func:`ctmap.routing.rasterize_polyline` of the waypoints so far, the current one included (its own
cell left out), in the window of half-side ``reach`` (the longest move) centred on the current
waypoint. The model reads from it, for each move, whether the move's cells cross the trail and
whether the move ends on it (:meth:`ctmap.routelm.observe.ObservingLM.move_scalars`).

This is an observation, not a constraint: the model still chooses every move, and may cross its own
way.

:func:`trail_patches` writes the patches of every waypoint of a route (the packer, in training);
:func:`trail_patch` writes the patch of one waypoint (the decoders' reader, from the route so far).
"""

from __future__ import annotations

import numpy as np

from ..routing import rasterize_polyline


def _window(cells: np.ndarray, here, reach: int, out: np.ndarray) -> None:
    """Mark in ``out`` (``[2 reach + 1] x [2 reach + 1]``, row ``dy + reach``, column ``dx + reach``)
    the ``cells`` within ``reach`` of ``here``, other than ``here`` itself."""
    rel = np.asarray(cells, np.int64).reshape(-1, 2) - np.asarray(here, np.int64)
    keep = (np.abs(rel) <= reach).all(axis=1) & (rel != 0).any(axis=1)
    out[rel[keep, 1] + reach, rel[keep, 0] + reach] = True


def trail_patch(before, here, reach: int) -> np.ndarray:
    """``bool [2 reach + 1, 2 reach + 1]``: the trail at ``here`` of a route whose waypoints before it are
    ``before`` (cells ``(ix, iy)``, from the start; empty at the start)."""
    out = np.zeros((2 * reach + 1,) * 2, bool)
    if len(before):
        _window(rasterize_polyline(list(map(tuple, before)) + [tuple(here)]), here, reach, out)
    return out


def trail_patches(waypoints, reach: int) -> np.ndarray:
    """``bool [N, 2 reach + 1, 2 reach + 1]``: :func:`trail_patch` at every waypoint of a route
    (``N x 2`` cells), each from the waypoints before it."""
    wp = np.asarray(waypoints, np.int64).reshape(-1, 2)
    out = np.zeros((len(wp),) + (2 * reach + 1,) * 2, bool)
    cells, into = [wp[:1]], [np.zeros(1, np.int64)]
    for i in range(1, len(wp)):  # each segment's cells, tagged with the waypoint it leads to
        c = rasterize_polyline(wp[i - 1:i + 1])[1:]
        cells.append(c)
        into.append(np.full(len(c), i))
    cells, into = np.concatenate(cells), np.concatenate(into)
    for i in range(1, len(wp)):
        _window(cells[into <= i], wp[i], reach, out[i])
    return out
