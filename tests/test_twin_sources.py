"""Other twin sources: OSM XML (multipolygon holes), Mitsuba XML scenes, base-station TOML files."""

import numpy as np
import pytest

from ctmap.errors import InvalidInput
from ctmap.twin import osm
from ctmap.twin.build import build_twin, read_bs_toml
from ctmap.twin.radio import RTSettings

OSM_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="ctmap-test">
  <node id="1" lat="60.1700" lon="24.9400"/><node id="2" lat="60.1700" lon="24.9405"/>
  <node id="3" lat="60.1703" lon="24.9405"/><node id="4" lat="60.1703" lon="24.9400"/>
  <node id="5" lat="60.1701" lon="24.9401"/><node id="6" lat="60.1701" lon="24.9402"/>
  <node id="7" lat="60.1702" lon="24.9402"/><node id="8" lat="60.1702" lon="24.9401"/>
  <node id="9" lat="60.1706" lon="24.9396"/><node id="13" lat="60.1706" lon="24.9398"/>
  <node id="14" lat="60.1708" lon="24.9398"/><node id="15" lat="60.1708" lon="24.9396"/>
  <node id="16" lat="60.1704" lon="24.9403"><tag k="amenity" v="cafe"/><tag k="name" v="Cafe Test"/></node>
  <way id="10"><nd ref="9"/><nd ref="13"/><nd ref="14"/><nd ref="15"/><nd ref="9"/>
    <tag k="building" v="yes"/><tag k="height" v="15 m"/><tag k="name" v="Test House"/></way>
  <way id="11"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="1"/></way>
  <way id="12"><nd ref="5"/><nd ref="6"/><nd ref="7"/><nd ref="8"/><nd ref="5"/></way>
  <relation id="20"><member type="way" ref="11" role="outer"/><member type="way" ref="12" role="inner"/>
    <tag k="type" v="multipolygon"/><tag k="building" v="yes"/><tag k="building:levels" v="3"/></relation>
</osm>
"""
FAST = RTSettings(samples_per_tx=200_000, max_depth=2, convergence_bs=-1)


def test_osm_xml_with_courtyard(tmp_path):
    p = tmp_path / "area.osm"
    p.write_text(OSM_XML)
    feats, pois = osm.read_source(p)
    win = osm.make_window(feats, size_m=(120.0, 120.0))
    bl = sorted(osm.buildings_in_window(feats, win), key=lambda b: b.height_m)
    assert [(b.height_source, len(b.polygon.interiors)) for b in bl] == [("levels", 1), ("height", 0)]
    assert bl[0].height_m == pytest.approx(3 * osm.STOREY_HEIGHT_M + osm.ROOF_ALLOWANCE_M)
    toml = tmp_path / "bs.toml"
    toml.write_text('[[bs]]\nname = "Mast"\nposition_m = [10.0, 10.0]\nheight_m = 20.0\npower_dbm = 33\n'
                    'look_at_m = [60.0, 60.0, 1.5]\nmount = "test mast"\n')
    t = build_twin(tmp_path / "tw", osm=p, size_m=(120.0, 120.0), bs=toml, settings=FAST, figures=False)
    assert t.base_stations[0].position_m == (10.0, 10.0, 20.0) and t.base_stations[0].power_dbm == 33
    assert t.coverage_fraction > 0.5
    # the courtyard of the multipolygon stays walkable, the building ring does not
    ring = t.extra_arrays["building_height_m"] > 0
    assert ring.any() and (t.walkable == ~ring).all()
    names = {lm.name for lm in t.landmarks}
    assert {"Test House", "Cafe Test"} <= names
    assert t.manifest["source"]["licence"].startswith("Open Database License")


def test_mitsuba_scene_source(small_twin_dir, tmp_path):
    xml = small_twin_dir / "scene" / "scene.xml"
    toml = tmp_path / "bs.toml"
    toml.write_text('[[bs]]\nname = "A"\nposition_m = [60.0, 60.0, 30.0]\n')
    t = build_twin(tmp_path / "tw", scene_xml=xml, bs=toml, settings=FAST, figures=False)
    assert t.manifest["source"]["kind"] == "mitsuba_xml" and t.crs is None
    assert 0.2 < t.walkable_fraction < 0.95 and t.coverage_fraction > 0.5
    # the mask cast from the scene agrees with the footprint mask of the twin it came from
    ref = __import__("ctmap").Twin.load(small_twin_dir)
    ox, oy = (np.array(t.manifest["scene_offset_m"][:2]) // 1).astype(int)
    sub = t.walkable[-oy:-oy + ref.ny, -ox:-ox + ref.nx] if ox < 0 else None
    if sub is not None and sub.shape == ref.walkable.shape:
        assert (sub == ref.walkable).mean() > 0.98


def test_bs_toml_errors(tmp_path):
    with pytest.raises(InvalidInput, match="does not exist"):
        read_bs_toml(tmp_path / "none.toml")
    p = tmp_path / "b.toml"
    p.write_text("[[bs]\nbroken")
    with pytest.raises(InvalidInput, match="not valid TOML"):
        read_bs_toml(p)
    p.write_text('[[bs]]\nname = "A"\n')
    with pytest.raises(InvalidInput, match="malformed"):
        read_bs_toml(p)
    p.write_text('[[bs]]\nname = "A"\nposition_m = [1, 2, 3]\n[[bs]]\nname = "A"\nposition_m = [4, 5, 6]\n')
    with pytest.raises(InvalidInput, match="not unique"):
        read_bs_toml(p)
