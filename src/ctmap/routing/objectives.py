"""The six route objectives: their per-cell cost layers and the cost of any path under each.

Which signal enters a move's cost: always the signal of the cell the move *enters* (``j`` in a move
``i -> j``); the start cell's signal never enters an additive cost. ``widest`` and ``paper`` are
bottleneck objectives over *every* cell of the path, start and end included.

======================  ==========================================================================
objective               cost the search minimises (``L`` = move length in metres, ``S`` in dBm)
======================  ==========================================================================
``shortest``            sum of ``L``
``inverse-signal``      sum over entered cells of ``1 / (S_hat(j) + 1e-3)``, ``S_hat = P / P_max``,
                        ``P = 10**(S/10)`` mW, ``P_max`` the largest ``P`` over walkable cells
                        (Eq. 2 of the paper; the step length is ignored)
``balanced``            sum of ``L * (1 + lam * g(S(j)))``, ``g = (S_max - S) / (S_max - S_floor)``
                        clipped to [0, 1]; ``S_max`` the strongest walkable cell, ``S_floor`` the
                        twin's floor value (the weakest walkable cell when no floor is given)
``coverage``            lexicographic: first the metres below the threshold ``T`` (a move of
                        length ``L`` into a cell with ``S(j) < T`` counts ``L``), then the length;
                        :func:`path_cost` returns the first component (metres below ``T``)
``widest``              ``-min S`` over the path (lower is better), then the length (two phases)
``paper``               Algorithm 1 of the paper (best-first by ``S``, no cost of its own); its path
                        maximises the weakest cell, so its cost is ``-min S`` like ``widest``
======================  ==========================================================================
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidQuery
from .geometry import as_cells, step_lengths

OBJECTIVES = ("shortest", "paper", "inverse-signal", "widest", "coverage", "balanced")
SIGNAL_OBJECTIVES = tuple(o for o in OBJECTIVES if o != "shortest")
INVERSE_EPS = 1e-3

DESCRIPTIONS = {
    "shortest": "shortest walking distance",
    "paper": "the paper's Algorithm 1 (best-first by signal strength)",
    "inverse-signal": "least inverse-signal cost (Eq. 2 of the paper)",
    "widest": "strongest weakest-point signal, then shortest",
    "coverage": "fewest metres below the signal threshold, then shortest",
    "balanced": "distance weighted by signal weakness (lambda trade-off)",
}


def check_objective(objective: str) -> str:
    """Return ``objective`` if it is one of :data:`OBJECTIVES`, else raise InvalidQuery."""
    if objective not in OBJECTIVES:
        raise InvalidQuery(f"unknown objective '{objective}'; choose one of {', '.join(OBJECTIVES)}")
    return objective


def check_options(lam: float = 1.0, threshold_dbm: float = -100.0, snap_radius: float = 25.0,
                  max_detour: float | None = None) -> None:
    """Raise InvalidQuery unless the numeric route options are finite and in range."""
    for name, val in (("lam", lam), ("threshold_dbm", threshold_dbm), ("snap_radius", snap_radius)):
        if not isinstance(val, (int, float, np.integer, np.floating)) or not np.isfinite(val):
            raise InvalidQuery(f"{name} must be a finite number, got {val!r}")
    if lam < 0:
        raise InvalidQuery(f"lam must be >= 0, got {lam}")
    if snap_radius < 0:
        raise InvalidQuery(f"snap_radius must be >= 0 metres, got {snap_radius}")
    if max_detour is not None:
        if not isinstance(max_detour, (int, float, np.integer, np.floating)) or not np.isfinite(max_detour) \
                or max_detour < 0:
            raise InvalidQuery(f"max_detour must be a number >= 0 (0.2 = 20% longer), got {max_detour!r}")


def inverse_signal_costs(rss_dbm: np.ndarray, walkable: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Per-cell entering cost of ``inverse-signal``: ``1 / (P / P_max + 1e-3)`` (dimensionless).

    ``P_max`` is taken over walkable cells (over all cells when none is walkable); ``S_hat = P / P_max
    = 10**((S - S_max) / 10)``. Computed in place in ``out`` (float64, same shape) when given, so
    a 25M-cell grid needs no temporaries.
    """
    smax = float(rss_dbm[walkable].max()) if walkable.any() else float(rss_dbm.max())
    out = np.empty(rss_dbm.shape, np.float64) if out is None else out
    np.subtract(rss_dbm, smax, out=out, dtype=np.float64)
    out /= 10.0
    np.power(10.0, out, out=out)
    out += INVERSE_EPS
    np.reciprocal(out, out=out)
    return out


def signal_span(rss_dbm: np.ndarray, walkable: np.ndarray, floor_dbm: float | None) -> tuple[float, float]:
    """``(S_max, S_floor)`` in dBm used by ``balanced``'s weakness ``g``."""
    vals = rss_dbm[walkable] if walkable.any() else rss_dbm.ravel()
    smax = float(vals.max())
    sfloor = float(floor_dbm) if floor_dbm is not None else float(vals.min())
    return smax, min(sfloor, smax)


def weakness(rss_dbm: np.ndarray, walkable: np.ndarray, floor_dbm: float | None,
             out: np.ndarray | None = None) -> np.ndarray:
    """``g(S) = (S_max - S) / (S_max - S_floor)`` clipped to [0, 1]; 0 everywhere if the span is 0.

    Float64; computed in place in ``out`` (same shape) when given, with the same operations (hence
    the same bits) as without it."""
    smax, sfloor = signal_span(rss_dbm, walkable, floor_dbm)
    out = np.empty(rss_dbm.shape, np.float64) if out is None else out
    if smax - sfloor <= 0:
        out[...] = 0.0
        return out
    np.subtract(smax, rss_dbm, out=out, dtype=np.float64)
    out /= smax - sfloor
    np.clip(out, 0.0, 1.0, out=out)
    return out


def balanced_factors(g: np.ndarray, lam: float, out: np.ndarray | None = None) -> np.ndarray:
    """Per-metre factor of ``balanced``: ``1 + lam * g`` (into ``out`` when given, same bits)."""
    if out is None:
        return 1.0 + float(lam) * g
    np.multiply(g, float(lam), out=out)
    out += 1.0
    return out


def path_cost(grid, cells, objective: str, *, threshold_dbm: float = -100.0, lam: float = 1.0) -> float:
    """Cost of any contiguous path ``cells`` (``(N, 2)`` of ``(ix, iy)``) under ``objective``.

    Equals the quantity the search for that objective minimises (see the module table); for
    ``coverage`` it is the metres below ``threshold_dbm`` (the length breaks ties in the search);
    for ``widest`` and ``paper`` it is ``-min S`` in dBm. The evaluation harness uses this as J.
    """
    check_objective(objective)
    arr = as_cells(cells)
    if len(arr) == 0:
        raise InvalidQuery("path_cost needs a non-empty path")
    if np.abs(np.diff(arr, axis=0)).max(initial=0) > 1:
        raise InvalidQuery("path_cost needs a contiguous path (each step a king move)")
    c = grid.cell_size
    if objective == "shortest":
        return float(step_lengths(arr, c).sum())
    rss = grid.require_signal(objective)
    s = rss[arr[:, 1], arr[:, 0]].astype(np.float64)
    if objective in ("widest", "paper"):
        return float(-s.min())
    entered = arr[1:]
    if objective == "inverse-signal":
        a = grid.layer_inverse()[entered[:, 1], entered[:, 0]]
        return float(a.sum())
    lens = step_lengths(arr, c)
    if objective == "coverage":
        return float((lens * (s[1:] < threshold_dbm)).sum())
    b = balanced_factors(grid.layer_weakness()[entered[:, 1], entered[:, 0]], lam)
    return float((lens * b).sum())
