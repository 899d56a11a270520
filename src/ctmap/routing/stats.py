"""Route statistics: the one function that describes every route (CLI, API, evaluation, dataset).

Definitions (DESIGN.md), for a path of cells ``v_0 .. v_n`` with signal ``S`` in dBm:

- ``length_m``: sum of move lengths (``c`` straight, ``c*sqrt(2)`` diagonal); ``cells``: ``n + 1``;
- ``mean_rss_dbm``, ``std_rss_dbm`` (population), ``min_rss_dbm``, ``p10_rss_dbm`` (10th percentile,
  linear interpolation): over all cells of the path, in dBm;
- ``cum_power_mw``: sum over cells of ``10**(S/10)`` mW; ``cum_power_ratio``: that sum divided by the
  same sum along the reference route (the shortest route between the same end cells by default);
- ``outage_m``: metres of moves that enter a cell with ``S < threshold`` (the rule the ``coverage``
  objective minimises); ``outage_share`` = ``outage_m / length_m`` (0 for a one-cell route);
- ``handovers``: changes of serving base station between consecutive cells, skipping cells that
  no base station serves; ``mean_sinr_db``: mean SINR over the cells when the grid has SINR.

Signal statistics are ``None`` on grids without a signal layer (for example Moving AI maps).
"""

from __future__ import annotations

import numpy as np

from .geometry import as_cells, step_lengths

STAT_KEYS = ("length_m", "cells", "mean_rss_dbm", "std_rss_dbm", "min_rss_dbm", "p10_rss_dbm",
             "cum_power_mw", "cum_power_ratio", "outage_m", "outage_share", "handovers", "mean_sinr_db")


def cum_power_mw(grid, cells) -> float:
    """Sum of the linear received power ``10**(S/10)`` mW over the cells of a path."""
    arr = as_cells(cells)
    s = grid.rss_dbm[arr[:, 1], arr[:, 0]].astype(np.float64)
    return float(np.power(10.0, s / 10.0).sum())


def count_handovers(serving: np.ndarray) -> int:
    """Number of changes of serving BS along a sequence of BS indices, ignoring ``-1`` (no server)."""
    served = serving[serving >= 0]
    return int(np.count_nonzero(served[1:] != served[:-1])) if len(served) > 1 else 0


def route_stats(grid, cells, *, threshold_dbm: float = -100.0, reference_cells=None) -> dict:
    """Statistics of the route ``cells`` on ``grid`` (keys :data:`STAT_KEYS`, JSON-ready floats).

    ``reference_cells`` is the route that ``cum_power_ratio`` compares against; when omitted, the
    shortest route between the same end cells is computed (``None`` if there is none).
    """
    arr = as_cells(cells)
    lens = step_lengths(arr, grid.cell_size)
    length = float(lens.sum())
    out = dict.fromkeys(STAT_KEYS)
    out["length_m"] = length
    out["cells"] = int(len(arr))
    if grid.rss_dbm is not None and len(arr):
        s = grid.rss_dbm[arr[:, 1], arr[:, 0]].astype(np.float64)
        out["mean_rss_dbm"] = float(s.mean())
        out["std_rss_dbm"] = float(s.std())
        out["min_rss_dbm"] = float(s.min())
        out["p10_rss_dbm"] = float(np.percentile(s, 10))
        cum = float(np.power(10.0, s / 10.0).sum())
        out["cum_power_mw"] = cum
        outage = float((lens * (s[1:] < threshold_dbm)).sum())
        out["outage_m"] = outage
        out["outage_share"] = outage / length if length > 0 else 0.0
        if reference_cells is None:
            reference_cells = grid.shortest_cells(tuple(arr[0]), tuple(arr[-1]))
        if reference_cells is not None and len(reference_cells):
            ref = cum_power_mw(grid, reference_cells)
            out["cum_power_ratio"] = cum / ref if ref > 0 else None
    if grid.serving is not None and len(arr):
        out["handovers"] = count_handovers(grid.serving[arr[:, 1], arr[:, 0]])
    if grid.sinr_db is not None and len(arr):
        out["mean_sinr_db"] = float(grid.sinr_db[arr[:, 1], arr[:, 0]].astype(np.float64).mean())
    return out


def sample_stats(grid, cells, lengths, *, threshold_dbm: float = -100.0, reference_cum_mw: float | None = None) -> dict:
    """Statistics (keys :data:`STAT_KEYS`) of a route given as samples along it: ``cells`` ``[M, 2]``
    ``(iy, ix)`` under each sample and ``lengths`` ``[M]`` metres walked over it (network mode).

    The same quantities as :func:`route_stats`, per metre instead of per cell: signal statistics
    are length-weighted (the 10th percentile too), ``cum_power_mw`` sums ``P * l / c`` (a cell's
    power per cell length walked, so both modes agree on a straight 1 m-cell walk), ``outage_m`` sums
    the lengths below ``threshold_dbm``; ``cells`` counts the cells in walking order (a cell
    repeated by consecutive samples once); ``cum_power_ratio`` divides by ``reference_cum_mw``.
    """
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    w = np.asarray(lengths, np.float64)
    out = dict.fromkeys(STAT_KEYS)
    length = float(w.sum())
    out["length_m"] = length
    flat = cells[:, 0] * grid.nx + cells[:, 1]
    out["cells"] = int(1 + np.count_nonzero(flat[1:] != flat[:-1])) if len(flat) else 0
    if not len(w) or length <= 0:
        return out
    if grid.rss_dbm is not None:
        s = grid.rss_dbm[cells[:, 0], cells[:, 1]].astype(np.float64)
        mean = float((w * s).sum() / length)
        out["mean_rss_dbm"] = mean
        out["std_rss_dbm"] = float(np.sqrt(max(0.0, (w * (s - mean) ** 2).sum() / length)))
        out["min_rss_dbm"] = float(s.min())
        order = np.argsort(s, kind="stable")
        cw = np.cumsum(w[order])
        out["p10_rss_dbm"] = float(s[order][min(len(s) - 1, int(np.searchsorted(cw, 0.1 * length)))])
        cum = float((np.power(10.0, s / 10.0) * w).sum() / grid.cell_size)
        out["cum_power_mw"] = cum
        out["outage_m"] = float(w[s < threshold_dbm].sum())
        out["outage_share"] = out["outage_m"] / length
        if reference_cum_mw:
            out["cum_power_ratio"] = cum / reference_cum_mw
    if grid.serving is not None:
        out["handovers"] = count_handovers(grid.serving[cells[:, 0], cells[:, 1]])
    if grid.sinr_db is not None:
        out["mean_sinr_db"] = float((w * grid.sinr_db[cells[:, 0], cells[:, 1]]).sum() / length)
    return out
