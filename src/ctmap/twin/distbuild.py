"""The build's ray tracing as Dask tasks: one task per base station, resumable, on any Dask cluster.

:func:`trace_on_dask` is :func:`ctmap.twin.radio.trace_all` on a cluster: each base station is one task
that a worker runs with the Sionna scene it loaded once (cached per scene file), with the same seed and
one Dr.Jit thread per worker (bitwise deterministic, so the arrays equal a serial build's). Each
finished task writes its raw path-gain array atomically into the build's work directory under a name
that hashes everything the result depends on (the scene files, the BS, the ray-tracing settings, the
window and the seed), so a build that is killed (Ctrl-C, ``kill -9`` of the client or of a worker) and
started again with the same arguments traces only what is missing, and says how many tasks it reused.
A task on a worker that dies is retried on the others (Dask re-runs lost tasks; ``retries`` covers
errors). Workers must see the work directory (a local cluster does; on other machines, a shared
file system).
"""

from __future__ import annotations

import hashlib
import io
import json
import time
from pathlib import Path

import numpy as np

from ..cluster import dask_client
from ..fileio import write_atomic
from . import radio
from . import scene as scenemod
from .model import BaseStation
from .sites import window_cells

_WORKER_SCENES: dict = {}  # on each worker: (scene xml, frequency) -> the loaded, configured Sionna scene


def scene_digest(scene_dir) -> str:
    """Hash of every file of a written scene (XML and meshes)."""
    h = hashlib.blake2b(digest_size=16)
    for p in sorted(Path(scene_dir).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(scene_dir)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def task_key(digest: str, bs: BaseStation, i: int, size_m, cell_size: float, settings, offset_m) -> str:
    """The name of one BS's result: a hash of everything the traced array depends on."""
    spec = {"scene": digest, "bs": bs.to_dict(), "seed": settings.seed + i, "size_m": list(map(float, size_m)),
            "cell_size": float(cell_size), "settings": settings.to_dict(), "offset_m": list(map(float, offset_m))}
    spec["bs"].pop("power_dbm", None)  # path gain does not depend on the power
    spec["bs"].pop("enabled", None)
    return hashlib.blake2b(json.dumps(spec, sort_keys=True).encode(), digest_size=12).hexdigest()


def trace_task(xml: str, frequency_hz: float, bs: dict, i: int, size_m, cell_size: float, settings: dict,
               offset_m, out: str) -> dict:
    """Run on a worker: trace BS ``i`` and write its raw array to ``out`` atomically (the BS's window
    only, :func:`ctmap.twin.radio.trace_bs_window`: a file grows with the BS's range, not the area)."""
    key = (xml, float(frequency_hz))
    if key not in _WORKER_SCENES:
        _WORKER_SCENES.clear()
        sc = scenemod.load(xml, frequency_hz)
        radio.configure_arrays(sc)
        _WORKER_SCENES[key] = sc
    st = radio.RTSettings.from_dict(settings)
    t = time.perf_counter()
    _, _, raw = radio.trace_bs_window(_WORKER_SCENES[key], BaseStation.from_dict(bs), size_m=tuple(size_m),
                                      cell_size=cell_size, settings=st, seed=st.seed + i, offset_m=tuple(offset_m))
    buf = io.BytesIO()
    np.save(buf, raw)
    write_atomic(out, buf.getvalue())
    return {"seconds": time.perf_counter() - t, "path": out}


def trace_on_dask(xml, frequency_hz: float, bss: list[BaseStation], *, size_m, cell_size: float, settings,
                  offset_m, work, workers: int | None = None, scheduler: str | None = None,
                  progress=None) -> tuple[np.ndarray, dict, dict]:
    """Trace every BS as a Dask task; returns ``(raw [n, ny, nx], seconds per BS, facts)`` with
    ``facts = {"tasks", "reused", "traced", "dashboard"}``. Results of earlier runs in ``work`` are reused."""
    tasks = Path(work) / "tasks"
    tasks.mkdir(parents=True, exist_ok=True)
    digest = scene_digest(Path(xml).parent)
    paths = [tasks / f"bs{i:03d}-{task_key(digest, b, i, size_m, cell_size, settings, offset_m)}.npy"
             for i, b in enumerate(bss)]
    todo = [i for i, p in enumerate(paths) if not _readable(p)]
    reused = len(bss) - len(todo)
    times: dict = {}
    facts = {"tasks": len(bss), "reused": reused, "traced": len(todo), "dashboard": None}
    if progress:
        progress(f"ray tracing on Dask: {len(bss)} tasks (one per BS), {reused} reused from {tasks}")
    if todo:
        t0 = time.perf_counter()
        with dask_client(workers, scheduler, progress) as client:
            from distributed import as_completed

            facts["dashboard"] = client.dashboard_link
            futs = {client.submit(trace_task, str(xml), frequency_hz, bss[i].to_dict(), i, list(size_m), cell_size,
                                  settings.to_dict(), list(offset_m), str(paths[i]), pure=False, retries=2): i
                    for i in todo}
            for k, fut in enumerate(as_completed(futs), start=1):
                i = futs[fut]
                times[bss[i].name] = fut.result()["seconds"]
                if progress:
                    el = time.perf_counter() - t0
                    progress(f"traced {bss[i].name} ({k}/{len(todo)} tasks, {reused} reused): "
                             f"{times[bss[i].name]:.1f} s; ETA {el / k * (len(todo) - k):.0f} s")
    ny, nx = int(round(size_m[1] / cell_size)), int(round(size_m[0] / cell_size))
    raw = np.zeros((len(bss), ny, nx))
    for i, (b, p) in enumerate(zip(bss, paths)):
        iy0, ix0, _, _ = window_cells(b, nx, ny, cell_size)
        radio.paste((iy0, ix0, np.load(p)), ny, nx, out=raw[i])
    return raw, times, facts


def _readable(path: Path) -> bool:
    if not path.is_file():
        return False
    try:
        np.load(path, mmap_mode="r")
        return True
    except (OSError, ValueError):
        return False
