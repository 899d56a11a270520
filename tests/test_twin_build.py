"""The ray-traced twin: the small_twin fixture, LOS physics against FSPL + antenna gain, CLI, bad input."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ctmap.errors import InvalidInput
from ctmap.interfaces.cli import app
from ctmap.twin.build import build_twin
from ctmap.twin.radio import RTSettings, local_mean, post_process
from ctmap.twin.validate import gain_38901_dbi, los_fspl_check

pytestmark = pytest.mark.raytrace
runner = CliRunner()


def test_small_twin_contract(small_twin, small_twin_dir):
    t = small_twin
    assert t.path_gain.shape == (2, 150, 200) and t.path_gain.dtype == np.float32
    assert t.walkable.dtype == bool and t.rss_dbm.shape == (150, 200)
    assert np.isfinite(t.rss_dbm).all() and t.rss_dbm.min() >= t.rss_floor_dbm
    assert t.coverage_fraction > 0.9 and 0.2 < t.walkable_fraction < 0.95
    conv = t.manifest["convergence"]
    assert conv["coverage_raw"] <= conv["coverage"] <= 1.0
    assert set(t.manifest["source"]["heights"]["counts"]) <= {"height", "levels", "default"}
    assert "isotropic" in t.manifest["antennas"]["caveat"]
    for f in ("twin.json", "buildings.geojson", "figures/study_area.png", "figures/rss_best.png",
              "scene/scene.xml", "scene/meshes/buildings.ply", "scene/meshes/ground.ply"):
        assert (small_twin_dir / f).is_file(), f
    assert len(t.buildings_geojson()["features"]) > 5
    r = runner.invoke(app, ["twin", "info", str(small_twin_dir), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["grid"] == {"nx": 200, "ny": 150, "cell_size_m": 1.0} and info["crs"] == "EPSG:32635"
    assert {"name", "position_m", "power_dbm"} <= set(info["base_stations"][0]) and info["version"] == 1
    assert info["coverage_fraction"] == pytest.approx(t.coverage_fraction)


def test_post_processing_invents_nothing():
    walk = np.ones((40, 40), bool)
    walk[:, 20] = False  # a wall
    raw = np.zeros((40, 40))
    raw[5, 5] = 1e-9  # one ray-hit cell
    out = post_process(raw, walk, (2, 4), 8)
    assert out[:, 21:].max() == 0  # nothing crosses the wall's other side beyond the window
    assert (out > 0).sum() <= 9 * 9 and out[~walk].max() == 0
    assert out.sum() == pytest.approx(local_mean(raw, walk, 4)[out > 0].sum())
    flat = np.full((40, 40), 3e-8)
    assert np.allclose(post_process(flat, walk, (2, 4, 8), 8)[walk], 3e-8)  # a mean keeps a constant field


def test_38901_pattern_reference():
    assert gain_38901_dbi(np.pi / 2, 0.0) == pytest.approx(8.0)
    assert gain_38901_dbi(np.pi / 2, np.radians(32.5)) == pytest.approx(5.0)  # half-power at HPBW / 2
    assert gain_38901_dbi(np.pi / 2, np.pi) == pytest.approx(-22.0)  # 30 dB front-to-back


def test_los_cells_match_free_space_plus_antenna_gain(small_twin):
    """Median |twin path gain - (FSPL + BS gain toward the cell)| within 3 dB for LOS cells 20-150 m."""
    rep = los_fspl_check(small_twin, 20.0, 150.0)
    for name, r in rep["per_bs"].items():
        assert r["cells"] > 200, (name, r)
        assert abs(r["median_diff_db"]) <= 3.0, (name, r)


def test_line_of_sight_only_trace_is_free_space(tmp_path):
    """With reflections, refraction and diffraction off, LOS cells are within 1 dB of FSPL + gain."""
    s = RTSettings(samples_per_tx=400_000, max_depth=0, diffraction=False, edge_diffraction=False,
                   refraction=False, specular_reflection=False, convergence_bs=-1, smoothing_radii=(2,))
    t = build_twin(None, size_m=(160.0, 120.0), n_bs=1, settings=s)
    rep = los_fspl_check(t, 20.0, 150.0)
    r = rep["per_bs"]["BS1"]
    assert r["cells"] > 200 and abs(r["median_diff_db"]) <= 1.0, r


def test_bad_input_is_refused_before_tracing(tmp_path):
    with pytest.raises(InvalidInput, match="unknown scenario"):
        build_twin(tmp_path / "a", scenario="atlantis")
    with pytest.raises(InvalidInput, match="1-10 GHz"):
        build_twin(tmp_path / "b", frequency_hz=28e9)
    with pytest.raises(InvalidInput, match="holds no building"):
        build_twin(tmp_path / "c", window=(10.0, 50.0, 10.01, 50.01))
    with pytest.raises(InvalidInput, match="does not exist"):
        build_twin(tmp_path / "d", osm=tmp_path / "missing.pbf")
    with pytest.raises(InvalidInput, match="unknown Sionna scene"):
        build_twin(tmp_path / "e", sionna_scene="atlantis")
    bad = tmp_path / "bs.toml"
    bad.write_text('[[bs]]\nname = "X"\nposition_m = [99999, 0, 30]\n')
    with pytest.raises(InvalidInput, match="outside"):
        build_twin(tmp_path / "f", bs=bad, size_m=(100.0, 100.0))
    assert not any(p.name[:1] in "abcdef" for p in tmp_path.iterdir() if p.is_dir())
    r = runner.invoke(app, ["twin", "build", "--out", str(tmp_path / "g"), "--frequency", "60e9"])
    assert r.exit_code == 2 and r.output.strip().startswith("InvalidInput:") and "Traceback" not in r.output
    r = runner.invoke(app, ["twin", "info", str(tmp_path / "nope")])
    assert r.exit_code == 2 and "InvalidTwin" in r.output
