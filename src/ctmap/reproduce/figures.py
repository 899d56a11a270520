"""Every figure of the reproduction (PNG, written beside ``report.md``): the named routes and their RSS
profiles, the gain distributions, the training-loss curves, and the live update before/after.
matplotlib is imported when a figure is drawn (Agg backend).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..routing.geometry import step_lengths
from ..routing.plot import draw_signal_map
from .config import PAIR_COLOURS, STRONG

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _heatmap(ax, twin):
    """The twin's best-server RSS on a fixed -120..-40 dBm scale, with buildings and BS."""
    im = draw_signal_map(ax, twin.walkable, twin.rss_dbm, twin.cell_size, twin.base_stations, vmin=-120, vmax=-40)
    ax.set_xlabel("x (m, east)")
    return im


def _plot_named_routes(twin, routes: dict, path: Path, profiles_path: Path) -> None:
    """The three named pairs over the heat map (solid: strongest signal, dashed: shortest), and
    their RSS along distance (the paper's Figs. 4-5)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.5, 7))
    im = _heatmap(ax, twin)
    for name, rr in routes.items():
        for obj, style in ((STRONG, "-"), ("shortest", "--")):
            xy = rr[obj].path_m
            ax.plot(xy[:, 0], xy[:, 1], style, color=PAIR_COLOURS[name], lw=2.2 if style == "-" else 1.4,
                    label=f"{name}: {'strongest signal' if obj == STRONG else 'shortest'}")
        ax.plot(*rr[STRONG].path_m[0], "o", color=PAIR_COLOURS[name], mec="k")
        ax.plot(*rr[STRONG].path_m[-1], "*", color=PAIR_COLOURS[name], mec="k", ms=12)
    ax.set_ylabel("y (m, north)")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    fig.colorbar(im, ax=ax, label="RSS (dBm)", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, len(routes), figsize=(5 * len(routes), 3.4), sharey=True, squeeze=False)
    for ax, (name, rr) in zip(axes[0], routes.items()):
        for obj, style in ((STRONG, "-"), ("shortest", "--")):
            r = rr[obj]
            dist = np.concatenate([[0.0], np.cumsum(step_lengths(r.cells, twin.cell_size))])
            ax.plot(dist, r.rss_dbm, style, color=PAIR_COLOURS[name], lw=1.2,
                    label=f"{'strongest' if obj == STRONG else 'shortest'} ({dist[-1]:.0f} m)")
        ax.set(title=f"{name} pair", xlabel="distance along route (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, frameon=False)
    axes[0][0].set_ylabel("RSS (dBm)")
    fig.tight_layout()
    fig.savefig(profiles_path, dpi=110)
    plt.close(fig)


def _plot_gain_distributions(ratio, gain_db, cost_pct, path: Path) -> None:
    """Histograms of cumulative-power ratio, mean-RSS gain and extra length over random pairs."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, data, label in zip(axes, (ratio, gain_db, cost_pct),
                               ("cumulative power ratio (strongest / shortest)", "mean RSS gain (dB)", "extra length (%)")):
        ax.hist(data, bins=30, color="#3b6fb6", edgecolor="white")
        ax.axvline(np.median(data), color="#d62728", lw=1.5, label=f"median {np.median(data):.2f}")
        ax.set_xlabel(label)
        ax.set_ylabel("pairs")
        ax.legend(frameon=False)
    if len(ratio) and max(ratio) / max(min(ratio), 1e-12) > 30:
        axes[0].set_xscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_loss(model_dirs: dict, path: Path) -> None:
    """Training-loss curves of the route models (one line per dataset variant, from M/loss.csv)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for variant, mdir in model_dirs.items():
        rows = [line.split(",") for line in (Path(mdir) / "loss.csv").read_text().splitlines()[1:] if line]
        losses = [float(r[1]) for r in rows]
        if losses:
            ax.plot(np.arange(1, len(losses) + 1), losses, label=variant)
    ax.set(xlabel="training step", ylabel="cross-entropy loss", yscale="log", title="Route model training")
    ax.grid(alpha=0.3)
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_before_after(twin, live, before: dict, after: dict, path: Path) -> None:
    """Heat map and strongest-signal routes (name -> N x 2 path in metres) before and after the
    live update, side by side."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), sharey=True)
    for ax, t, routes, title in ((axes[0], twin, before, "before"), (axes[1], live, after, "after")):
        im = _heatmap(ax, t)
        for name, xy in routes.items():
            ax.plot(xy[:, 0], xy[:, 1], color=PAIR_COLOURS.get(name, "w"), lw=2, label=name)
        ax.set_title(f"{title} (twin version {t.version})")
    axes[0].set_ylabel("y (m)")
    axes[1].legend(loc="upper right", fontsize=8)
    fig.colorbar(im, ax=axes, label="RSS (dBm)", shrink=0.85)
    fig.savefig(path, dpi=110)
    plt.close(fig)
