"""The API over the small ray-traced twin (real OSM footprints, georeferenced): WGS84 geometry on
request, building footprints, landmarks, and words -> route through /api/ask."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from ctmap.interfaces import api as api_mod


@pytest.fixture(scope="module")
def client(small_twin_dir):
    with TestClient(api_mod.create_app(small_twin_dir)) as c:
        yield c


def largest_area_cells(twin):
    from scipy import ndimage

    labels, _ = ndimage.label(twin.walkable)
    return np.argwhere(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)


def test_wgs84_on_request(client, small_twin):
    t = small_twin
    cells = largest_area_cells(t)
    a, b = cells[0], cells[-1]
    s, d = [(a[1] + 0.5) * t.cell_size, (a[0] + 0.5) * t.cell_size], [(b[1] + 0.5) * t.cell_size, (b[0] + 0.5) * t.cell_size]
    f = client.post("/api/route", json={"start": s, "end": d, "objective": "shortest", "wgs84": True}).json()
    ll = np.asarray(f["properties"]["wgs84"]["coordinates"])
    local = np.asarray(f["geometry"]["coordinates"])
    assert ll.shape == local.shape
    assert np.allclose(ll, t.local_to_wgs84(local), atol=1e-9)
    # central Helsinki, independently of the twin: about 60.17 N, 24.94 E
    assert (np.abs(ll[:, 0] - 24.94) < 0.02).all() and (np.abs(ll[:, 1] - 60.17) < 0.01).all()
    # a metre east in the local frame is a metre east on the ground (UTM scale ~1 within 0.1%)
    from pyproj import Geod

    _, _, dist = Geod(ellps="WGS84").inv(ll[0, 0], ll[0, 1], ll[-1, 0], ll[-1, 1])
    assert dist == pytest.approx(float(np.hypot(*(local[-1] - local[0]))), rel=2e-3)


def test_buildings_and_landmarks(client, small_twin):
    fc = client.get("/api/twin/buildings").json()
    assert len(fc["features"]) > 10
    assert all(f["geometry"]["type"] in ("Polygon", "MultiPolygon") for f in fc["features"])
    lms = client.get("/api/twin/landmarks").json()["landmarks"]
    assert len(lms) == len(small_twin.landmarks) > 0


def test_ask_in_words_on_real_twin(client, small_twin):
    t = small_twin
    area = {tuple(c) for c in largest_area_cells(t).tolist()}
    names = [lm.name for lm in t.landmarks
             if (int(lm.cell_m[1] // t.cell_size), int(lm.cell_m[0] // t.cell_size)) in area]
    assert len(names) >= 2
    q = f"from {names[0]} to {names[-1]} with the strongest signal"
    r = client.post("/api/ask", json={"query": q})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["request"]["objective"] in api_mod.OBJECTIVE_NAMES and out["answer"]
    ref = t.route(tuple(out["request"]["start"]), tuple(out["request"]["end"]), objective=out["request"]["objective"])
    assert np.allclose(out["route"]["path"], ref.path_m)  # the answer's route is the planner's route
