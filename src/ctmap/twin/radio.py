"""Radio maps with Sionna RT: per-BS path gain, post-processing, convergence report.

Antennas follow the reference paper: every BS is a 1x1 planar array (0.5 lambda spacing) with the
3GPP TR 38.901 element pattern (8 dBi peak, 65 deg half-power beam width, 30 dB front-to-back),
vertically polarised; the receiver is a dipole with cross polarisation. **Caveat, recorded in the
manifest:** Sionna's ``RadioMapSolver`` ignores the receiver array (it treats the receiver as an
isotropic antenna collecting both polarisations), so the maps are transmit-pattern x channel gains.

Every BS is traced on its own (one transmitter in the scene at a time, seed ``settings.seed + i``),
so a live update can re-trace one BS and get exactly the layer a full rebuild would give.

Post-processing (:func:`post_process`): the Monte-Carlo estimate of a 1 m cell is noisy and is 0
where no ray crossed it. The twin stores a **local-area mean** of the traced linear path gain over
the walkable cells of a square window around each walkable cell (:func:`local_mean`; cells inside
buildings take no part, so shadows stay sharp at walls). The window is adaptive, as in the
k-nearest-photon density estimate of photon mapping: the smallest half-width r in
``smoothing_radii`` (2, 4, 8, 16 cells: 5, 9, 17, 33 m squares) whose window holds at least
``smoothing_min_hits`` (32) ray-hit cells, else the largest. A 5 m window is about 65 wavelengths at
3.9 GHz, the usual small-scale-fading averaging scale, and is what lit streets get; the wider
windows act only in shadow, where few rays arrive and the diffracted field varies slowly (the
manifest records the share of walkable cells per window size). Cells with no traced ray in their
largest window stay 0 ("no coverage"): no value is invented beyond the averaging window. The raw
ray-hit share is reported next to the post-processed one.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from .model import BaseStation
from .sites import window_cells

RX_CAVEAT = ("Sionna's RadioMapSolver treats the receiver as isotropic: the dipole / cross-polarised receiver "
             "array is recorded but does not shape the maps")


@dataclass
class RTSettings:
    """Ray-tracing settings (Sionna RT ``RadioMapSolver``)."""

    samples_per_tx: int = 5_000_000  # rays per BS
    max_depth: int = 5  # interactions per path
    diffraction: bool = True
    edge_diffraction: bool = True
    refraction: bool = True
    specular_reflection: bool = True
    diffuse_reflection: bool = False
    seed: int = 42  # BS i uses seed + i
    rx_height_m: float = 1.5
    smoothing_radii: tuple[int, ...] = (2, 4, 8, 16)  # adaptive local-mean half-widths, cells; () disables
    smoothing_min_hits: int = 32  # ray-hit cells a window must hold, else the next wider one is used
    convergence_factor: int = 4  # the denser run has this many times more rays
    convergence_bs: int = 0  # index of the BS traced densely (-1: skip the check)
    threads: int = 1  # Dr.Jit CPU threads; 1 is bitwise deterministic (2 are not), 0 = Dr.Jit default

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RTSettings":
        names = set(cls.__dataclass_fields__)
        kw = {k: v for k, v in d.items() if k in names}
        if "smoothing_radii" in kw:
            kw["smoothing_radii"] = tuple(int(r) for r in kw["smoothing_radii"])
        return cls(**kw)


def configure_arrays(scene) -> None:
    """Set the paper's antennas: 38.901 1x1 array at the BS, cross-polarised dipole at the receiver."""
    from sionna.rt import PlanarArray  # lazy: pulls Sionna RT

    scene.tx_array = PlanarArray(num_rows=1, num_cols=1, vertical_spacing=0.5, horizontal_spacing=0.5,
                                 pattern="tr38901", polarization="V")
    scene.rx_array = PlanarArray(num_rows=1, num_cols=1, vertical_spacing=0.5, horizontal_spacing=0.5,
                                 pattern="dipole", polarization="cross")


def antenna_record() -> dict:
    return {"tx": {"array": "1x1 planar", "spacing_wavelengths": 0.5, "pattern": "tr38901", "polarization": "V"},
            "rx": {"array": "1x1 planar", "pattern": "dipole", "polarization": "cross"}, "caveat": RX_CAVEAT}


def _transmitter(bs: BaseStation, offset_m, name: str = "tx"):
    import mitsuba as mi  # lazy: pulls Mitsuba / Dr.Jit
    from sionna.rt import Transmitter  # lazy: pulls Sionna RT

    pos = mi.Point3f(*(float(p) + float(o) for p, o in zip(bs.position_m, offset_m)))
    if bs.look_at_m is not None:
        tgt = mi.Point3f(*(float(p) + float(o) for p, o in zip(bs.look_at_m, offset_m)))
        return Transmitter(name, position=pos, look_at=tgt, power_dbm=0.0)
    ori = np.radians(bs.orientation_deg if bs.orientation_deg is not None else (0.0, 0.0, 0.0))
    return Transmitter(name, position=pos, orientation=mi.Point3f(*[float(v) for v in ori]), power_dbm=0.0)


def trace_bs_window(scene, bs: BaseStation, *, size_m: tuple[float, float], cell_size: float, settings: RTSettings,
                    seed: int, offset_m=(0.0, 0.0, 0.0), samples: int | None = None) -> tuple[int, int, np.ndarray]:
    """``(iy0, ix0, raw)``: one BS traced over its own window (:func:`ctmap.twin.sites.window_cells`:
    the cells within ``bs.trace_radius_m``, or the whole ``size_m`` area without a radius), with the
    radio-map solver's centre and size set to that window. ``raw`` is ``[wy, wx]`` linear path gain
    (0 = no ray), cell ``(iy0, ix0)`` of the area at its origin.

    ``offset_m`` converts local coordinates into scene coordinates (scene = local + offset).
    The transmitter is added, traced with transmit power 0 dBm (path gain does not depend on
    power) and removed again, so the scene is left as it was.
    """
    import drjit as dr  # lazy: Dr.Jit, Mitsuba and Sionna RT are heavy
    import mitsuba as mi
    from sionna.rt import RadioMapSolver

    if settings.threads:
        dr.set_thread_count(int(settings.threads))
    ny, nx = int(round(size_m[1] / cell_size)), int(round(size_m[0] / cell_size))
    iy0, ix0, wy, wx = window_cells(bs, nx, ny, cell_size)
    w, h = wx * cell_size, wy * cell_size
    cx, cy = ix0 * cell_size + w / 2, iy0 * cell_size + h / 2
    for name in list(scene.transmitters):
        scene.remove(name)
    scene.add(_transmitter(bs, offset_m))
    try:
        rm = RadioMapSolver()(
            scene,
            center=mi.Point3f(cx + offset_m[0], cy + offset_m[1], settings.rx_height_m + offset_m[2]),
            orientation=mi.Point3f(0, 0, 0), size=mi.Point2f(w, h), cell_size=mi.Point2f(cell_size, cell_size),
            samples_per_tx=int(samples or settings.samples_per_tx), max_depth=settings.max_depth,
            los=True, specular_reflection=settings.specular_reflection,
            diffuse_reflection=settings.diffuse_reflection, refraction=settings.refraction,
            diffraction=settings.diffraction, edge_diffraction=settings.edge_diffraction, seed=int(seed),
        )
        pg = np.asarray(rm.path_gain.numpy(), dtype=np.float64)[0]
    finally:
        scene.remove("tx")
    if pg.shape != (wy, wx):
        raise RuntimeError(f"radio map shape {pg.shape} does not match the window {(wy, wx)}")
    return iy0, ix0, pg


def paste(window: tuple[int, int, np.ndarray], ny: int, nx: int, out: np.ndarray | None = None) -> np.ndarray:
    """A BS's window ``(iy0, ix0, raw)`` on the whole ``[ny, nx]`` area, 0 (no ray) outside it."""
    iy0, ix0, a = window
    out = np.zeros((ny, nx)) if out is None else out
    out[iy0:iy0 + a.shape[0], ix0:ix0 + a.shape[1]] = a
    return out


def trace_bs(scene, bs: BaseStation, *, size_m: tuple[float, float], cell_size: float, settings: RTSettings,
             seed: int, offset_m=(0.0, 0.0, 0.0), samples: int | None = None) -> np.ndarray:
    """Raw traced path gain ``[ny, nx]`` (linear, 0 = no ray) of one BS over the area: its window
    (:func:`trace_bs_window`; the whole area when it has no trace radius), 0 outside it."""
    ny, nx = int(round(size_m[1] / cell_size)), int(round(size_m[0] / cell_size))
    return paste(trace_bs_window(scene, bs, size_m=size_m, cell_size=cell_size, settings=settings, seed=seed,
                                 offset_m=offset_m, samples=samples), ny, nx)


def local_mean(raw: np.ndarray, walkable: np.ndarray, radius: int) -> np.ndarray:
    """Local-area mean of linear path gain over walkable cells in a (2r+1)^2 window (see module doc).

    ``raw`` is ``[ny, nx]`` or ``[n, ny, nx]``; non-walkable cells get 0. ``radius = 0`` returns
    the raw values on walkable cells.
    """
    raw = np.asarray(raw, dtype=np.float64)
    if raw.ndim == 3:
        return np.stack([local_mean(r, walkable, radius) for r in raw])
    w = walkable.astype(np.float64)
    if radius <= 0:
        return np.where(walkable, raw, 0.0)
    from scipy import ndimage  # lazy: scipy.ndimage costs about 0.6 s at import; `import ctmap` stays cheap

    k = 2 * radius + 1
    num = ndimage.uniform_filter(raw * w, k, mode="constant")
    den = ndimage.uniform_filter(w, k, mode="constant")
    out = np.where(walkable & (den > 0), num / np.maximum(den, 1e-12), 0.0)
    return np.where(out > 1e-30, out, 0.0)  # filter round-off: exact zeros where no ray is in the window


def post_process(raw: np.ndarray, walkable: np.ndarray, radii=(2, 4, 8, 16), min_hits: int = 32,
                 *, return_radius: bool = False):
    """Adaptive local-area mean (module doc): per walkable cell the smallest window in ``radii``
    holding ``min_hits`` ray-hit walkable cells, else the largest. ``raw``: ``[ny, nx]`` or
    ``[n, ny, nx]`` linear path gain; returns the same shape (0 off the walkable cells), and with
    ``return_radius`` also the half-width used per cell (int8, -1 off the walkable cells)."""
    raw = np.asarray(raw, dtype=np.float64)
    if raw.ndim == 3:
        res = [post_process(r, walkable, radii, min_hits, return_radius=True) for r in raw]
        out = np.stack([a for a, _ in res])
        return (out, np.stack([b for _, b in res])) if return_radius else out
    used = np.where(walkable, 0, -1).astype(np.int8)
    if not radii:
        out = np.where(walkable, raw, 0.0)
        return (out, used) if return_radius else out
    from scipy import ndimage  # lazy: as in local_mean

    hit = ((raw > 0) & walkable).astype(np.float64)
    out = np.zeros_like(raw)
    todo = walkable.copy()
    for k, r in enumerate(radii):
        m = local_mean(raw, walkable, r)
        if k == len(radii) - 1:
            sel = todo
        else:
            n = ndimage.uniform_filter(hit, 2 * r + 1, mode="constant") * (2 * r + 1) ** 2
            sel = todo & (n >= min_hits - 0.5)
        out[sel] = m[sel]
        used[sel] = r
        todo &= ~sel
    return (out, used) if return_radius else out


def post_process_stack(raw: np.ndarray, walkable: np.ndarray, radii=(2, 4, 8, 16), min_hits: int = 32, *,
                       bss: list[BaseStation] | None = None, cell_size: float = 1.0, return_radius: bool = False):
    """:func:`post_process` of ``raw [n, ny, nx]``, each windowed BS (``trace_radius_m``) on its window
    grown by twice the widest smoothing radius only: outside that crop its layer is 0 (no ray within
    any averaging window) and inside it every cell sees the same neighbourhood as on the whole area,
    so the result equals the whole-area one (to float round-off; cells beyond the widest window from
    the traced cells are exact zeros) at a fraction of the cost."""
    raw = np.asarray(raw, dtype=np.float64)
    n, ny, nx = raw.shape
    if bss is None or all(b.trace_radius_m is None for b in bss):
        return post_process(raw, walkable, radii, min_hits, return_radius=return_radius)
    pad = 2 * max(radii, default=0) + 1
    out = np.zeros_like(raw)
    used = np.where(walkable, 0, -1).astype(np.int8)[None].repeat(n, axis=0) if return_radius else None
    for k, b in enumerate(bss):
        iy0, ix0, wy, wx = window_cells(b, nx, ny, cell_size)
        if b.trace_radius_m is None:
            y0, x0, y1, x1 = 0, 0, ny, nx
        else:
            y0, x0, y1, x1 = max(0, iy0 - pad), max(0, ix0 - pad), min(ny, iy0 + wy + pad), min(nx, ix0 + wx + pad)
        o, u = post_process(raw[k, y0:y1, x0:x1], walkable[y0:y1, x0:x1], radii, min_hits, return_radius=True)
        if b.trace_radius_m is not None:  # beyond the widest window from the traced cells no ray can reach:
            r = max(radii, default=0)     # exact zeros there, not the filter's running-sum round-off
            keep = np.zeros(o.shape, bool)
            keep[max(0, iy0 - r - y0):iy0 + wy + r - y0, max(0, ix0 - r - x0):ix0 + wx + r - x0] = True
            o[~keep] = 0.0
        out[k, y0:y1, x0:x1] = o
        if used is not None:
            used[k, y0:y1, x0:x1] = u
            if radii and b.trace_radius_m is not None:  # outside the crop: the widest window, as post_process
                m = np.ones((ny, nx), bool)
                m[y0:y1, x0:x1] = False
                used[k][m & walkable] = radii[-1]
    return (out, used) if return_radius else out


def noise_stats(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> dict:
    """Differences in dB between two path-gain maps over ``mask`` cells where both are > 0."""
    m = mask & (a > 0) & (b > 0)
    if not m.any():
        return {"cells": 0}
    d = 10 * np.log10(a[m] / b[m])
    ad = np.abs(d)
    return {"cells": int(m.sum()), "mean_abs_db": float(ad.mean()), "median_abs_db": float(np.median(ad)),
            "p90_abs_db": float(np.percentile(ad, 90)), "rms_db": float(np.sqrt((d ** 2).mean())),
            "bias_db": float(d.mean())}


def coverage_share(pg: np.ndarray, walkable: np.ndarray) -> float:
    """Share of walkable cells where at least one layer of ``pg`` ``[n, ny, nx]`` is > 0."""
    cov = (pg > 0).any(axis=0) if pg.ndim == 3 else pg > 0
    return float((cov & walkable).sum() / max(1, walkable.sum()))


def convergence_report(raw: np.ndarray, walkable: np.ndarray, settings: RTSettings, dense_raw: np.ndarray | None,
                       bs_index: int, power_mw: np.ndarray | None = None, post_used=None) -> dict:
    """The twin's convergence report (coverage and noise against a denser run), for the manifest.

    - ``coverage_raw``: walkable cells crossed by at least one traced ray (any BS; goal >= 0.95);
    - ``coverage``: walkable cells with a signal after post-processing;
    - ``noise``: dB differences of the sampled BS between this run and a run with
      ``convergence_factor`` times more rays (another seed), both post-processed the same way,
      over all walkable cells where both have signal; ``noise_served``: the same over the cells
      that BS serves (best server by RSS, the cells where its layer sets the twin's signal S);
      ``noise_raw``: before post-processing. Goal: ``noise.mean_abs_db`` <= 3 dB.

    ``post_used``: ``post_process(raw, ..., return_radius=True)`` when the caller has it already.
    """
    post, used = post_used if post_used is not None else post_process(
        raw, walkable, settings.smoothing_radii, settings.smoothing_min_hits, return_radius=True)
    nw = max(1, int(walkable.sum()))
    windows = {f"{2 * r + 1}x{2 * r + 1}": float(((used == r) & walkable).sum() / (nw * len(raw)))
               for r in settings.smoothing_radii}
    rep = {"coverage_raw": coverage_share(raw, walkable), "coverage": coverage_share(post, walkable),
           "window_share": windows,
           "coverage_goal": 0.95, "noise_goal_mean_abs_db": 3.0,
           "post_processing": f"adaptive local mean of linear path gain over walkable cells, windows "
                              f"{[2 * r + 1 for r in settings.smoothing_radii]} cells, the smallest with >= "
                              f"{settings.smoothing_min_hits} ray-hit cells; no value beyond the largest window"}
    if dense_raw is not None:
        dpost = post_process(dense_raw, walkable, settings.smoothing_radii, settings.smoothing_min_hits)
        rep["noise"] = noise_stats(post[bs_index], dpost, walkable)
        p = np.ones(len(raw)) if power_mw is None else np.asarray(power_mw, float)
        served = walkable & ((post * p[:, None, None]).argmax(axis=0) == bs_index)
        rep["noise_served"] = noise_stats(post[bs_index], dpost, served)
        rep["noise_raw"] = noise_stats(np.where(walkable, raw[bs_index], 0), np.where(walkable, dense_raw, 0), walkable)
        rep["noise_sample"] = {"bs_index": bs_index, "rays": settings.samples_per_tx * settings.convergence_factor,
                               "seed": settings.seed + 1000}
        rep["meets_goals"] = bool(rep["coverage_raw"] >= 0.95 and rep["noise"].get("mean_abs_db", 99) <= 3.0)
    return rep


def trace_all(scene, bss: list[BaseStation], *, size_m, cell_size, settings: RTSettings, offset_m=(0, 0, 0),
              progress=None, only: list[int] | None = None) -> tuple[np.ndarray, dict]:
    """Trace every BS (or those in ``only``); return raw ``[n, ny, nx]`` and seconds per BS name."""
    w, h = size_m
    ny, nx = int(round(h / cell_size)), int(round(w / cell_size))
    idx = list(range(len(bss))) if only is None else list(only)
    out = np.zeros((len(idx), ny, nx))
    times = {}
    for k, i in enumerate(idx):
        t = time.perf_counter()
        out[k] = trace_bs(scene, bss[i], size_m=size_m, cell_size=cell_size, settings=settings,
                          seed=settings.seed + i, offset_m=offset_m)
        times[bss[i].name] = time.perf_counter() - t
        if progress:
            progress(f"traced {bss[i].name} ({k + 1}/{len(idx)}): {settings.samples_per_tx:.1e} rays in "
                     f"{times[bss[i].name]:.1f} s")
    return out, times
