"""Figures of routes over the signal map (used by ``ctmap compare`` and ``ctmap reproduce``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fileio import write_atomic
from .geometry import step_lengths


def draw_signal_map(ax, walkable, rss_dbm, cell_size: float, base_stations=(), vmin=None, vmax=None):
    """Draw the RSS of walkable cells (dBm, viridis) with non-walkable cells in grey and base stations
    as triangles (grey when switched off) on ``ax``; returns the RSS image (None without signal)."""
    ext = (0, walkable.shape[1] * cell_size, 0, walkable.shape[0] * cell_size)
    im = None
    if rss_dbm is not None:
        im = ax.imshow(np.where(walkable, rss_dbm, np.nan), origin="lower", extent=ext, cmap="viridis",
                       vmin=vmin, vmax=vmax)
    ax.imshow(np.where(walkable, np.nan, 1.0), origin="lower", extent=ext, cmap="Greys", vmin=0, vmax=1.5)
    for bs in base_stations:
        ax.plot(bs.position_m[0], bs.position_m[1], marker="^", ms=9, mec="k", color="w" if bs.enabled else "#888888")
    return im


def _profile(route, c: float):
    """Distance along a route (m) and its signal (dBm): per cell on the grid, per sample on the streets."""
    if hasattr(route, "profile"):
        return route.profile()
    if route.rss_dbm is None:
        return None, None
    return np.concatenate([[0.0], np.cumsum(step_lengths(route.cells, c))]), route.rss_dbm


def plot_compare(grid, routes: dict, path: Path, threshold_dbm: float | None = None) -> None:
    """Figure of ``routes`` over the signal heat map, and their RSS along distance (paper Figs. 4-5);
    the outage threshold is drawn on the profiles when given."""
    import matplotlib  # lazy: pulls matplotlib and picks its Agg backend, for figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = grid.cell_size
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(14, 6), gridspec_kw={"width_ratios": [1.2, 1]})
    im = draw_signal_map(ax, grid.walkable, grid.rss_dbm, c)
    if im is not None:
        fig.colorbar(im, ax=ax, label="RSS (dBm)", shrink=0.8)
    for name, r in routes.items():
        xy = r.path_m
        ax.plot(xy[:, 0], xy[:, 1], lw=1.6, label=name)
        dist, rss = _profile(r, c)
        if rss is not None:
            ax2.plot(dist, rss, lw=1.2, label=f"{name} ({dist[-1]:.0f} m)")
    first = next(iter(routes.values())).path_m
    ax.plot(*first[0], "ko", ms=6)
    ax.plot(*routes[next(iter(routes))].path_m[-1], "k*", ms=10)
    ax.set(xlabel="x (m, east)", ylabel="y (m, north)", title="Routes over the signal map")
    ax.legend(loc="best", fontsize=8)
    lows = [p[1].min() for p in (_profile(r, c) for r in routes.values()) if p[1] is not None and len(p[1])]
    if threshold_dbm is not None and lows and threshold_dbm >= min(lows) - 10:  # only when near the data
        ax2.axhline(threshold_dbm, color="k", ls="--", lw=0.8, label=f"threshold {threshold_dbm:g} dBm")
    ax2.set(xlabel="distance along route (m)", ylabel="RSS (dBm)", title="Signal along each route")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    write_atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
