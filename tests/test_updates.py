"""Live twin updates: incremental recomputation equals a rebuild, obstacles re-route, versions, rollback."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy import ndimage
from typer.testing import CliRunner

from ctmap.errors import InvalidEvent
from ctmap.interfaces.cli import app
from ctmap.twin import radio
from ctmap.twin.build import build_twin
from ctmap.twin.model import Twin
from ctmap.twin.updates import replan

pytestmark = pytest.mark.raytrace


@pytest.fixture
def twin_dir(small_twin_dir, tmp_path):
    d = tmp_path / "twin"
    shutil.copytree(small_twin_dir, d)
    return d


def _rebuild(twin, bss):
    """A full rebuild of the same area with the given base stations and the twin's ray settings."""
    s = radio.RTSettings.from_dict(twin.manifest["raytracing"])
    return build_twin(None, size_m=tuple(twin.manifest["crs"]["window_size_m"]), bs=bss, settings=s)


def _end_points(twin):
    lab, _ = ndimage.label(twin.walkable, np.ones((3, 3)))
    big = lab == np.argmax(np.bincount(lab.ravel())[1:]) + 1
    iy, ix = np.nonzero(big)
    a, b = np.argmin(ix + iy), np.argmax(ix + iy)
    return (ix[a] + 0.5, iy[a] + 0.5), (ix[b] + 0.5, iy[b] + 0.5)


def test_power_and_move_equal_a_full_rebuild(twin_dir, monkeypatch):
    t = Twin.load(twin_dir)
    calls = []
    real = radio.trace_bs
    monkeypatch.setattr(radio, "trace_bs", lambda *a, **k: calls.append(1) or real(*a, **k))
    r = t.apply({"type": "set_power", "bs": "BS2", "power_dbm": 31.5})
    assert calls == [] and r["recomputed"]["traced_bs"] == [] and r["version"] == 2
    r = t.apply({"type": "move_bs", "bs": "BS1", "position_m": [120.0, 60.0, 18.0], "look_at_m": [60.0, 60.0, 1.5]})
    assert len(calls) == 1 and r["recomputed"]["traced_bs"] == ["BS1"]
    ref = _rebuild(t, [b for b in t.base_stations])
    assert ref.base_stations[1].power_dbm == 31.5
    assert t.manifest["raytracing"]["threads"] == 1  # one Dr.Jit thread: tracing is bitwise deterministic
    for i in range(2):  # the moved BS's layer and the untouched one equal the rebuild's exactly
        assert np.array_equal(t.path_gain[i], ref.path_gain[i])
    assert np.array_equal(t.rss_dbm, ref.rss_dbm) and np.array_equal(t.serving_bs, ref.serving_bs)
    assert np.array_equal(t.sinr_db, ref.sinr_db)


def test_obstacle_moves_the_route_and_rollback_restores(twin_dir):
    t = Twin.load(twin_dir)
    original = Twin.load(twin_dir)
    s, e = _end_points(t)
    route = t.route(s, e, objective="shortest")
    # an open spot on the route's middle part: a 6 m box there blocks it without cutting the area
    free = ndimage.binary_erosion(t.walkable, np.ones((15, 15)))
    mid = [c for c in route.cells[len(route.cells) // 4: 3 * len(route.cells) // 4] if free[c[1], c[0]]]
    assert mid, "no open spot on the route"
    cx, cy = (float(v) for v in mid[len(mid) // 2])  # a cell corner: the box covers 6 x 6 centres
    r = t.apply({"type": "add_obstacle", "name": "truck1", "box": {"center_m": [cx, cy], "size_m": [6, 6, 4]},
                 "material": "metal"}, save=True)
    assert r["recomputed"]["mask"] and r["recomputed"]["mask_cells_changed"] == 36
    assert not t.walkable[int(cy), int(cx)]
    feats = Twin.load(twin_dir).buildings_geojson()["features"]  # footprints survive the update
    assert len(feats) == len(original.buildings_geojson()["features"]) + 1 and feats[-1]["properties"]["kind"] == "obstacle"
    rep = replan(t, [route])
    row = rep["routes"][0]
    assert row["changed"] and row["blocked_cells"] > 0 and rep["twin_version"] == 2
    new_cells = np.array([[int(x), int(y)] for x, y in row["route"]["path"]])
    assert t.walkable[new_cells[:, 1], new_cells[:, 0]].all()
    assert row["route"]["twin_version"] == 2 and row["delta"]["length_m"] >= 0
    t.apply({"type": "set_power", "bs": "BS1", "power_dbm": 20.0}, save=True)
    r = t.rollback(1, save=True)
    assert r["version"] == 4
    for u in (t, Twin.load(twin_dir)):
        assert np.array_equal(u.path_gain, original.path_gain) and np.array_equal(u.walkable, original.walkable)
        assert np.array_equal(u.rss_dbm, original.rss_dbm)
        assert [b.to_dict() for b in u.base_stations] == [b.to_dict() for b in original.base_stations]
        assert u.manifest["obstacles"] == [] and u.version == 4
    assert [v["event"]["type"] if v["event"] else "build" for v in t.versions()] == \
        ["build", "add_obstacle", "set_power", "rollback"]
    sizes = {p.name: p.stat().st_size for p in (twin_dir / "versions").iterdir()}
    assert "v3.npz" not in sizes  # a power change stores no arrays


def test_bad_events_change_nothing(twin_dir):
    t = Twin.load(twin_dir)
    before = t.path_gain.copy()
    bad = [
        ({"type": "set_power", "bs": "BS9", "power_dbm": 30}, "unknown base station"),
        ({"type": "set_power", "bs": "BS1", "power_dbm": 300}, "out of range"),
        ({"type": "set_power", "bs": "BS1", "power_dbm": "loud"}, "must be a number"),
        ({"type": "add_obstacle", "name": "x", "polygon_m": [[900, 900], [910, 900], [910, 910]], "height_m": 3},
         "outside"),
        ({"type": "add_obstacle", "name": "x", "box": {"center_m": [50, 50], "size_m": [2, 2, 2]}, "height_m": -4},
         "positive"),
        ({"type": "add_obstacle", "name": "x", "box": {"center_m": [50, 50], "size_m": [2, 2, 2]},
          "material": "unobtainium"}, "unknown ITU material"),
        ({"type": "move_bs", "bs": "BS1", "position_m": [10, 10]}, "3 numbers"),
        ({"type": "remove_obstacle", "name": "ghost"}, "no obstacle"),
        ({"type": "teleport"}, "unknown event type"),
        ({"type": "set_power", "bs": "BS1", "power_dbm": 30, "colour": "red"}, "does not take"),
    ]
    for ev, msg in bad:
        with pytest.raises(InvalidEvent, match=msg):
            t.apply(ev, save=True)
    assert t.version == 1 and np.array_equal(t.path_gain, before)
    runner = CliRunner()
    batch = json.dumps([{"type": "set_power", "bs": "BS1", "power_dbm": 30}, {"type": "disable_bs", "bs": "BS7"}])
    r = runner.invoke(app, ["twin", "update", str(twin_dir), "--event", batch])
    assert r.exit_code == 2 and "event #2" in r.output  # a batch is all or nothing
    assert Twin.load(twin_dir).base_stations[0].power_dbm == 40.0
    r = runner.invoke(app, ["twin", "update", str(twin_dir), "--event", '{"type": "set_power", "bs": "BS1"'])
    assert r.exit_code == 2 and r.output.startswith("InvalidEvent:") and "Traceback" not in r.output
    assert Twin.load(twin_dir).version == 1 and not (twin_dir / "versions").exists()


def test_cli_update_versions_rollback(twin_dir):
    runner = CliRunner()
    ev = json.dumps([{"type": "disable_bs", "bs": "BS2"}, {"type": "set_power", "bs": "BS1", "power_dbm": 35}])
    r = runner.invoke(app, ["twin", "update", str(twin_dir), "--event", ev, "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert [x["version"] for x in res] == [2, 3] and res[0]["recomputed"]["traced_bs"] == []
    t = Twin.load(twin_dir)
    assert t.version == 3 and not t.base_stations[1].enabled and (t.serving_bs != 1).all()
    r = runner.invoke(app, ["twin", "versions", str(twin_dir), "--json"])
    assert [v["version"] for v in json.loads(r.output)] == [1, 2, 3]
    r = runner.invoke(app, ["twin", "rollback", str(twin_dir), "--to", "1"])
    assert r.exit_code == 0, r.output
    assert Twin.load(twin_dir).base_stations[1].enabled


def test_killed_update_leaves_the_twin_loadable(twin_dir):
    code = f"""
import time
import ctmap.twin.store as st
from ctmap.twin.model import Twin
real = st.write_twin_files
def slow(twin, d):
    real(twin, d); open({str(twin_dir.parent / 'started')!r}, 'w').close(); time.sleep(60)
st.write_twin_files = slow
t = Twin.load({str(twin_dir)!r})
t.apply({{"type": "set_power", "bs": "BS1", "power_dbm": 10}}, save=True)
"""
    p = subprocess.Popen([sys.executable, "-c", code])
    for _ in range(1200):
        if (twin_dir.parent / "started").exists():
            break
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    t = Twin.load(twin_dir)
    assert t.version == 1 and t.base_stations[0].power_dbm == 40.0


def test_replan_keeps_only_provably_optimal_routes(small_twin):
    """Routes kept without a search after a weakening update cost exactly what a fresh search finds."""
    t = small_twin.copy()
    s, e = _end_points(t)
    objectives = ["shortest", "inverse-signal", "widest", "coverage", "balanced", "paper"]
    routes = [t.route(s, e, objective=o) for o in objectives]
    # weaken the BS that does NOT hold the strongest cell, so S_max stays and skipping is possible
    strongest = int(t.serving_bs[np.unravel_index(np.argmax(np.where(t.walkable, t.rss_dbm, -999)), t.rss_dbm.shape)])
    weak = t.base_stations[1 - strongest].name
    t.apply({"type": "set_power", "bs": weak, "power_dbm": 20.0})
    rep = replan(t, routes)
    rows = {r["objective"]: r for r in rep["routes"]}
    assert "kept" in rows["shortest"] and "kept" not in rows["paper"]
    for o, row in rows.items():
        fresh = t.route(s, e, objective=o)
        assert row["route"]["cost"] == pytest.approx(fresh.cost, rel=1e-9), o
        assert row["route"]["twin_version"] == t.version
    fresh_routes = [t.route(s, e, objective=o) for o in objectives]
    t.apply({"type": "set_power", "bs": weak, "power_dbm": 45.0})  # a stronger signal: only shortest is kept
    rep = replan(t, fresh_routes)
    assert all("kept" not in r or r["objective"] == "shortest" for r in rep["routes"])
