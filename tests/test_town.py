"""The town scenario's parts (ctmap.twin.sites, windowed tracing): the site rule, the trace radius rule,
windows and their post-processing, best-server layers over windows, a windowed Sionna trace against the
whole-plane trace, a small windowed build, and the CLI's options and refusals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ctmap.errors import InvalidInput
from ctmap.interfaces.cli import app
from ctmap.twin import sites
from ctmap.twin.model import BaseStation, Twin
from ctmap.twin.radio import post_process, post_process_stack

runner = CliRunner()
C = 299_792_458.0


def town_heights():
    """600 x 400 m at 2 m cells: streets everywhere, a row of 10 m houses, and near each of the six
    grid points (spacing 200 m) one taller roof whose height encodes the grid point."""
    h = np.zeros((200, 300))
    for j in range(10, 190, 30):
        for i in range(10, 290, 30):
            h[j:j + 8, i:i + 8] = 10.0
    tall = {}
    for r in range(2):
        for c in range(3):
            gx, gy = (c + 0.5) * 200, (r + 0.5) * 200  # the grid point (m)
            j, i = int((gy + 30) // 2), int((gx - 20) // 2)  # a 12 m x 12 m block 36 m away
            z = 20.0 + 3 * (3 * r + c)
            h[j:j + 6, i:i + 6] = z
            tall[(gx, gy)] = z
            far_j, far_i = int((gy - 75) // 2), int((gx + 75) // 2)  # taller, but beyond 0.3 x spacing
            h[far_j:far_j + 4, far_i:far_i + 4] = 60.0
    return h, tall


def test_site_rule_grid_tallest_roof_inside_window():
    h, tall = town_heights()
    bss = sites.plan_sites(h, 2.0, 200.0, power_dbm=40.0)
    assert len(bss) == 6 and [b.name for b in bss] == [f"S{k}" for k in range(1, 7)]
    pts = sites.grid_points(600.0, 400.0, 200.0)
    assert pts == [(100.0, 100.0), (300.0, 100.0), (500.0, 100.0), (100.0, 300.0), (300.0, 300.0), (500.0, 300.0)]
    for b, (gx, gy) in zip(bss, pts):
        x, y, z = b.position_m
        assert 0 <= x <= 600 and 0 <= y <= 400
        assert math.hypot(x - gx, y - gy) <= sites.SEARCH_FACTOR * 200 + 1e-9  # near its grid point
        assert z == pytest.approx(tall[(gx, gy)] + sites.MAST_ABOVE_ROOF_M)  # the tallest roof in reach, not the 60 m one
        assert h[int(y // 2), int(x // 2)] == tall[(gx, gy)]
        assert b.trace_radius_m == pytest.approx(sites.RADIUS_FACTOR * 200)
    # pitch: neighbouring grid points are one spacing apart; rounding the count keeps it near the nominal
    assert sites.grid_points(2196.0, 2222.0, 450.0)[1][0] - sites.grid_points(2196.0, 2222.0, 450.0)[0][0] \
        == pytest.approx(2196 / 5)


def test_three_sectors_are_120_degrees_apart_and_tilted():
    h, _ = town_heights()
    bss = sites.plan_sites(h, 2.0, 200.0, sectors=3)
    assert len(bss) == 18 and [b.name for b in bss[:3]] == ["S1a", "S1b", "S1c"]
    for k in range(0, 18, 3):
        trio = bss[k:k + 3]
        assert len({b.position_m for b in trio}) == 1  # one site
        az = [math.degrees(math.atan2(b.look_at_m[0] - b.position_m[0], b.look_at_m[1] - b.position_m[1])) % 360
              for b in trio]  # clockwise from north
        assert az == pytest.approx([0.0, 120.0, 240.0], abs=1e-6)
        for b in trio:
            d = math.hypot(b.look_at_m[0] - b.position_m[0], b.look_at_m[1] - b.position_m[1])
            assert d == pytest.approx(sites.TILT_GROUND_DISTANCE_M) and b.look_at_m[2] == 1.5


def test_single_sector_points_at_the_centre():
    h, _ = town_heights()
    for b in sites.plan_sites(h, 2.0, 200.0, sectors=1):
        v = np.subtract(b.look_at_m[:2], b.position_m[:2])
        to_c = np.subtract((300.0, 200.0), b.position_m[:2])
        assert np.dot(v, to_c) / (np.linalg.norm(v) * np.linalg.norm(to_c)) == pytest.approx(1.0)


def test_bad_spacing_and_sectors_refused():
    h, _ = town_heights()
    for bad in (0.0, -10.0, 10.0, 1e6, float("nan")):
        with pytest.raises(InvalidInput, match="site spacing"):
            sites.plan_sites(h, 2.0, bad)
    with pytest.raises(InvalidInput, match="sectors"):
        sites.plan_sites(h, 2.0, 200.0, sectors=2)


def test_trace_radius_rule_against_free_space_formula():
    f = 3.9e9
    d = sites.free_space_reach_m(40.0, f, -100.0)
    loss = 20 * math.log10(4 * math.pi * d * f / C)  # independent FSPL formula
    assert 40.0 + 8.0 - loss == pytest.approx(-100.0, abs=1e-9)
    assert sites.trace_radius_m(300.0, 40.0, f, -150.0) == pytest.approx(450.0)  # the spacing cap binds
    assert sites.trace_radius_m(300.0, -20.0, 28e9, -60.0) == pytest.approx(sites.free_space_reach_m(-20.0, 28e9, -60.0))
    assert sites.trace_radius_m(300.0, -20.0, 28e9, -60.0) < 450.0  # a weak BS: the floor binds


def test_window_cells_snap_clip_and_follow_the_bs():
    b = BaseStation("A", (101.3, 20.0, 10.0), trace_radius_m=50.0)
    iy0, ix0, wy, wx = sites.window_cells(b, 300, 200, 2.0)
    assert (iy0, ix0) == (0, 25) and (ix0 + wx) * 2.0 >= 151.3 and ix0 * 2.0 <= 51.3 and (iy0 + wy) == 35
    assert sites.window_cells(dataclasses.replace(b, trace_radius_m=None), 300, 200, 2.0) == (0, 0, 200, 300)
    moved = dataclasses.replace(b, position_m=(580.0, 390.0, 10.0))
    iy0, ix0, wy, wx = sites.window_cells(moved, 300, 200, 2.0)
    assert (iy0, ix0, wy, wx) == (170, 265, 30, 35)  # follows the BS, clipped at the area's edge
    assert "trace_radius_m" not in BaseStation("B", (1.0, 1.0, 1.0)).to_dict()  # whole-area records unchanged
    assert BaseStation.from_dict(b.to_dict()).trace_radius_m == 50.0


def _windowed_stack(rng, walk, bss, cell):
    ny, nx = walk.shape
    raw = np.zeros((len(bss), ny, nx))
    for k, b in enumerate(bss):
        iy0, ix0, wy, wx = sites.window_cells(b, nx, ny, cell)
        a = rng.random((wy, wx)) * 1e-9
        a[rng.random((wy, wx)) < 0.6] = 0.0  # holes, as Monte-Carlo rays leave
        raw[k, iy0:iy0 + wy, ix0:ix0 + wx] = a
    return raw


def test_windowed_post_processing_equals_whole_area():
    rng = np.random.default_rng(3)
    walk = rng.random((160, 220)) > 0.2
    bss = [BaseStation("A", (60.0, 50.0, 10.0), trace_radius_m=40.0), BaseStation("B", (180.0, 120.0, 10.0), trace_radius_m=35.0),
           BaseStation("C", (110.0, 80.0, 10.0))]  # C: the whole area
    raw = _windowed_stack(rng, walk, bss, 1.0)
    ref, ref_used = post_process(raw, walk, (2, 4, 8), 8, return_radius=True)
    out, used = post_process_stack(raw, walk, (2, 4, 8), 8, bss=bss, cell_size=1.0, return_radius=True)
    # equal up to the whole-area filter's running-sum round-off (about 1e-18 of the signal, < 1e-20 here)
    assert np.allclose(out, ref, rtol=1e-9, atol=1e-20) and (out > 1e-20).sum() == (ref > 1e-20).sum()
    assert (used == ref_used).all() and (out > 0).sum() > 1000


def test_best_server_layers_combine_the_windows():
    rng = np.random.default_rng(5)
    cell = 1.0
    walk = np.ones((120, 150), bool)
    bss = [BaseStation("A", (30.0, 30.0, 10.0), power_dbm=40.0, trace_radius_m=40.0),
           BaseStation("B", (100.0, 60.0, 10.0), power_dbm=33.0, trace_radius_m=45.0),
           BaseStation("C", (70.0, 100.0, 10.0), power_dbm=37.0, trace_radius_m=25.0)]
    raw = _windowed_stack(rng, walk, bss, cell)
    tw = Twin(raw.astype(np.float32), walk, bss, cell_size=cell)
    # reference, from the windows alone: per cell the strongest BS whose window covers it and has a ray
    best = np.full(walk.shape, -np.inf)
    serve = np.full(walk.shape, -1)
    total = np.zeros(walk.shape)
    for k, b in enumerate(bss):
        iy0, ix0, wy, wx = sites.window_cells(b, 150, 120, cell)
        a = raw[k, iy0:iy0 + wy, ix0:ix0 + wx].astype(np.float32).astype(np.float64) * 10 ** (b.power_dbm / 10)
        sub = best[iy0:iy0 + wy, ix0:ix0 + wx]
        better = (a > 0) & (10 * np.log10(np.where(a > 0, a, 1)) > sub)
        sub[better] = 10 * np.log10(a[better])
        serve[iy0:iy0 + wy, ix0:ix0 + wx][better] = k
        total[iy0:iy0 + wy, ix0:ix0 + wx] += a
    covered = serve >= 0
    assert (tw.serving_bs == serve).all()
    assert np.allclose(tw.rss_dbm[covered], best[covered], atol=1e-4)
    assert (tw.rss_dbm[~covered] == tw.rss_floor_dbm).all() and (~covered).any()
    noise = 10 ** (tw.noise_dbm / 10)
    bmw = 10 ** (best[covered] / 10)
    sinr = 10 * np.log10(bmw / (total[covered] - bmw + noise))
    assert np.allclose(tw.sinr_db[covered], sinr, atol=1e-3)
    edge = sites.edge_best_share(tw.serving_bs, bss, cell)
    assert set(edge) == {"A", "B", "C"} and all(0.0 <= v <= 1.0 for v in edge.values())


def test_cli_town_help_and_refusals(tmp_path):
    r = runner.invoke(app, ["twin", "build", "--help"], terminal_width=200)
    assert r.exit_code == 0 and "town" in r.output and "--site-spacing" in r.output and "--sectors" in r.output
    for args, words in ((["--site-spacing", "5"], "site spacing"), (["--site-spacing", "-300"], "site spacing"),
                        (["--scenario", "town", "--sectors", "2"], "sectors"),
                        (["--site-spacing", "300", "--bs", str(tmp_path / "b.toml")], "--bs or --site-spacing"),
                        (["--scenario", "village"], "unknown scenario"),
                        (["--site-spacing", "300", "--trace-radius-factor", "0.1"], "trace radius factor")):
        r = runner.invoke(app, ["twin", "build", "--out", str(tmp_path / "t"), *args])
        assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output, (args, r.output)
    assert not (tmp_path / "t").exists()


# --------------------------------------------------------------------------- with Sionna RT (a few seconds)
@pytest.fixture(scope="module")
def tiny_town():
    """The densest 240 m x 200 m window of test.osm.pbf, 4 sites at 120 m traced within 96 m, 1e5 rays, depth 2 (not saved)."""
    pyrosm = pytest.importorskip("pyrosm")
    from ctmap.twin.build import build_twin
    from ctmap.twin.radio import RTSettings

    st = RTSettings(samples_per_tx=100_000, max_depth=2, convergence_bs=-1, smoothing_radii=(2, 4))
    return build_twin(None, osm=pyrosm.get_data("test_pbf"), size_m=(240.0, 200.0), site_spacing=120.0, trace_radius_factor=0.8,
                      settings=st, figures=False)


@pytest.mark.raytrace
def test_small_windowed_build(tiny_town):
    t = tiny_town
    assert t.n_bs == 4 and all(b.trace_radius_m == pytest.approx(96.0) for b in t.base_stations)
    tw = t.manifest["trace_windows"]
    assert set(tw["per_bs"]) == {b.name for b in t.base_stations} and tw["cells_traced"] < tw["cells_whole_area"]
    assert "site grid" in t.manifest["base_station_rule"]
    for k, b in enumerate(t.base_stations):  # nothing outside a BS's window (plus the smoothing reach)
        iy0, ix0, wy, wx = sites.window_cells(b, t.nx, t.ny, t.cell_size)
        inside = np.zeros((t.ny, t.nx), bool)
        inside[max(0, iy0 - 4):iy0 + wy + 4, max(0, ix0 - 4):ix0 + wx + 4] = True
        assert t.path_gain[k][~inside].max(initial=0) == 0 and t.path_gain[k][inside].max() > 0
        raw_hit = t.extra_arrays["ray_hit"][k]
        assert not raw_hit[:iy0].any() and not raw_hit[iy0 + wy:].any()


@pytest.mark.raytrace
def test_windowed_trace_equals_whole_plane_inside(tiny_town):
    """Same seed and rays: the window's plane records the same rays as the whole plane. A handful of
    cells differ (a ray crossing the plane lands in the neighbouring cell after float round-off), so
    the test allows 0.01 dB at the 99th percentile over cells 5+ cells inside the window, and asks
    >= 99.5 % of ray-hit cells to agree on being hit."""
    import pyrosm

    from ctmap.twin import osm as osmmod
    from ctmap.twin import radio, scene as scenemod
    from ctmap.twin.radio import RTSettings

    t = tiny_town
    feats, _ = osmmod.read_pbf(pyrosm.get_data("test_pbf"))
    crs = t.manifest["crs"]
    win = osmmod.Window(crs["epsg"], *crs["origin_utm_m"], *crs["window_size_m"])
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp(prefix="ctmap-town-test-"))
    xml = scenemod.write_scene(d / "scene", osmmod.buildings_in_window(feats, win), (-40.0, -40.0, t.nx + 40.0, t.ny + 40.0))
    sc = scenemod.load(xml, t.frequency_hz)
    radio.configure_arrays(sc)
    st = RTSettings(samples_per_tx=100_000, max_depth=2)
    b = dataclasses.replace(t.base_stations[0], trace_radius_m=80.0)
    iy0, ix0, a = radio.trace_bs_window(sc, b, size_m=(t.nx, t.ny), cell_size=1.0, settings=st, seed=7)
    full = radio.trace_bs(sc, dataclasses.replace(b, trace_radius_m=None), size_m=(t.nx, t.ny), cell_size=1.0,
                          settings=st, seed=7)
    assert a.shape[0] < t.ny or a.shape[1] < t.nx
    f = full[iy0:iy0 + a.shape[0], ix0:ix0 + a.shape[1]][5:-5, 5:-5]
    a = a[5:-5, 5:-5]
    hit_a, hit_f = a > 0, f > 0
    assert hit_f.sum() > 1000 and (hit_a == hit_f).mean() >= 0.995
    both = hit_a & hit_f
    diff = np.abs(10 * np.log10(a[both] / f[both]))
    assert np.percentile(diff, 99) <= 0.01 and np.median(diff) <= 1e-3


def test_obstacle_retraces_only_the_bs_whose_window_it_meets():
    bss = [BaseStation("A", (50.0, 50.0, 10.0), trace_radius_m=60.0), BaseStation("B", (400.0, 50.0, 10.0), trace_radius_m=60.0),
           BaseStation("C", (900.0, 900.0, 10.0))]  # C: whole area, always re-traced
    corner = [[105.0, 105.0], [108.0, 105.0], [108.0, 108.0], [105.0, 108.0]]  # in A's square, beyond its radius
    assert sites.affected_by(bss, corner) == [0, 2]
    near_b = [[455.0, 112.0], [458.0, 112.0], [458.0, 115.0], [455.0, 115.0]]  # 2 m outside B's window
    assert sites.affected_by(bss, near_b) == [2] and sites.affected_by(bss, near_b, margin_m=3.0) == [1, 2]


def test_town_scenario_window_is_the_whole_extract():
    pyrosm = pytest.importorskip("pyrosm")
    import shapely

    from ctmap.twin import osm as osmmod
    from ctmap.twin.build import SCENARIOS, _extent_window

    assert osmmod.SCENARIO_DATA["town"] == "test_pbf" and SCENARIOS["town"]["site_spacing_m"] == 300.0
    feats, _ = osmmod.read_pbf(pyrosm.get_data("test_pbf"))
    win = _extent_window(feats)
    assert 2100 < win.width_m < 2300 and 2100 < win.height_m < 2300 and len(feats) > 2000
    polys = osmmod.project(feats, win.epsg)
    x0, y0, x1, y1 = shapely.union_all([p.envelope for p in polys]).bounds
    assert win.x0 <= x0 and win.y0 <= y0 and x1 <= win.x0 + win.width_m and y1 <= win.y0 + win.height_m
    assert len(osmmod.buildings_in_window(feats, win)) >= 0.99 * len(feats)
    assert len(sites.grid_points(win.width_m, win.height_m, 300.0)) == 49


def test_bs_file_may_give_a_trace_radius(tmp_path):
    from ctmap.twin.sites import read_bs_toml

    f = tmp_path / "bs.toml"
    f.write_text('[[bs]]\nname = "A"\nposition_m = [10, 20, 15]\ntrace_radius_m = 300\n'
                 '[[bs]]\nname = "B"\nposition_m = [30, 40, 15]\n')
    a, b = read_bs_toml(f)
    assert a.trace_radius_m == 300.0 and b.trace_radius_m is None
    f.write_text('[[bs]]\nname = "A"\nposition_m = [10, 20, 15]\ntrace_radius_m = -5\n')
    with pytest.raises(InvalidInput, match="trace_radius_m"):
        read_bs_toml(f)
