"""REST API tests: an HTTP client (httpx via Starlette's TestClient) against the real app over a twin
directory saved from the synthetic twin. Results are checked against the Python API and the arrays."""

from __future__ import annotations

import base64
import io
import json
import re

import numpy as np
import pytest

fastapi = pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from ctmap.interfaces import api as api_mod  # noqa: E402
from ctmap.semantic.ask import ask  # noqa: E402
from ctmap.twin.model import Twin  # noqa: E402


@pytest.fixture(scope="module")
def twin_dir(synthetic, tmp_path_factory):
    d = tmp_path_factory.mktemp("api") / "twin"
    synthetic.copy().save(d)
    return d


@pytest.fixture(scope="module")
def twin(twin_dir):
    return Twin.load(twin_dir)


@pytest.fixture(scope="module")
def client(twin_dir):
    with TestClient(api_mod.create_app(twin_dir)) as c:
        yield c


def walkable_point(twin, k):
    """Centre (metres) of the k-th walkable cell in row-major order (negative k counts from the end)."""
    iy, ix = np.argwhere(twin.walkable)[k]
    c = twin.cell_size
    return [float((ix + 0.5) * c), float((iy + 0.5) * c)]


def building_point(twin):
    iy, ix = np.argwhere(~twin.walkable)[len(np.argwhere(~twin.walkable)) // 2]
    return [float((ix + 0.5) * twin.cell_size), float((iy + 0.5) * twin.cell_size)]


def assert_error(resp, status, code):
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert body["code"] == code, body
    assert isinstance(body["message"], str) and len(body["message"]) > 10
    return body


# ----------------------------------------------------------------------------- read-only endpoints
def test_health_and_twin_info(client, twin):
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["twin_version"] == twin.version
    info = client.get("/api/twin").json()
    assert info == json.loads(json.dumps(api_mod.jsonable(twin.info())))
    assert info["grid"] == {"nx": twin.nx, "ny": twin.ny, "cell_size_m": twin.cell_size}


def test_heatmap_png_pixels(client, twin):
    from PIL import Image

    r = client.get("/api/twin/heatmap.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGBA"))
    assert img.shape == (twin.ny, twin.nx, 4)
    north_up = img[::-1]  # image row 0 is the north edge; array row 0 is south
    assert (north_up[~twin.walkable] == api_mod.BUILDING_RGBA).all()
    lo, hi = (float(v) for v in r.headers["X-CTMap-Scale-Dbm"].split(","))
    lut = api_mod.colormap_lut(256)
    # the strongest walkable cell is at (or above) the top of the scale: the last colour of the map
    rss = np.where(twin.walkable, twin.rss_dbm, -np.inf)
    iy, ix = np.unravel_index(np.argmax(rss), rss.shape)
    assert rss[iy, ix] >= hi - 5
    expect = lut[int(round(np.clip((rss[iy, ix] - lo) / (hi - lo), 0, 1) * 255))]
    assert (north_up[iy, ix] == expect).all()
    # one base station's map differs from the best-server map, and an unknown name is a 422
    r1 = client.get("/api/twin/heatmap.png", params={"bs": twin.base_stations[0].name})
    assert r1.status_code == 200 and r1.content != r.content
    body = assert_error(client.get("/api/twin/heatmap.png", params={"bs": "nope"}), 422, "InvalidQuery")
    assert twin.base_stations[0].name in body["message"]


def test_buildings_landmarks_layers(client, twin):
    fc = client.get("/api/twin/buildings").json()
    assert fc["type"] == "FeatureCollection" and isinstance(fc["features"], list)
    lms = client.get("/api/twin/landmarks").json()["landmarks"]
    assert [lm["name"] for lm in lms] == [lm.name for lm in twin.landmarks]
    r = client.get("/api/twin/layers", headers={"Accept-Encoding": "gzip"})
    L = r.json()
    rss = np.frombuffer(base64.b64decode(L["rss_cdbm"]), "<i2").reshape(twin.ny, twin.nx) / 100.0
    assert np.abs(rss - twin.rss_dbm).max() <= 0.005 + 1e-9
    walk = np.frombuffer(base64.b64decode(L["walkable"]), "u1").reshape(twin.ny, twin.nx)
    assert (walk.astype(bool) == twin.walkable).all()
    serving = np.frombuffer(base64.b64decode(L["serving"]), "i1").reshape(twin.ny, twin.nx)
    assert (serving == twin.serving_bs).all()
    assert len(L["colormap"]) == api_mod.COLORMAP_STOPS and L["scale"]["vmin_dbm"] < L["scale"]["vmax_dbm"]
    assert L["stride"] == 1 and L["width_m"] == twin.nx * twin.cell_size


def test_layers_of_a_big_grid_are_sampled(synthetic, monkeypatch):
    monkeypatch.setattr(api_mod.render, "MAX_LAYER_CELLS", 1000)
    t = synthetic
    L = api_mod.layers_payload(t, api_mod.color_scale(t))
    k = L["stride"]
    assert k == int(np.ceil(np.sqrt(t.nx * t.ny / 1000))) and L["nx"] * L["ny"] <= 1000 * 1.5
    rss = np.frombuffer(base64.b64decode(L["rss_cdbm"]), "<i2").reshape(L["ny"], L["nx"]) / 100.0
    iy, ix = 3, 5  # sample (3, 5) is the centre cell of block (3, 5)
    assert rss[iy, ix] == pytest.approx(t.rss_dbm[iy * k + k // 2, ix * k + k // 2], abs=0.006)
    assert L["cell_size_m"] == k * t.cell_size and L["height_m"] == t.ny * t.cell_size


def test_rss_at_point(client, twin):
    x, y = walkable_point(twin, 500)
    r = client.get("/api/twin/rss", params={"x": x, "y": y}).json()
    ix, iy = int(x // twin.cell_size), int(y // twin.cell_size)
    assert r["cell"] == [ix, iy]
    assert r["rss_dbm"] == pytest.approx(float(twin.rss_dbm[iy, ix]))
    assert max(r["per_bs_dbm"].values()) == pytest.approx(r["rss_dbm"], abs=1e-4)
    assert_error(client.get("/api/twin/rss", params={"x": -5, "y": 3}), 400, "OutOfBounds")
    assert_error(client.get("/api/twin/rss", params={"x": "abc", "y": 3}), 422, "InvalidQuery")


# ----------------------------------------------------------------------------- routes
def test_route_feature_matches_python_api(client, twin):
    s, d = walkable_point(twin, 0), walkable_point(twin, -1)
    r = client.post("/api/route", json={"start": s, "end": d, "objective": "inverse-signal"})
    assert r.status_code == 200, r.text
    f = r.json()
    assert f["type"] == "Feature" and f["geometry"]["type"] == "LineString"
    p = f["properties"]
    assert {"objective", "cost", "stats", "snap", "twin_version", "rss_dbm", "distance_m"} <= set(p)
    ref = twin.route(tuple(s), tuple(d), objective="inverse-signal")
    assert np.allclose(f["geometry"]["coordinates"], ref.path_m)
    rd = json.loads(json.dumps(api_mod.jsonable(ref.to_dict())))  # = ctmap route --json
    assert {k: p[k] for k in rd if k != "path"} == {k: v for k, v in rd.items() if k != "path"}
    assert p["cost"] == pytest.approx(ref.cost, rel=1e-12)
    for k, v in ref.stats.items():
        assert p["stats"][k] == pytest.approx(v, rel=1e-9, nan_ok=True), k
    # the path is a valid 8-connected walk over walkable cells from s to d
    cells = np.floor(np.asarray(f["geometry"]["coordinates"]) / twin.cell_size).astype(int)
    assert (np.abs(np.diff(cells, axis=0)).max(axis=1) == 1).all()
    assert twin.walkable[cells[:, 1], cells[:, 0]].all()
    assert np.allclose(f["geometry"]["coordinates"][0], s) and np.allclose(f["geometry"]["coordinates"][-1], d)
    # profile fields: RSS per point from the twin, cumulative distance ending at the route length
    assert np.allclose(p["rss_dbm"], twin.rss_dbm[cells[:, 1], cells[:, 0]], atol=0.01)
    assert p["distance_m"][-1] == pytest.approx(p["stats"]["length_m"], abs=1e-3)


def test_route_within_one_cell_is_a_valid_linestring(client, twin):
    s = walkable_point(twin, 10)
    f = client.post("/api/route", json={"start": s, "end": [s[0] + 0.2, s[1] - 0.2]}).json()
    assert len(f["geometry"]["coordinates"]) == 2 and f["properties"]["stats"]["length_m"] == 0
    assert len(f["properties"]["rss_dbm"]) == len(f["properties"]["distance_m"]) == 2


def test_compare_every_objective(client, twin):
    s, d = walkable_point(twin, 40), walkable_point(twin, -40)
    fc = client.post("/api/compare", json={"start": s, "end": d}).json()
    by = {f["properties"]["objective"]: f["properties"] for f in fc["features"]}
    assert set(by) == set(api_mod.OBJECTIVE_NAMES)
    # exact searches: no route is shorter than `shortest`, none has a stronger weakest cell than `widest`
    lengths = {k: v["stats"]["length_m"] for k, v in by.items()}
    assert min(lengths.values()) == pytest.approx(lengths["shortest"])
    mins = {k: v["stats"]["min_rss_dbm"] for k, v in by.items()}
    assert max(mins.values()) == pytest.approx(mins["widest"])
    sub = client.post("/api/compare", json={"start": s, "end": d, "objectives": ["shortest", "widest"]}).json()
    assert [f["properties"]["objective"] for f in sub["features"]] == ["shortest", "widest"]


def test_route_errors_are_4xx_json(client, twin):
    s = walkable_point(twin, 0)
    inside = building_point(twin)
    body = assert_error(client.post("/api/route", json={"start": inside, "end": s}), 400, "InsideBuilding")
    assert re.search(r"\d", body["message"])  # names the distance to the nearest walkable cell
    snapped = client.post("/api/route", json={"start": inside, "end": s, "snap": True})
    assert snapped.status_code == 200 and snapped.json()["properties"]["snap"]["start_m"] > 0
    assert_error(client.post("/api/route", json={"start": [-10, 5], "end": s}), 400, "OutOfBounds")
    assert_error(client.post("/api/route", json={"start": [1e5, 5], "end": s}), 400, "OutOfBounds")
    assert_error(client.post("/api/route", json={"start": s, "end": s, "objective": "fastest"}), 422, "InvalidQuery")
    assert_error(client.post("/api/route", json={"start": [1], "end": s}), 422, "InvalidQuery")
    assert_error(client.post("/api/route", json={"start": s, "end": s, "colour": 1}), 422, "InvalidQuery")
    assert_error(client.post("/api/route", json={"start": s, "end": s, "threshold_dbm": 900}), 422, "InvalidQuery")
    assert_error(client.post("/api/route", content=b"{not json", headers={"content-type": "application/json"}),
                 422, "InvalidQuery")
    assert_error(client.post("/api/route", content=b'{"start": [NaN, 1], "end": [1, 1]}',
                             headers={"content-type": "application/json"}), 422, "InvalidQuery")
    big = json.dumps({"start": s, "end": s, "pad": "x" * (api_mod.MAX_BODY_BYTES + 10)})
    assert_error(client.post("/api/route", content=big, headers={"content-type": "application/json"}), 413, "TooBig")
    def chunks():  # no Content-Length: the limit still holds
        for _ in range(api_mod.MAX_BODY_BYTES // 1000 + 2):
            yield b" " * 1000

    assert_error(client.post("/api/route", content=chunks(), headers={"content-type": "application/json"}),
                 413, "TooBig")
    small = json.dumps({"start": s, "end": s}).encode()
    ok = client.post("/api/route", content=iter([small[:10], small[10:]]), headers={"content-type": "application/json"})
    assert ok.status_code == 200, ok.text
    assert_error(client.get("/api/nothing-here"), 404, "NotFound")
    assert_error(client.get("/api/route"), 405, "MethodNotAllowed")
    assert_error(client.post("/api/route", json={"start": s, "end": s, "wgs84": True}), 422, "InvalidQuery")


def test_no_route_between_separated_halves(synthetic):
    t = synthetic.copy()
    t.walkable[:, t.nx // 2] = False  # a wall from south to north: two components
    t.invalidate()
    with TestClient(api_mod.create_app(twin=t)) as c:
        ok = np.argwhere(t.walkable)
        left = ok[ok[:, 1] < t.nx // 2][0]
        right = ok[ok[:, 1] > t.nx // 2][-1]
        s = [(left[1] + 0.5) * t.cell_size, (left[0] + 0.5) * t.cell_size]
        d = [(right[1] + 0.5) * t.cell_size, (right[0] + 0.5) * t.cell_size]
        assert_error(c.post("/api/route", json={"start": s, "end": d, "objective": "shortest"}), 404, "NoRoute")


# ----------------------------------------------------------------------------- ask
def test_ask_understood_and_not(client, twin):
    a, b = twin.landmarks[0].name, twin.landmarks[2].name
    r = client.post("/api/ask", json={"query": f"strongest signal route from {a} to {b}"})
    assert r.status_code == 200, r.text
    out = r.json()
    assert {"request", "route", "answer", "warnings"} <= set(out)
    ref = ask(twin, f"strongest signal route from {a} to {b}")
    assert np.allclose(out["route"]["path"], ref["route"]["path"])
    assert_error(client.post("/api/ask", json={"query": "bake me a cake"}), 422, "NotUnderstood")
    assert_error(client.post("/api/ask", json={"query": ""}), 422, "InvalidQuery")
    assert_error(client.post("/api/ask", json={"query": "x" * 600}), 422, "InvalidQuery")


# ----------------------------------------------------------------------------- live updates
def test_events(synthetic):
    t = synthetic.copy()
    with TestClient(api_mod.create_app(twin=t, allow_anonymous_writes=True)) as c:
        bs = t.base_stations[0].name
        ev = {"events": [{"type": "set_power", "bs": bs, "power_dbm": t.base_stations[0].power_dbm - 20}]}
        assert_error(c.post("/api/twin/events", json={"events": [{"type": "explode", "bs": bs}]}), 422, "InvalidQuery")
        assert_error(c.post("/api/twin/events", json={"events": []}), 422, "InvalidQuery")
        s, d = walkable_point(t, 0), walkable_point(t, -1)
        before = c.get("/api/twin/rss", params={"x": s[0], "y": s[1]}).json()
        r = c.post("/api/twin/events", json={**ev, "replan": [{"start": s, "end": d, "objective": "inverse-signal"}]})
        assert r.status_code == 200, r.text
        out = r.json()
        assert out["twin_version"] > out["previous_version"]
        assert c.get("/api/twin").json()["version"] == out["twin_version"]
        after = c.get("/api/twin/rss", params={"x": s[0], "y": s[1]}).json()
        assert after["per_bs_dbm"][bs] == pytest.approx(before["per_bs_dbm"][bs] - 20, abs=1e-3)
        row = out["routes"][0]
        assert row["route"]["twin_version"] == out["twin_version"] and "changed" in row
        again = c.post("/api/route", json={"start": s, "end": d, "objective": "inverse-signal"}).json()
        assert np.allclose(again["geometry"]["coordinates"], row["route"]["path"])  # served = re-planned
        assert again["properties"]["twin_version"] == out["twin_version"]
        assert_error(c.post("/api/twin/events", json={"events": [{"type": "disable_bs", "bs": "nope"}]}), 400,
                     "InvalidEvent")


# ----------------------------------------------------------------------------- page and schema
def test_page_and_every_asset_served_locally(client):
    r = client.get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    html = r.text
    assets = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert any(a.endswith("app.js") for a in assets) and any(a.endswith("style.css") for a in assets)
    for a in assets:
        assert a.startswith("/"), f"asset {a} is not served by the app"
        ra = client.get(a)
        assert ra.status_code == 200, a
        if a.startswith("/vendor/"):  # Leaflet, from npm by scripts/setup.sh: its comments name web sites
            continue
        assert not re.search(r"https?://", ra.text.replace("http://www.w3.org/2000/svg", "")), a
    assert any(a.startswith("/vendor/leaflet/") for a in assets)  # the map library, served by the app


def test_missing_map_library_is_explained(twin_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("CTMAP_WEB_VENDOR", str(tmp_path / "none"))
    with TestClient(api_mod.create_app(twin_dir)) as c:
        body = assert_error(c.get("/vendor/leaflet/dist/leaflet.js"), 404, "MissingDependency")
        assert "scripts/setup.sh" in body["message"]


def test_openapi_lists_the_endpoints(client):
    paths = client.get("/openapi.json").json()["paths"]
    for p in ["/api/health", "/api/twin", "/api/twin/heatmap.png", "/api/twin/buildings", "/api/route",
              "/api/compare", "/api/ask", "/api/twin/events"]:
        assert p in paths, p
    assert "post" in paths["/api/route"] and "get" in paths["/api/twin"]
    assert client.get("/docs").status_code == 404  # its page would load scripts from a CDN


# ----------------------------------------------------------------------------- the snap rule, tiles, places, jobs
COURT = (slice(30, 56), slice(20, 56))  # a building block [iy, ix] ...
YARD = (slice(38, 48), slice(30, 46))  # ... around an enclosed courtyard (10 x 16 cells)


@pytest.fixture(scope="module")
def yard_twin(synthetic):
    """The synthetic twin with a closed block around a courtyard: a walkable area no route reaches."""
    t = synthetic.copy()
    w = t.walkable.copy()
    w[COURT] = False
    w[YARD] = True
    t.walkable = w
    dup = t.landmarks[0]
    t.landmarks = [*t.landmarks, type(dup)(name=dup.name.upper(), kind=dup.kind, position_m=(5.5, 5.5),
                                            cell_m=(5.5, 5.5), aliases=["the first one"])]
    t.invalidate()
    return t


@pytest.fixture(scope="module")
def yard_client(yard_twin):
    with TestClient(api_mod.create_app(twin=yard_twin, allow_anonymous_writes=True)) as c:
        yield c


def main_area(twin):
    from scipy import ndimage

    lab, _ = ndimage.label(twin.walkable)  # 4-connected: the move rule's components
    return lab == np.argmax(np.bincount(lab.ravel())[1:]) + 1


def nearest_main(twin, p):
    """Brute force: the main-area cell centre nearest to p and its distance (the independent reference)."""
    iy, ix = np.nonzero(main_area(twin))
    cx, cy = (ix + 0.5) * twin.cell_size, (iy + 0.5) * twin.cell_size
    d = np.hypot(cx - p[0], cy - p[1])
    k = int(np.argmin(d))
    return [float(cx[k]), float(cy[k])], float(d[k])


def test_snap_moves_courtyard_points_to_the_main_area(yard_client, yard_twin):
    t = yard_twin
    yard = [40.5, 42.5]  # inside the courtyard: walkable, but no route leaves it
    assert t.walkable[42, 40] and not main_area(t)[42, 40]
    street = walkable_point(t, -1)
    body = {"start": yard, "end": street, "objective": "shortest"}
    assert_error(yard_client.post("/api/route", json=body), 404, "NoRoute")  # without snap: separate areas
    r = yard_client.post("/api/route", json={**body, "snap": True})
    assert r.status_code == 200, r.text
    q, d = nearest_main(t, yard)
    f = r.json()
    assert f["properties"]["snap"]["start_m"] == pytest.approx(d, abs=1e-6) and d > 0
    assert f["geometry"]["coordinates"][0] == pytest.approx(q)
    assert f["properties"]["snap"]["end_m"] == 0.0
    # within a radius smaller than the way out, the courtyard point stays where it is: no route
    assert_error(yard_client.post("/api/route", json={**body, "snap": True, "snap_radius": d / 2}), 404, "NoRoute")


def test_snap_endpoint_answers_a_click(yard_client, yard_twin):
    t = yard_twin
    q, d = nearest_main(t, [40.5, 42.5])
    r = yard_client.get("/api/twin/snap", params={"x": 40.5, "y": 42.5})
    assert r.status_code == 200, r.text
    assert r.json()["snapped_m"] == pytest.approx(q) and r.json()["moved_m"] == pytest.approx(d, abs=0.01)
    body = assert_error(yard_client.get("/api/twin/snap", params={"x": 40.5, "y": 42.5, "radius": d / 2}), 404, "NoRoute")
    assert "enclosed" in body["message"] and f"{d:.0f} m" in body["message"]
    assert_error(yard_client.get("/api/twin/snap", params={"x": -400, "y": 10}), 400, "OutOfBounds")
    assert_error(yard_client.get("/api/twin/snap", params={"x": 21.5, "y": 31.5, "snap": False}), 400, "InsideBuilding")
    street = walkable_point(t, -1)  # a street point stays where it is
    r = yard_client.get("/api/twin/snap", params={"x": street[0], "y": street[1]}).json()
    assert r["moved_m"] == 0 and r["snapped_m"] == street


def test_tiles_show_the_layers_at_the_view_resolution(yard_client, yard_twin):
    from PIL import Image

    from ctmap.interfaces.api.render import BUILDING_RGBA, ENCLOSED_RGBA, colormap_lut

    t = yard_twin
    scale = yard_client.get("/api/twin/layers").json()["scale"]
    r = yard_client.get("/api/tiles/best/0/0/-1.png")  # zoom 0: 1 px per metre, x 0..256 m, y 256..0 m
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGBA"))
    assert img.shape == (256, 256, 4)
    lut = colormap_lut(256)
    for ix, iy in [(5, 5), (100, 70), (40, 42), (21, 31), (60, 20)]:
        px = img[255 - iy, ix]  # pixel row r has its centre at y = 256 - r - 0.5
        if not t.walkable[iy, ix]:
            assert tuple(px) == BUILDING_RGBA
        elif main_area(t)[iy, ix] or tuple(px) != ENCLOSED_RGBA:  # enclosed cells are hatched over their colour
            v = (t.rss_dbm[iy, ix] - scale["vmin_dbm"]) / (scale["vmax_dbm"] - scale["vmin_dbm"])
            assert tuple(px) == tuple(lut[int(round(np.clip(v, 0, 1) * 255))])
    assert (img[255 - 42, 30:46] == ENCLOSED_RGBA).all(axis=1).any()  # the courtyard is drawn distinctly
    assert img[100, 200, 3] == 0 and img[0, 0, 3] == 0  # off the map (x > 120 m, y > 90 m): transparent
    # zoom -1: 2 m per pixel, the whole map in one tile
    img2 = np.asarray(Image.open(io.BytesIO(yard_client.get("/api/tiles/best/-1/0/-1.png").content)).convert("RGBA"))
    assert (img2[:, :60, 3] > 0).sum() == 45 * 60 and img2[255 - 22, 10].tolist() == img[255 - 45, 21].tolist()
    cov = np.asarray(Image.open(io.BytesIO(yard_client.get("/api/tiles/coverage/0/0/-1.png?t=-60").content)).convert("RGBA"))
    iy, ix = np.argwhere(main_area(t) & t.covered)[0]
    want = (34, 160, 90, 255) if t.rss_dbm[iy, ix] >= -60 else (220, 60, 60, 255)
    assert tuple(cov[255 - iy, ix]) == want
    assert yard_client.get(f"/api/tiles/{t.base_stations[1].name}/0/0/-1.png").status_code == 200
    assert_error(yard_client.get("/api/tiles/nope/0/0/-1.png"), 422, "InvalidQuery")
    assert_error(yard_client.get("/api/tiles/best/40/0/-1.png"), 422, "InvalidQuery")


def test_places_match_tolerantly_and_merge_duplicates(yard_client, yard_twin):
    t = yard_twin
    first = t.landmarks[0].name
    all_ = yard_client.get("/api/places", params={"limit": 2000}).json()["places"]
    names = [p["name"].lower() for p in all_]
    assert len(names) == len(set(names)) == len({lm.name.lower() for lm in t.landmarks})
    assert next(p for p in all_ if p["name"].lower() == first.lower())["count"] == 2
    for q in (first.lower(), "the " + first, first[:-1] + " " + first[-1].lower(), "the first one"):
        r = yard_client.get("/api/places", params={"q": q}).json()
        assert r["match"] is not None and r["match"]["name"].lower() == first.lower(), (q, r)
    r = yard_client.get("/api/places", params={"q": "nowhere street 99"}).json()
    assert r["match"] is None and "no place" in r["message"]


def test_background_update_reports_progress_then_its_answer(yard_client, yard_twin):
    import time

    bs = yard_twin.base_stations[0]
    v0 = yard_client.get("/api/health").json()["twin_version"]
    start, end = walkable_point(yard_twin, 0), walkable_point(yard_twin, -1)
    r = yard_client.post("/api/twin/events?background=true", json={
        "events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 3}],
        "replan": [{"start": start, "end": end, "objective": "shortest"}]})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["stage"] in ("queued", "tracing", "replanning", "done") and 0 <= job["fraction"] <= 1
    seen = []
    for _ in range(200):
        job = yard_client.get(f"/api/twin/jobs/{job['id']}").json()
        seen.append(job["fraction"])
        if job["done"]:
            break
        time.sleep(0.05)
    assert job["done"] and job["stage"] == "done" and job["error"] is None
    assert seen == sorted(seen) and job["fraction"] == 1.0
    assert job["result"]["twin_version"] == v0 + 1 and len(job["result"]["routes"]) == 1
    assert yard_client.get("/api/health").json()["twin_version"] == v0 + 1
    bad = yard_client.post("/api/twin/events?background=true", json={"events": [{"type": "set_power", "bs": "nope", "power_dbm": 1}]})
    assert_error(bad, 400, "InvalidEvent")  # a bad event is refused at once, not as a failed job
    assert_error(yard_client.get("/api/twin/jobs/u999"), 422, "InvalidQuery")
