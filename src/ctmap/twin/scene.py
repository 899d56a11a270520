"""The generated Mitsuba scene: building meshes, ground, ITU radio materials; loading into Sionna RT.

Layout of ``DIR/scene/``::

    scene.xml                 Mitsuba 3 scene (bsdfs of type ``itu-radio-material``)
    meshes/buildings.ply      all extruded footprints, one closed prism each (material: buildings)
    meshes/ground.ply         a 0.1 m slab under the whole area (material: ground), top face at z = 0
    meshes/obs-<name>.ply     obstacles added by live updates (their own material each)

Materials are ITU-R P.2040 types from Sionna's table; every type is defined only over frequency
ranges, so :func:`check_material_frequency` refuses a frequency outside them with a clear error.

Scenes given as sources (a Mitsuba XML file or a scene bundled with Sionna RT, :func:`scene_source`)
are read here too: their ground level (:func:`ground_level`) and the height map of what stands on the
ground (:func:`scene_heights`), both by casting rays straight down. Sionna RT, Mitsuba and Dr.Jit are
imported only when a scene is used (they are heavy).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from .._llvm import require_llvm
from ..errors import InvalidInput
from ..raster import cell_centres
from .mesh import box_mesh, extrude, merge, write_ply

DEFAULT_BUILDING_MATERIAL = "concrete"
DEFAULT_GROUND_MATERIAL = "medium_dry_ground"
WALL_THICKNESS_M = 0.2  # thickness of building walls seen by the ITU slab model
GROUND_THICKNESS_M = 1.0


def itu_ranges(material: str) -> list[tuple[float, float]]:
    """Frequency ranges (Hz) over which the ITU material ``material`` is defined."""
    require_llvm()
    from sionna.rt.radio_materials.itu import ITU_MATERIALS_PROPERTIES  # lazy: pulls Sionna RT

    if material not in ITU_MATERIALS_PROPERTIES:
        known = ", ".join(sorted(ITU_MATERIALS_PROPERTIES))
        raise InvalidInput(f"unknown ITU material '{material}'; known: {known}")
    return [(lo * 1e9, hi * 1e9) for lo, hi in ITU_MATERIALS_PROPERTIES[material]]


def check_material_frequency(material: str, frequency_hz: float) -> None:
    """Raise :class:`InvalidInput` when ``material`` is not defined at ``frequency_hz``."""
    ranges = itu_ranges(material)
    if not any(lo <= frequency_hz <= hi for lo, hi in ranges):
        txt = ", ".join(f"{lo / 1e9:g}-{hi / 1e9:g} GHz" for lo, hi in ranges)
        raise InvalidInput(
            f"material '{material}' is only defined at {txt}; {frequency_hz / 1e9:g} GHz is outside. Choose a "
            f"frequency in range or another material (--building-material / --ground-material)"
        )


@dataclass
class Obstacle:
    """An added obstacle: an extruded polygon (local metres) with height and ITU material."""

    name: str
    polygon_m: list[tuple[float, float]]
    height_m: float
    material: str = "metal"
    z0_m: float = 0.0

    def to_dict(self) -> dict:
        return {"name": self.name, "polygon_m": [[float(x), float(y)] for x, y in self.polygon_m],
                "height_m": float(self.height_m), "material": self.material, "z0_m": float(self.z0_m)}

    @classmethod
    def from_dict(cls, d: dict) -> "Obstacle":
        return cls(d["name"], [tuple(p) for p in d["polygon_m"]], float(d["height_m"]), d.get("material", "metal"),
                   float(d.get("z0_m", 0.0)))


def _bsdf(parent, ident: str, itu_type: str, thickness: float) -> None:
    b = ET.SubElement(parent, "bsdf", type="itu-radio-material", id=ident)
    ET.SubElement(b, "string", name="type", value=itu_type)
    ET.SubElement(b, "float", name="thickness", value=f"{thickness:g}")


def _shape(parent, ident: str, filename: str, bsdf: str) -> None:
    s = ET.SubElement(parent, "shape", type="ply", id=ident)
    ET.SubElement(s, "string", name="filename", value=filename)
    ET.SubElement(s, "boolean", name="face_normals", value="true")
    ET.SubElement(s, "ref", id=bsdf, name="bsdf")


def write_scene(scene_dir, buildings, extent_m: tuple[float, float, float, float], *,
                building_material: str = DEFAULT_BUILDING_MATERIAL, ground_material: str = DEFAULT_GROUND_MATERIAL,
                obstacles: list[Obstacle] | None = None) -> Path:
    """Write meshes and ``scene.xml`` into ``scene_dir``; return the XML path.

    ``buildings``: :class:`ctmap.twin.osm.Building` records (local frame); ``extent_m``: the
    ground slab's (xmin, ymin, xmax, ymax) in metres.
    """
    scene_dir = Path(scene_dir)
    (scene_dir / "meshes").mkdir(parents=True, exist_ok=True)
    root = ET.Element("scene", version="2.1.0")
    _bsdf(root, "mat-buildings-material", building_material, WALL_THICKNESS_M)
    _bsdf(root, "mat-ground-material", ground_material, GROUND_THICKNESS_M)
    if buildings:
        v, f = merge([extrude(b.polygon, b.height_m) for b in buildings])
        write_ply(scene_dir / "meshes" / "buildings.ply", v, f)
        _shape(root, "buildings", "meshes/buildings.ply", "mat-buildings-material")
    x0, y0, x1, y1 = extent_m
    v, f = box_mesh(x0, y0, x1, y1, -0.1, 0.0)
    write_ply(scene_dir / "meshes" / "ground.ply", v, f)
    _shape(root, "ground", "meshes/ground.ply", "mat-ground-material")
    for ob in obstacles or []:
        add_obstacle_xml(root, scene_dir, ob)
    ET.indent(root)
    path = scene_dir / "scene.xml"
    path.write_text(ET.tostring(root, encoding="unicode") + "\n")
    return path


def add_obstacle_xml(root, scene_dir: Path, ob: Obstacle) -> None:
    """Write an obstacle's mesh and add its bsdf and shape to an XML tree."""
    v, f = extrude(Polygon(ob.polygon_m), ob.height_m, ob.z0_m)
    write_ply(Path(scene_dir) / "meshes" / f"obs-{ob.name}.ply", v, f)
    _bsdf(root, f"mat-obs-{ob.name}-material", ob.material, WALL_THICKNESS_M)
    _shape(root, f"obs-{ob.name}", f"meshes/obs-{ob.name}.ply", f"mat-obs-{ob.name}-material")


def scene_materials(xml_path) -> list[str]:
    """ITU material types used by a Mitsuba XML scene (``itu-radio-material`` bsdfs only)."""
    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError) as e:
        raise InvalidInput(f"cannot parse scene XML '{xml_path}' ({e})") from None
    out = []
    for b in root.iter("bsdf"):
        if b.get("type") == "itu-radio-material":
            for s in b.iter("string"):
                if s.get("name") == "type":
                    out.append(s.get("value"))
    return sorted(set(out))


def load(xml_path, frequency_hz: float, *, merge_shapes: bool = False):
    """Load a Mitsuba XML scene into Sionna RT at ``frequency_hz`` (materials checked first)."""
    require_llvm()
    for mat in scene_materials(xml_path):
        check_material_frequency(mat, frequency_hz)
    from sionna.rt import load_scene  # lazy: pulls Sionna RT

    try:
        scene = load_scene(str(xml_path), merge_shapes=merge_shapes, remove_duplicate_vertices=True)
    except Exception as e:  # mitsuba raises RuntimeError with long traces
        raise InvalidInput(f"Sionna RT cannot load scene '{xml_path}': {str(e).splitlines()[0][:300]}") from None
    scene.frequency = frequency_hz
    return scene


def scene_bounds(scene) -> np.ndarray:
    """Axis-aligned bounds ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` of a loaded scene (metres)."""
    bb = scene.mi_scene.bbox()
    return np.array([[bb.min.x, bb.min.y, bb.min.z], [bb.max.x, bb.max.y, bb.max.z]], dtype=float)


def scene_source(scene_xml, sionna_scene):
    """``(xml path, source record)`` of a Mitsuba XML file or a scene bundled with Sionna RT (by name)."""
    if sionna_scene is not None:
        require_llvm()
        import sionna.rt.scene as srs  # lazy: pulls Sionna RT

        path = getattr(srs, str(sionna_scene), None)
        if not isinstance(path, str) or not path.endswith(".xml"):
            known = sorted(k for k, v in vars(srs).items() if isinstance(v, str) and v.endswith(".xml"))
            raise InvalidInput(f"unknown Sionna scene '{sionna_scene}'; known: {', '.join(known)}")
        return path, {"kind": "sionna_scene", "name": str(sionna_scene), "licence": "bundled with Sionna RT (Apache-2.0); "
                      "map data (c) OpenStreetMap contributors (ODbL)"}
    p = Path(scene_xml)
    if not p.is_file():
        raise InvalidInput(f"scene file '{scene_xml}' does not exist")
    return str(p), {"kind": "mitsuba_xml", "file": str(p), "licence": "as given by the scene's author"}


def cast_down(scene, x, y, z_top):
    """First-hit heights (metres, scene frame; -inf where none) of rays cast straight down from ``z_top``
    at points ``x``, ``y`` of a loaded scene."""
    import mitsuba as mi  # lazy: pulls Mitsuba / Dr.Jit

    o = mi.Point3f(mi.Float(x.astype(np.float32)), mi.Float(y.astype(np.float32)), mi.Float(np.full(x.size, z_top, np.float32)))
    ray = mi.Ray3f(o, mi.Vector3f(0, 0, -1))
    si = scene.mi_scene.ray_intersect(ray)
    valid = np.array(si.is_valid(), dtype=bool)
    z = np.array(si.p.z, dtype=np.float64)
    return np.where(valid, z, -np.inf)


def ground_level(scene, cx, cy, bounds) -> float:
    """Ground height of a scene: the most common first-hit height of downward rays (metres)."""
    rng = np.random.default_rng(0)
    x = rng.uniform(bounds[0, 0], bounds[1, 0], 4000)
    y = rng.uniform(bounds[0, 1], bounds[1, 1], 4000)
    z = cast_down(scene, x, y, bounds[1, 2] + 10)
    z = z[np.isfinite(z)]
    if z.size == 0:
        raise InvalidInput("the scene has no ground surface under its extent")
    vals, counts = np.unique(np.round(z, 1), return_counts=True)
    return float(vals[np.argmax(counts)])


def scene_heights(scene, nx, ny, cell, offset, bounds) -> np.ndarray:
    """Height above ground of the first surface over each cell centre (0 for ground, < 0.5 m ignored)."""
    X, Y = cell_centres(nx, ny, cell)
    z = cast_down(scene, X.ravel() + offset[0], Y.ravel() + offset[1], bounds[1, 2] + 10).reshape(ny, nx)
    hgt = np.where(np.isfinite(z), z - offset[2], 0.0)
    return np.where(hgt > 0.5, hgt, 0.0).astype(np.float32)
