"""Live updates through the REST API: events change what is served, re-planning reports the change,
a failed batch changes nothing, and the twin directory stays as it was (updates live in memory)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from fastapi.testclient import TestClient

from ctmap.interfaces import api as api_mod

def centre(cell, c):
    return [float((cell[0] + 0.5) * c), float((cell[1] + 0.5) * c)]


def test_failed_batch_restores_the_maps(synthetic):
    t = synthetic.copy()
    with TestClient(api_mod.create_app(twin=t, allow_anonymous_writes=True)) as c:
        p = centre(np.argwhere(t.walkable)[300][::-1], t.cell_size)
        before = c.get("/api/twin/rss", params={"x": p[0], "y": p[1]}).json()
        bs = t.base_stations[0].name
        r = c.post("/api/twin/events", json={"events": [{"type": "set_power", "bs": bs, "power_dbm": 10},
                                                         {"type": "disable_bs", "bs": "nope"}]})
        assert r.status_code == 400 and r.json()["code"] == "InvalidEvent"
        after = c.get("/api/twin/rss", params={"x": p[0], "y": p[1]}).json()
        assert after["per_bs_dbm"] == before["per_bs_dbm"]
        assert after["twin_version"] > before["twin_version"]  # the restore is itself a logged version
        info = c.get("/api/twin").json()
        assert info["base_stations"][0]["power_dbm"] == t.base_stations[0].power_dbm


def test_switching_a_bs_off_changes_served_map_and_heatmap(synthetic):
    from PIL import Image

    t = synthetic.copy()
    with TestClient(api_mod.create_app(twin=t, allow_anonymous_writes=True)) as c:
        png0 = c.get("/api/twin/heatmap.png").content
        bs = t.base_stations[1].name
        out = c.post("/api/twin/events", json={"events": [{"type": "disable_bs", "bs": bs}]}).json()
        assert out["base_stations"][1]["enabled"] is False
        png1 = c.get("/api/twin/heatmap.png").content
        assert png1 != png0
        img = np.asarray(Image.open(io.BytesIO(png1)).convert("RGBA"))[::-1]
        ref = t.copy()
        ref.base_stations[1].enabled = False
        ref.invalidate()
        # the served map is the map with that BS off: pixels equal a fresh rendering of that twin
        expect = api_mod.render_heatmap_png(ref.rss_dbm, ref.walkable, ref.covered, c.app.state.ctmap.scale)
        assert (img == np.asarray(Image.open(io.BytesIO(expect)).convert("RGBA"))[::-1]).all()
        assert c.get("/api/health").json()["twin_version"] == out["twin_version"]


@pytest.mark.raytrace
def test_obstacle_on_the_route_moves_it(small_twin_dir, small_twin):
    """Drop an obstacle across the shortest route's middle: the mask blocks it, the re-planned route
    avoids it, the buildings layer shows it; removing it restores the original route."""
    from scipy import ndimage

    t = small_twin
    labels, _ = ndimage.label(t.walkable)
    big = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.argwhere(labels == big)
    s = centre(cells[np.argmin(cells.sum(1))][::-1], t.cell_size)
    d = centre(cells[np.argmax(cells.sum(1))][::-1], t.cell_size)
    files_before = sorted(p.name for p in small_twin_dir.rglob("*"))
    with TestClient(api_mod.create_app(small_twin_dir, allow_anonymous_writes=True)) as c:
        r0 = c.post("/api/route", json={"start": s, "end": d, "objective": "shortest"}).json()
        path = np.asarray(r0["geometry"]["coordinates"])
        mid = path[len(path) // 2]
        box = {"center_m": mid.tolist(), "size_m": [8.0, 8.0, 4.0], "yaw_deg": 0.0}
        out = c.post("/api/twin/events", json={
            "events": [{"type": "add_obstacle", "name": "truck1", "box": box, "material": "metal"}],
            "replan": [{"start": s, "end": d, "objective": "shortest"}]}).json()
        row = out["routes"][0]
        assert row["changed"] is True and row["blocked_cells"] > 0
        new = np.asarray(row["route"]["path"])
        inside = (np.abs(new - mid) < 4.0 - 1e-6).all(axis=1)  # cell centres strictly inside the box
        assert not inside.any()  # the new route stays off the obstacle's footprint
        assert row["delta"]["length_m"] >= 0  # a detour is never shorter than the old shortest route
        rss = c.get("/api/twin/rss", params={"x": mid[0], "y": mid[1]}).json()
        assert rss["walkable"] is False
        kinds = [f["properties"].get("kind") for f in c.get("/api/twin/buildings").json()["features"]]
        assert "obstacle" in kinds
        # remove it again: the original shortest length comes back
        out2 = c.post("/api/twin/events", json={"events": [{"type": "remove_obstacle", "name": "truck1"}]}).json()
        assert out2["twin_version"] == out["twin_version"] + 1
        r2 = c.post("/api/route", json={"start": s, "end": d, "objective": "shortest"}).json()
        assert r2["properties"]["stats"]["length_m"] == pytest.approx(r0["properties"]["stats"]["length_m"])
    assert sorted(p.name for p in small_twin_dir.rglob("*")) == files_before  # in memory only


def test_save_updates_writes_new_versions(synthetic, tmp_path):
    from ctmap.twin.model import Twin

    d = tmp_path / "twin"
    synthetic.copy().save(d)
    bs = synthetic.base_stations[2].name
    with TestClient(api_mod.create_app(d, save_updates=True, allow_anonymous_writes=True)) as c:
        out = c.post("/api/twin/events", json={"events": [{"type": "set_power", "bs": bs, "power_dbm": 33}]}).json()
    saved = Twin.load(d)
    assert saved.version == out["twin_version"] == 2
    assert saved.base_stations[2].power_dbm == 33
    assert [v["version"] for v in saved.versions()] == [1, 2]


def test_rollback_restores_and_is_logged(synthetic):
    t = synthetic.copy()
    with TestClient(api_mod.create_app(twin=t, allow_anonymous_writes=True)) as c:
        p = centre(np.argwhere(t.walkable)[700][::-1], t.cell_size)
        before = c.get("/api/twin/rss", params={"x": p[0], "y": p[1]}).json()
        bs = t.base_stations[0].name
        c.post("/api/twin/events", json={"events": [{"type": "disable_bs", "bs": bs}]})
        assert c.get("/api/twin/rss", params={"x": p[0], "y": p[1]}).json()["per_bs_dbm"] != before["per_bs_dbm"]
        out = c.post("/api/twin/rollback", json={"version": 1}).json()
        assert out["twin_version"] == 3
        assert c.get("/api/twin/rss", params={"x": p[0], "y": p[1]}).json()["per_bs_dbm"] == before["per_bs_dbm"]
        log = c.get("/api/twin/versions").json()["versions"]
        assert [v["version"] for v in log] == [1, 2, 3]
        assert log[1]["event"]["type"] == "disable_bs" and log[2]["event"]["type"] == "rollback"
        for v in (99, 3):  # no such version; the current one
            r = c.post("/api/twin/rollback", json={"version": v})
            assert r.status_code == 400 and r.json()["code"] == "InvalidEvent", r.text
