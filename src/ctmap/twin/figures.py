"""Figures written with every build (like the paper's Figs. 2-3), into ``DIR/figures/``.

- ``study_area.png``: footprints (shaded by height), the other walkability layers (water, rail,
  barriers; :mod:`ctmap.twin.layers`) in their own colours, BS positions with their pointing
  direction, the radio-map window;
- ``rss_best.png``: best-server RSS heat map in dBm (colour bar in dBm), buildings in grey,
  cells with no coverage in white;
- ``rss_<BS>.png`` per BS on request.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .layers import LAYERS

LAYER_COLOURS = {"water": "#5696e0", "rail": "#967a62", "barriers": "#0c0c0c"}  # as the web page's tiles


def _mpl():
    import matplotlib  # lazy: matplotlib is slow to import and only figures need it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: matplotlib

    return plt


def _ring_path(rings):
    """A matplotlib Path of a polygon with holes (exterior + interior rings)."""
    from matplotlib.path import Path as MplPath  # lazy: matplotlib

    verts, codes = [], []
    for ring in rings:
        r = np.asarray(ring, dtype=float)[:, :2]
        verts.extend(r.tolist())
        codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(r) - 2) + [MplPath.CLOSEPOLY])
    return MplPath(verts, codes)


def _draw_buildings(ax, buildings: dict | None, walkable=None, cell=1.0, face="0.75", by_height=False):
    """Footprints (holes kept) in grey, or coloured by height; falls back to the mask's outline.
    Returns the ScalarMappable of the height colours (or None)."""
    from matplotlib.cm import ScalarMappable  # lazy: matplotlib
    from matplotlib.colors import Normalize  # lazy: matplotlib
    from matplotlib.patches import PathPatch  # lazy: matplotlib

    feats = (buildings or {}).get("features", [])
    if not feats and walkable is not None:
        ny, nx = walkable.shape
        ax.contourf((np.arange(nx) + 0.5) * cell, (np.arange(ny) + 0.5) * cell, (~walkable).astype(float),
                    levels=[0.5, 1.5], colors=[face])
        return None
    heights = [float(f.get("properties", {}).get("height_m") or 0.0) for f in feats]
    sm = None
    if by_height and heights:
        import matplotlib  # lazy: matplotlib

        sm = ScalarMappable(Normalize(0, max(heights) or 1.0), matplotlib.colormaps["Greys"])
    for f, h in zip(feats, heights):
        g = f["geometry"]
        polys = [g["coordinates"]] if g["type"] == "Polygon" else g.get("coordinates", [])
        for rings in polys:
            fc = sm.to_rgba(0.25 * sm.norm.vmax + 0.75 * h) if sm is not None else face
            ax.add_patch(PathPatch(_ring_path(rings), facecolor=fc, edgecolor="0.3", lw=0.4))
    return sm


def _draw_layers(ax, twin) -> list:
    """The cells water, rail and barriers block (from the twin's ``blocked_by``), each in its colour;
    returns legend handles naming each layer with its blocked cells (none for twins without layers)."""
    from matplotlib.colors import to_rgba  # lazy: matplotlib
    from matplotlib.patches import Patch  # lazy: matplotlib

    bb = twin.extra_arrays.get("blocked_by")
    if bb is None:
        return []
    c, cells = twin.cell_size, twin.walkable_layers
    img = np.zeros(bb.shape + (4,))
    handles = []
    for bit, name in enumerate(LAYERS):
        if name in LAYER_COLOURS and name in cells:
            img[((bb >> bit) & 1 == 1) & (bb & 1 == 0)] = to_rgba(LAYER_COLOURS[name])
            handles.append(Patch(color=LAYER_COLOURS[name], label=f"{name} ({cells[name]:,} cells blocked)"))
    ax.imshow(img, origin="lower", extent=(0, twin.nx * c, 0, twin.ny * c), interpolation="nearest", zorder=3)
    return handles


def _draw_streets(ax, twin) -> None:
    """The stored walking network (network mode), thin dark lines; nothing for twins without one."""
    from matplotlib.collections import LineCollection  # lazy: matplotlib

    if not twin.has_network:
        return
    xy, e = twin.extra_arrays["street_nodes"], twin.extra_arrays["street_edges"]
    net = twin.manifest["network"]
    ax.add_collection(LineCollection(xy[e], colors="0.15", linewidths=0.5, alpha=0.7, zorder=4,
                                     label=f"walking network ({net['length_m'] / 1000:.1f} km)"))


def _draw_bs(ax, twin):
    for bs in twin.base_stations:
        x, y, z = bs.position_m
        ax.plot(x, y, marker="^", ms=9, mfc="red" if bs.enabled else "white", mec="black", zorder=5)
        if bs.look_at_m is not None:
            dx, dy = bs.look_at_m[0] - x, bs.look_at_m[1] - y
            n = max(1e-6, np.hypot(dx, dy))
            ax.annotate("", xy=(x + 40 * dx / n, y + 40 * dy / n), xytext=(x, y),
                        arrowprops=dict(arrowstyle="->", color="red", lw=1.2), zorder=5)
        ax.text(x + 6, y + 6, f"{bs.name}\n{z:.0f} m", fontsize=7, zorder=6,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", alpha=0.7, lw=0))


def _frame(ax, twin, title):
    W, H = twin.nx * twin.cell_size, twin.ny * twin.cell_size
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title, fontsize=10)


def study_area(twin, path, buildings: dict | None = None) -> Path:
    """Footprints, BS positions and the window in the local frame."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(8.6, 7), dpi=110)
    sm = _draw_buildings(ax, buildings, twin.walkable, twin.cell_size, by_height=True)
    W, H = twin.nx * twin.cell_size, twin.ny * twin.cell_size
    ax.plot([0, W, W, 0, 0], [0, 0, H, H, 0], color="tab:blue", lw=1.5, label="radio-map window")
    layer_handles = _draw_layers(ax, twin)
    _draw_streets(ax, twin)
    _draw_bs(ax, twin)
    for lm in twin.landmarks[:40]:
        ax.plot(*lm.position_m, "k.", ms=2)
    _frame(ax, twin, f"Study area: {twin.manifest.get('name', '')} ({W:.0f} x {H:.0f} m, {twin.n_bs} BS)")
    m = 0.06 * max(W, H)
    ax.set_xlim(-m, W + m)
    ax.set_ylim(-m, H + m)
    if sm is not None:
        fig.colorbar(sm, ax=ax, shrink=0.85).set_label("building height (m)")
    ax.legend(handles=ax.get_legend_handles_labels()[0] + layer_handles, loc="lower right", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def rss_map(twin, path, layer: np.ndarray | None = None, title: str | None = None, buildings: dict | None = None) -> Path:
    """Heat map of an RSS layer in dBm (default: best server), colour bar in dBm."""
    plt = _mpl()
    rss = twin.rss_dbm if layer is None else layer
    show = np.ma.masked_where(~twin.walkable | (rss <= twin.rss_floor_dbm), rss)
    valid = show.compressed()
    vmin = float(np.percentile(valid, 1)) if valid.size else -140
    vmax = float(np.percentile(valid, 99.5)) if valid.size else -40
    fig, ax = plt.subplots(figsize=(8.6, 7), dpi=110)
    c = twin.cell_size
    im = ax.imshow(show, origin="lower", extent=(0, twin.nx * c, 0, twin.ny * c), cmap="viridis", vmin=vmin, vmax=vmax,
                   interpolation="nearest")
    _draw_buildings(ax, buildings, twin.walkable, c, face="0.55")
    layer_handles = _draw_layers(ax, twin)  # blocked cells of water, rail, barriers: not "no coverage"
    if layer_handles:
        ax.legend(handles=layer_handles, loc="lower right", fontsize=7, framealpha=0.85)
    _draw_bs(ax, twin)
    cb = fig.colorbar(im, ax=ax, shrink=0.85)
    cb.set_label("RSS (dBm)")
    _frame(ax, twin, title or f"Best-server RSS (dBm), {twin.frequency_hz / 1e9:.2f} GHz, rx 1.5 m, twin v{twin.version}; "
           "white = no coverage")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def write_figures(twin, directory, *, per_bs: bool = False, buildings: dict | None = None) -> list[Path]:
    """Write the build figures into ``directory``; return their paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if buildings is None:
        buildings = twin.buildings_geojson()
    out = [study_area(twin, d / "study_area.png", buildings), rss_map(twin, d / "rss_best.png", buildings=buildings)]
    if per_bs:
        for i, bs in enumerate(twin.base_stations):
            out.append(rss_map(twin, d / f"rss_{bs.name}.png", twin.bs_layer(i)[1],
                               f"RSS of {bs.name} (dBm), {bs.power_dbm:g} dBm transmit", buildings))
    return out
