"""Re-tracing for live updates: the twin's Sionna scene with its obstacles, and per-BS re-tracing.

Owns how a live update reaches the ray tracer: the base scene of a twin (:func:`scene_xml_path`),
its ray settings (:func:`rt_settings`), the scene object of an obstacle (:func:`obstacle_object`), the
scene with every obstacle of the twin (:func:`load_scene`) and the re-tracing of some BS into a new
version's layers (:func:`retrace_bs`: same seeds and post-processing as a full build, so a layer
equals a rebuild's). The cache of a loaded scene belongs to :class:`ctmap.twin.live.LiveTwin`.
Sionna RT is imported only when a scene is built (it is heavy).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from ..errors import InvalidEvent
from . import radio
from .mesh import extrude, write_ply
from .model import Twin
from .scene import WALL_THICKNESS_M, load


def rt_settings(twin: Twin) -> radio.RTSettings:
    """The ray-tracing settings the twin was built with (its manifest's ``raytracing``)."""
    return radio.RTSettings.from_dict(twin.manifest.get("raytracing", {}))


def scene_xml_path(twin: Twin) -> str:
    """The base scene (without obstacles) of the twin: DIR/scene/scene.xml or the bundled scene."""
    if twin.path is not None and (Path(twin.path) / "scene" / "scene.xml").is_file():
        return str(Path(twin.path) / "scene" / "scene.xml")
    src = twin.manifest.get("source", {})
    if src.get("kind") == "sionna_scene":
        import sionna.rt.scene as srs  # lazy: pulls Sionna RT

        return getattr(srs, src["name"])
    if src.get("kind") == "mitsuba_xml" and Path(src["file"]).is_file():
        return src["file"]
    raise InvalidEvent("this twin has no ray-tracing scene on disk (scene/scene.xml); rebuild it to allow re-tracing")


def obstacle_object(ob: dict, tmpdir: Path):
    """The Sionna scene object (``obs-NAME``, ITU material) of an obstacle record; its PLY goes to ``tmpdir``."""
    from sionna.rt import ITURadioMaterial, SceneObject  # lazy: pulls Sionna RT

    v, f = extrude(Polygon(ob["polygon_m"]), float(ob["height_m"]), float(ob.get("z0_m", 0.0)))
    path = Path(tmpdir) / f"obs-{ob['name']}.ply"
    write_ply(path, v, f)
    mat = ITURadioMaterial(f"obsmat-{ob['name']}", ob["material"], thickness=WALL_THICKNESS_M)
    return SceneObject(fname=str(path), name=f"obs-{ob['name']}", radio_material=mat)


def load_scene(twin: Twin):
    """``(scene, tmpdir)``: the twin's Sionna scene with its arrays and every obstacle of the twin, and
    the temporary directory that holds the obstacles' meshes (later obstacles go there too)."""
    sc = load(scene_xml_path(twin), twin.frequency_hz)
    radio.configure_arrays(sc)
    tmpdir = Path(tempfile.mkdtemp(prefix="ctmap-obs-"))
    obs = twin.manifest.get("obstacles", [])
    if obs:
        sc.edit(add=[obstacle_object(o, tmpdir) for o in obs])
    return sc, tmpdir


def retrace_bs(twin: Twin, new: Twin, scene, indices: list[int], walkable: np.ndarray) -> tuple[dict, float]:
    """Re-trace BS ``indices`` of ``new`` on ``scene`` (the area and settings of ``twin``); write their
    post-processed path gains (and raw ray hits) into ``new``'s arrays, which must be its own copies.

    Returns ``({bs name: trace seconds}, post-processing seconds)``."""
    s = rt_settings(twin)
    off = tuple(twin.manifest.get("scene_offset_m", (0.0, 0.0, 0.0)))
    W, H = twin.nx * twin.cell_size, twin.ny * twin.cell_size
    times, raws = {}, {}
    for i in indices:
        t = time.perf_counter()
        raws[i] = radio.trace_bs(scene, new.base_stations[i], size_m=(W, H), cell_size=twin.cell_size, settings=s,
                                 seed=s.seed + i, offset_m=off)
        times[new.base_stations[i].name] = time.perf_counter() - t
    t = time.perf_counter()
    hit = new.extra_arrays.get("ray_hit")
    for i, raw in raws.items():
        new.path_gain[i] = radio.post_process(raw, walkable, s.smoothing_radii, s.smoothing_min_hits).astype(np.float32)
        if hit is not None:
            hit[i] = raw > 0
    return times, time.perf_counter() - t
