"""Walkability layers (ctmap.twin.layers, ctmap.raster.supercover_lines): no move crosses a barrier,
routes keep off water, rail and barriers, pedestrian ways across them are carved out, the manifest and
``ctmap twin info`` list the layers, and twins built before the layers still load."""

import json
import shutil

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, box
from typer.testing import CliRunner

from ctmap.errors import InvalidInput, NoRoute
from ctmap.interfaces.cli import app
from ctmap.raster import rasterize_heights, supercover_lines, walkable_components
from ctmap.routing.grid import Grid
from ctmap.twin import layers
from ctmap.twin.model import Twin

runner = CliRunner()
MOVES = [(1, 0), (0, 1), (1, 1), (1, -1)]


def legal_moves(walk):
    """Every legal move (a, b) of the move rule on mask ``walk`` [ny, nx], as cell pairs (ix, iy)."""
    ny, nx = walk.shape
    for iy in range(ny):
        for ix in range(nx):
            if not walk[iy, ix]:
                continue
            for dx, dy in MOVES:
                jx, jy = ix + dx, iy + dy
                if not (0 <= jx < nx and 0 <= jy < ny) or not walk[jy, jx]:
                    continue
                if dx and dy and not (walk[iy, jx] and walk[jy, ix]):
                    continue  # a diagonal needs both side cells
                yield (ix, iy), (jx, jy)


def test_supercover_no_move_crosses_a_segment_brute_force():
    rng = np.random.default_rng(7)
    n, checked = 0, 0
    for trial in range(300):
        cell = [1.0, 0.7, 2.5][trial % 3]
        nx, ny = 9, 8
        p = rng.uniform(-1, [nx * cell + 1, ny * cell + 1], size=(2, 2))
        if trial % 4 == 1:
            p = np.round(p / cell) * cell  # on grid corners and edges
        elif trial % 4 == 2:
            p[1, trial % 2] = p[0, trial % 2]  # axis-parallel
        seg = LineString(p)
        if seg.length == 0:
            continue
        blocked = supercover_lines([seg], nx, ny, cell)
        walk = ~blocked
        for a, b in legal_moves(walk):
            move = LineString([((a[0] + 0.5) * cell, (a[1] + 0.5) * cell), ((b[0] + 0.5) * cell, (b[1] + 0.5) * cell)])
            assert not move.intersects(seg), (trial, p.tolist(), a, b)
            checked += 1
        # independent reference: exactly the cells whose closed square meets the segment (up to 1e-6 m)
        iy, ix = np.mgrid[0:ny, 0:nx]
        sq = shapely.box(ix * cell, iy * cell, (ix + 1) * cell, (iy + 1) * cell)
        ref = shapely.intersects(sq, seg)
        assert (blocked | ~ref).all(), "a cell the segment touches was missed"
        extra = blocked & ~ref
        assert all(shapely.distance(sq[j, i], seg) < 1e-6 for j, i in zip(*np.nonzero(extra)))
        n += 1
    assert n > 250 and checked > 10_000


def test_route_around_a_fence_never_crosses_it():
    rng = np.random.default_rng(3)
    nx, ny = 60, 40
    for k in range(6):
        xs = np.linspace(8, 52, 6)
        fence = LineString(np.column_stack([xs, rng.uniform(12, 28, 6)]))  # a zig-zag fence
        walk = ~supercover_lines([fence], nx, ny, 1.0)
        g = Grid(walk, cell_size=1.0)
        for s, e in [((30.5, 2.5), (30.5, 37.5)), ((10.5, 3.5), (50.5, 36.5)), ((50.5, 3.5), (9.5, 36.5))]:
            r = g.route(s, e, objective="shortest")
            path = LineString(r.path_m)
            assert not path.intersects(fence), (k, s, e)
            assert r.stats["length_m"] > np.hypot(e[0] - s[0], e[1] - s[1])  # it had to go round


def _feats(items):
    """``{role: [(geometry, tags)]}`` from (geometry, tags) pairs, classified by :func:`layers.role`."""
    out = {}
    for g, tags in items:
        r = layers.role(tags, g.geom_type)
        if r is not None:
            out.setdefault(r, []).append((g, tags))
    return out


def _crosses(walk, a, b):
    lab, _ = walkable_components(walk)
    return lab[a[1], a[0]] != 0 and lab[a[1], a[0]] == lab[b[1], b[0]]


def test_footway_bridge_over_water_is_carved_and_a_plain_footway_beside_a_fence_is_not():
    nx, ny = 80, 60
    river = Polygon([(0, 25), (80, 25), (80, 35), (0, 35)])
    bridge = LineString([(40, 10), (40, 50)])
    fence = LineString([(0, 45), (80, 45)])
    along = LineString([(5, 46.5), (75, 46.5)])  # a footway beside the fence, never across it
    base = [(river, {"natural": "water"}), (fence, {"barrier": "fence"}), (along, {"highway": "footway"})]
    m, facts = layers.layer_masks(_feats(base), nx, ny, 1.0)
    assert m["water"][25:35].all() and m["barriers"][45].all()
    assert not _crosses(~(m["water"] | m["barriers"]), (40, 5), (40, 55))
    m2, facts2 = layers.layer_masks(_feats(base + [(bridge, {"highway": "footway", "bridge": "yes"})]), nx, ny, 1.0)
    walk = ~(m2["water"] | m2["barriers"])
    assert walk[25:35, 40].all(), "the bridge's cells stay walkable"
    assert _crosses(walk, (40, 5), (40, 40)) and facts2["water"]["carved_cells"] > 0
    assert m2["barriers"][45, :38].all() and m2["barriers"][45, 42:].all()  # the bridge opens the fence only where it passes
    r = Grid(walk).route((10.5, 5.5), (70.5, 40.5), objective="shortest")
    assert not LineString(r.path_m).intersects(river.difference(box(38, 0, 42, 60)))


def test_level_crossing_and_gate_open_a_passage_and_tunnels_do_not():
    nx, ny = 60, 50
    track = LineString([(0, 25), (60, 25)])
    wall = LineString([(30, 0), (30, 50)])
    road = LineString([(10, 0), (10, 50)])
    sub = LineString([(50, 0), (50, 50)])
    base = [(track, {"railway": "rail"}), (wall, {"barrier": "wall"}),
            (sub, {"highway": "footway", "tunnel": "yes", "layer": "-1"}), (LineString([(35, 0), (35, 50)]), {"railway": "tram"}),
            (LineString([(0, 40), (60, 40)]), {"railway": "rail", "bridge": "yes"})]
    m, f = layers.layer_masks(_feats(base), nx, ny, 1.0)
    assert m["rail"][23:27].all() and not m["rail"][40].any()  # 2 m either side; a rail bridge blocks nothing below
    assert not _crosses(~m["rail"], (5, 5), (5, 45)) and not _crosses(~m["barriers"], (20, 10), (40, 10))
    m, f = layers.layer_masks(_feats(base + [(road, {"highway": "residential"}), (Point(30, 10), {"barrier": "gate"})]),
                              nx, ny, 1.0)
    assert _crosses(~m["rail"], (5, 5), (5, 45)), "the road crosses the track at grade"
    assert not m["rail"][20:30, 10].any() and m["rail"][23:27, 50].all()  # the tunnel footway opens nothing
    assert _crosses(~m["barriers"], (20, 10), (40, 10)), "the gate opens the wall"
    assert m["barriers"][30:, 30].all() and f["barriers"]["gates_on_barriers"] == 1 and f["rail"]["tracks"] == 1


def test_sea_lies_right_of_the_coastline():
    coast = LineString([(-50, 20), (150, 20)])  # heading east: land to the north (left), sea to the south
    sea = layers.sea_polygons([coast], 100, 60)
    m = layers.area_mask(sea, 100, 60, 1.0)
    assert m[:20].all() and not m[20:].any()
    m2 = layers.area_mask(layers.sea_polygons([shapely.reverse(coast)], 100, 60), 100, 60, 1.0)
    assert m2[21:].all() and not m2[:20].any()


def test_layer_names_are_checked():
    assert layers.check_layer_names(None) == layers.LAYERS
    assert layers.check_layer_names("water, rail") == ("buildings", "water", "rail")
    with pytest.raises(InvalidInput, match="unknown walkable layer.*'lava'.*buildings, water, rail, barriers"):
        layers.check_layer_names("buildings,lava")


# --------------------------------------------------------------------------- the real Helsinki extract
@pytest.fixture(scope="module")
def helsinki():
    """The default 700 x 600 m window: its height map, layer features and layers (no ray tracing)."""
    from ctmap.twin import build, osm

    feats, _, win, _ = build._footprint_source("helsinki", None, None, None, None)
    bld = osm.buildings_in_window(feats, win)
    H = rasterize_heights([b.polygon for b in bld], [b.height_m for b in bld], 700, 600, 1.0)
    raw = layers.read_features(layers.layer_source("helsinki"))
    walk, blocked_by, rec = layers.walkable_layers(H, 1.0, None, window=win, source=layers.layer_source("helsinki"))
    return dict(H=H, win=win, raw=raw, walk=walk, blocked_by=blocked_by, rec=rec, feats=feats,
                local=layers.local_features(raw, win))


def test_helsinki_layers_are_recorded_and_conjoined(helsinki):
    rec, bb, H = helsinki["rec"], helsinki["blocked_by"], helsinki["H"]
    assert list(rec) == list(layers.LAYERS)
    assert rec["buildings"]["cells"] == int((H > 0).sum())
    assert rec["rail"]["cells"] > 5000 and rec["barriers"]["cells"] > 500  # the station's tracks and the fences
    for n in layers.LAYERS:
        assert rec[n]["cells"] == int(layers.layer_of(bb, n).sum()) and rec[n]["tags"] == layers.LAYER_TAGS[n]
    assert np.array_equal(helsinki["walk"], (H <= 0) & ~layers.layer_of(bb, "rail") & ~layers.layer_of(bb, "barriers")
                          & ~layers.layer_of(bb, "water"))
    w0, b0, r0 = layers.walkable_layers(H, 1.0, ["buildings"], window=helsinki["win"], source=("pbf", "/nonexistent"))
    assert np.array_equal(w0, H <= 0) and list(r0) == ["buildings"]  # buildings only: the source is not even read
    plat = [g for g, _ in helsinki["local"].get("platform", []) if g.geom_type == "Polygon" and g.area > 50]
    assert plat, "the station's platforms are in the window"
    inside = layers.area_mask(plat, 700, 600, 1.0) & (H <= 0)
    assert inside.any() and not layers.layer_of(bb, "rail")[inside].any()  # platforms are carved out


def test_helsinki_water_window_has_the_ponds(helsinki):
    from ctmap.twin.osm import Window

    w = helsinki["win"]
    pond = Window(w.epsg, w.x0 + 400, w.y0 + 780, 100.0, 100.0)  # Kaisaniemi park's ponds, north of the window
    loc = layers.local_features(helsinki["raw"], pond)
    m, f = layers.layer_masks(loc, 100, 100, 1.0)
    assert f["water"]["features"] >= 3 and m["water"].sum() > 150
    expect = layers.area_mask([g for g, _ in loc["water"]], 100, 100, 1.0)
    walk = ~m["water"]
    ponds = shapely.union_all([g for g, _ in loc["water"]])
    cells = np.argwhere(Grid(walk).main_component)
    rng = np.random.default_rng(1)
    for _ in range(10):
        a, b = cells[rng.integers(len(cells), size=2)]
        r = Grid(walk).route((a[1] + 0.5, a[0] + 0.5), (b[1] + 0.5, b[0] + 0.5), objective="shortest")
        assert not m["water"][r.cells[:, 1], r.cells[:, 0]].any()
        iy, ix = np.nonzero(expect & ~m["water"])  # carved: ways over the water
        inside = ponds.buffer(-1.5).difference(shapely.union_all(shapely.box(ix, iy, ix + 1, iy + 1)))  # not its edge
        assert not (len(r.cells) > 1 and LineString(r.path_m).intersects(inside))
    ways = loc.get("path", []) + loc.get("bridge_path", [])
    carved = layers.band_mask([g for g, _ in ways], layers.PATH_HALF_WIDTH_M, 100, 100, 1.0) | layers.area_mask(
        [g for g, t in ways if t.get("area") == "yes" or t.get("man_made") == "pier"], 100, 100, 1.0)
    assert np.array_equal(m["water"], expect & ~carved)  # the ponds less the ways over them


def test_helsinki_sea_from_the_coastline_holds_no_buildings(helsinki):
    from ctmap.twin import osm
    from ctmap.twin.osm import Window

    w = helsinki["win"]
    for dx, dy, n_sea in [(150, 950, 1), (700, 1000, 0)]:  # the bay north of the station; a coastline fragment
        win = Window(w.epsg, w.x0 + dx, w.y0 + dy, 300.0, 300.0)
        m, f = layers.layer_masks(layers.local_features(helsinki["raw"], win), 300, 300, 1.0)
        bld = osm.buildings_in_window(helsinki["feats"], win)
        H = rasterize_heights([b.polygon for b in bld], [b.height_m for b in bld], 300, 300, 1.0) > 0
        assert f["water"]["coastlines"] >= 1 and f["water"]["sea_polygons"] == n_sea
        assert (H & m["water"]).sum() < 0.01 * H.sum()  # the sea side is the side without houses
        if n_sea:
            assert m["water"].sum() > 20_000


def test_helsinki_routes_keep_off_water_rail_and_barrier_lines(helsinki):
    walk, bb = helsinki["walk"], helsinki["blocked_by"]
    g = Grid(walk, cell_size=1.0)
    main = g.main_component
    rng = np.random.default_rng(0)
    cells = np.argwhere(main)
    def closed(role, layer):
        """The layer's lines without the cells carved out of them (gates, crossings: a route may pass)."""
        lines = layers._lines([x for x, _ in helsinki["local"].get(role, [])])
        iy, ix = np.nonzero(supercover_lines(lines, 700, 600, 1.0) & ~layers.layer_of(bb, layer))
        holes = shapely.union_all(shapely.box(ix - 1e-6, iy - 1e-6, ix + 1 + 1e-6, iy + 1 + 1e-6))
        return shapely.union_all(lines).difference(holes)

    fences, tracks = closed("barrier_line", "barriers"), closed("rail_track", "rail")
    assert not fences.is_empty and not tracks.is_empty
    for _ in range(12):
        a, b = cells[rng.integers(len(cells), size=2)]
        r = g.route(((a[1] + 0.5), (a[0] + 0.5)), ((b[1] + 0.5), (b[0] + 0.5)), objective="shortest")
        c = r.cells
        assert (bb[c[:, 1], c[:, 0]] == 0).all(), "a route entered a blocked cell"
        path = LineString(r.path_m) if len(c) > 1 else Point(r.path_m[0])
        assert not path.intersects(fences), "a route crossed a fence, wall or hedge"
        assert not path.intersects(tracks), "a route crossed a railway track"


def test_twin_info_lists_layers_and_old_twins_still_load(small_twin_dir, tmp_path):
    r = runner.invoke(app, ["twin", "info", str(small_twin_dir), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    t = Twin.load(small_twin_dir)
    assert list(d["walkable_layers"]) == list(layers.LAYERS)
    assert d["walkable_layers"]["buildings"] == int((t.extra_arrays["building_height_m"] > 0).sum())
    assert d["walkable_layers"] == {k: v["cells"] for k, v in t.manifest["walkable_layers"].items()}
    bb = t.extra_arrays["blocked_by"]
    assert np.array_equal(t.walkable, bb == 0)
    r = runner.invoke(app, ["twin", "info", str(small_twin_dir)])
    assert r.exit_code == 0 and "blocked cells by layer: buildings" in r.output and "barriers" in r.output
    old = tmp_path / "old"
    shutil.copytree(small_twin_dir, old)
    m = json.loads((old / "twin.json").read_text())
    del m["walkable_layers"]
    m["arrays"] = [a for a in m["arrays"] if a != "blocked_by"]
    (old / "twin.json").write_text(json.dumps(m))
    (old / "arrays" / "blocked_by.npy").unlink()
    o = Twin.load(old)
    assert o.info()["walkable_layers"] == {"buildings": int((o.extra_arrays["building_height_m"] > 0).sum())}
    a, b = np.argwhere(o.grid().main_component)[[0, -1]]
    assert o.route(((a[1] + 0.5), (a[0] + 0.5)), ((b[1] + 0.5), (b[0] + 0.5)), objective="shortest").stats["length_m"] > 0


def test_bad_walkable_layers_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "t"
    r = runner.invoke(app, ["twin", "build", "--out", str(out), "--walkable-layers", "buildings,lava"])
    assert r.exit_code == 2
    assert "lava" in r.output and "buildings, water, rail, barriers" in r.output and "Traceback" not in r.output
    assert not out.exists()


def test_no_route_through_a_closed_fence():
    walk = ~supercover_lines([LineString([(-1, 10.3), (31, 12.7)])], 30, 20, 1.0)
    with pytest.raises(NoRoute):
        Grid(walk).route((5.5, 2.5), (5.5, 17.5), objective="shortest")


def _twin_with_water():
    """A synthetic twin whose row band 40-44 is water (bit 1 of ``blocked_by``), not a building."""
    from ctmap.twin.synthetic import synthetic_twin

    base = synthetic_twin(nx=80, ny=60, n_buildings=4, n_bs=2, seed=1)
    water = np.zeros_like(base.walkable)
    water[40:45] = True
    bb = ((~base.walkable).astype(np.uint8)) | (water.astype(np.uint8) << 1)
    t = Twin(base.path_gain, bb == 0, base.base_stations, cell_size=1.0, manifest={
        "name": "w", "walkable_layers": {"buildings": {"tags": [], "cells": int((~base.walkable).sum())},
                                         "water": {"tags": [], "cells": int(water.sum())}}},
             extra_arrays={"blocked_by": bb})
    return t, base, water


def test_web_tiles_and_payload_tell_the_layers_apart():
    import base64

    from ctmap.interfaces.api import render

    t, base, water = _twin_with_water()
    scale = render.color_scale(t)
    rgba = render.layer_rgba(t, "best", scale)
    only_water = water & base.walkable
    assert (rgba[only_water] == render.LAYER_RGBA["water"]).all()
    assert (rgba[~base.walkable] == render.BUILDING_RGBA).all()  # a building over the water stays a building
    assert not (rgba[t.walkable] == render.LAYER_RGBA["water"]).all(axis=-1).any()
    old = render.layer_rgba(base, "best", render.color_scale(base))  # no blocked_by: buildings only
    assert (old[~base.walkable] == render.BUILDING_RGBA).all()
    p = render.layers_payload(t, scale)
    got = np.frombuffer(base64.b64decode(p["blocked_by"]), np.uint8).reshape(p["ny"], p["nx"])
    assert np.array_equal(got, t.extra_arrays["blocked_by"]) and p["layer_rgba"]["water"] == list(render.LAYER_RGBA["water"])
    png = render.render_heatmap_png(t.rss_dbm, t.walkable, t.covered, scale, t)
    from PIL import Image
    import io

    img = np.asarray(Image.open(io.BytesIO(png)))[::-1]  # row 0 south again
    assert (img[only_water] == render.LAYER_RGBA["water"]).all()


def test_study_area_figure_draws_each_layer(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ctmap.twin import figures

    t, base, water = _twin_with_water()
    fig, ax = plt.subplots()
    handles = figures._draw_layers(ax, t)
    assert [h.get_label() for h in handles] == [f"water ({int(water.sum()):,} cells blocked)"]
    img = ax.images[0].get_array()
    assert np.allclose(img[water & base.walkable], matplotlib.colors.to_rgba(figures.LAYER_COLOURS["water"]))
    assert (img[~water | ~base.walkable][..., 3] == 0).all()
    plt.close(fig)
    assert figures._draw_layers(plt.subplots()[1], base) == []  # a twin without layers: nothing drawn
    p = figures.study_area(t, tmp_path / "s.png")
    assert p.stat().st_size > 10_000


def test_live_obstacles_keep_the_layers():
    """An obstacle's walkable mask starts from every layer of the build, not the buildings alone."""
    from ctmap.twin.events import base_walkable, obstacle_mask

    t, base, water = _twin_with_water()
    t.extra_arrays["building_height_m"] = np.where(base.walkable, 0.0, 10.0).astype(np.float32)
    assert np.array_equal(base_walkable(t), t.walkable) and not base_walkable(t)[water].any()
    ob = {"name": "box", "polygon_m": [[10, 10], [20, 10], [20, 20], [10, 20]], "height_m": 3.0}
    t.manifest["obstacles"] = [ob]
    assert not (base_walkable(t) & ~obstacle_mask(t, [ob]))[water].any()


OSM_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="ctmap-test">
  <node id="1" lat="60.1700" lon="24.9400"/><node id="2" lat="60.1704" lon="24.9400"/>
  <node id="3" lat="60.1702" lon="24.9396"/><node id="4" lat="60.1702" lon="24.9400"><tag k="barrier" v="gate"/></node>
  <node id="5" lat="60.1702" lon="24.9404"/>
  <node id="6" lat="60.1700" lon="24.9410"/><node id="7" lat="60.1704" lon="24.9410"/>
  <way id="10"><nd ref="1"/><nd ref="4"/><nd ref="2"/><tag k="barrier" v="fence"/></way>
  <way id="11"><nd ref="3"/><nd ref="4"/><nd ref="5"/><tag k="highway" v="footway"/></way>
  <way id="12"><nd ref="6"/><nd ref="7"/><tag k="railway" v="rail"/></way>
</osm>
"""


def test_osm_xml_layers_are_read(tmp_path):
    from ctmap.twin.osm import Feature, make_window

    p = tmp_path / "a.osm"
    p.write_text(OSM_XML)
    assert layers.layer_source(osm=p) == ("xml", str(p)) and layers.layer_source(osm=tmp_path / "b.geojson") is None
    raw = layers.read_features(layers.layer_source(osm=p))
    win = make_window([Feature(Point(24.9403, 60.1702), {})], size_m=(120.0, 100.0))
    loc = layers.local_features(raw, win)
    assert {r: len(v) for r, v in loc.items()} == {"barrier_line": 1, "path": 1, "gate": 1, "rail_track": 1}
    m, f = layers.layer_masks(loc, 120, 100, 1.0)
    assert m["barriers"].sum() > 30 and m["rail"].sum() > 150
    ix = int(((loc["gate"][0][0]).x) // 1)
    walk = ~m["barriers"]
    assert _crosses(walk, (ix - 15, 50), (ix + 15, 50))  # the gate opens the fence


def test_unreadable_layer_source_is_a_clear_error(tmp_path):
    p = tmp_path / "bad.osm.pbf"
    p.write_bytes(b"not a pbf")
    with pytest.raises(InvalidInput, match="cannot read the walkability layers.*--walkable-layers buildings"):
        layers.read_features(("pbf", str(p)))


def test_pier_area_is_carved_but_a_footway_loop_round_a_pond_is_not():
    pond = Polygon([(20, 20), (60, 20), (60, 60), (20, 60)])
    loop = Polygon([(18, 18), (62, 18), (62, 62), (18, 62)])  # a closed footway round the pond (pyrosm: a polygon)
    pier = Polygon([(38, 10), (42, 10), (42, 45), (38, 45)])
    m, f = layers.layer_masks(_feats([(pond, {"natural": "water"}), (loop, {"highway": "footway"})]), 80, 80, 1.0)
    assert m["water"][25:55, 25:55].all()
    m, f = layers.layer_masks(_feats([(pond, {"natural": "water"}), (loop, {"highway": "footway"}),
                                      (pier, {"man_made": "pier"})]), 80, 80, 1.0)
    assert not m["water"][20:44, 39:41].any() and m["water"][50:58, 39:41].all()
    assert _crosses(~m["water"], (40, 5), (40, 44))
