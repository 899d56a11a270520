"""The generated Mitsuba scene: building meshes, ground, ITU radio materials; loading into Sionna RT.

Layout of ``DIR/scene/``::

    scene.xml                 Mitsuba 3 scene (bsdfs of type ``itu-radio-material``)
    meshes/buildings.ply      all extruded footprints, one closed prism each (material: buildings)
    meshes/ground.ply         a 0.1 m slab under the whole area (material: ground), top face at z = 0
    meshes/obs-<name>.ply     obstacles added by live updates (their own material each)

Materials are ITU-R P.2040 types from Sionna's table; every type is defined only over frequency
ranges, so :func:`check_material_frequency` refuses a frequency outside them with a clear error.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidInput
from .mesh import box_mesh, extrude, merge, write_ply

DEFAULT_BUILDING_MATERIAL = "concrete"
DEFAULT_GROUND_MATERIAL = "medium_dry_ground"
WALL_THICKNESS_M = 0.2  # thickness of building walls seen by the ITU slab model
GROUND_THICKNESS_M = 1.0


def itu_ranges(material: str) -> list[tuple[float, float]]:
    """Frequency ranges (Hz) over which the ITU material ``material`` is defined."""
    from .._llvm import require_llvm

    require_llvm()
    from sionna.rt.radio_materials.itu import ITU_MATERIALS_PROPERTIES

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
    from shapely.geometry import Polygon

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
    from .._llvm import require_llvm

    require_llvm()
    for mat in scene_materials(xml_path):
        check_material_frequency(mat, frequency_hz)
    from sionna.rt import load_scene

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
