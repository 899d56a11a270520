"""Credentials for writes, cost limits, the per-request snapshot and the access log, in process.

Every write without a valid token is refused (missing, malformed, wrong; no token configured), reads
need none, the OpenAPI schema declares the scheme, the rate limit answers 429 with Retry-After, the
search budget answers 422 TooExpensive, and the access log holds no token."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from ctmap.errors import InvalidInput
from ctmap.interfaces import api as api_mod
from ctmap.interfaces.api.limits import RateLimiter, searches_of
from ctmap.interfaces.api.security import WRITE_ROUTES, load_tokens

TOKEN = "s3cret-token-for-tests-0123456789"
READ_POSTS = {"/api/route", "/api/compare", "/api/ask"}  # POST endpoints that change nothing


def pts(t):
    cells = np.argwhere(t.walkable)
    c = t.cell_size
    return ([(cells[0][1] + 0.5) * c, (cells[0][0] + 0.5) * c], [(cells[-1][1] + 0.5) * c, (cells[-1][0] + 0.5) * c])


def event(t, dp=-5):
    bs = t.base_stations[0]
    return {"events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm + dp}]}


@pytest.fixture()
def twin(synthetic):
    return synthetic.copy()


def test_every_write_needs_a_valid_token(twin, tmp_path):
    log = tmp_path / "access.jsonl"
    with TestClient(api_mod.create_app(twin=twin, tokens=[TOKEN], access_log=log)) as c:
        s, d = pts(twin)
        for path, body in (("/api/twin/events", event(twin)), ("/api/twin/rollback", {"version": 1})):
            for headers, why in (({}, "needs"), ({"Authorization": "Basic " + TOKEN}, "malformed"),
                                 ({"Authorization": "Bearer"}, "malformed"), ({"Authorization": TOKEN}, "malformed"),
                                 ({"Authorization": "Bearer " + TOKEN + "x"}, "not one"),
                                 ({"Authorization": "Bearer " + TOKEN[:-1]}, "not one")):
                r = c.post(path, json=body, headers=headers)
                assert r.status_code == 401, (path, headers, r.text)
                assert r.json()["code"] == "Unauthorized" and why in r.json()["message"]
                assert r.headers["www-authenticate"].startswith("Bearer")
            # refused before the body is read: a malformed body without a token is still 401
            assert c.post(path, content=b"{not json", headers={"content-type": "application/json"}).status_code == 401
        assert c.get("/api/health").json()["twin_version"] == 1  # nothing changed
        # reads need no token
        assert c.post("/api/route", json={"start": s, "end": d, "objective": "shortest"}).status_code == 200
        assert c.get("/api/twin/versions").status_code == 200
        h = c.get("/api/health").json()
        assert h["writes"] == "token" and h["writes_enabled"] is True and h["ready"] is True
        ok = c.post("/api/twin/events", json=event(twin), headers={"Authorization": f"Bearer {TOKEN}"})
        assert ok.status_code == 200, ok.text
        assert ok.json()["twin_version"] == 2 and ok.headers["x-ctmap-twin-version"] == "2"
        assert c.post("/api/twin/rollback", json={"version": 1},
                      headers={"Authorization": f"bearer  {TOKEN} "}).status_code == 200  # scheme is case-blind
    text = log.read_text()
    assert TOKEN not in text and TOKEN[:8] not in text  # no token, nor part of it, in the log
    recs = [json.loads(line) for line in text.splitlines()]
    assert {"request_id", "route", "status", "latency_ms", "twin_version", "worker"} <= set(recs[0])
    assert [r["status"] for r in recs if r["route"] == "/api/twin/events"][-1] == 200
    assert len({r["request_id"] for r in recs}) == len(recs)


def test_no_token_configured_means_writes_disabled(twin):
    with TestClient(api_mod.create_app(twin=twin)) as c:
        for path, body in (("/api/twin/events", event(twin)), ("/api/twin/rollback", {"version": 1})):
            for headers in ({}, {"Authorization": f"Bearer {TOKEN}"}):
                r = c.post(path, json=body, headers=headers)
                assert r.status_code == 403 and r.json()["code"] == "WritesDisabled", r.text
                assert "--token-file" in r.json()["message"]
        h = c.get("/api/health").json()
        assert h["writes"] == "off" and h["writes_enabled"] is False
    with TestClient(api_mod.create_app(twin=twin, allow_anonymous_writes=True)) as c:
        assert c.post("/api/twin/events", json=event(twin)).status_code == 200
        assert c.get("/api/health").json()["writes"] == "anonymous"


def test_every_post_route_is_a_declared_write_or_a_read(twin):
    app = api_mod.create_app(twin=twin, tokens=[TOKEN])
    def routes(rs):
        for r in rs:
            if hasattr(r, "original_router"):  # a router included with include_router
                yield from routes(r.original_router.routes)
            else:
                yield r

    posts = {r.path for r in routes(app.routes) if "POST" in getattr(r, "methods", ())}
    assert READ_POSTS <= posts
    assert posts - READ_POSTS == {p for _, p in WRITE_ROUTES}
    schema = TestClient(app).get("/openapi.json").json()
    assert schema["components"]["securitySchemes"]["bearerAuth"] == {
        "type": "http", "scheme": "bearer", "description": schema["components"]["securitySchemes"]["bearerAuth"]["description"]}
    for _, p in WRITE_ROUTES:
        op = schema["paths"][p]["post"]
        assert op["security"] == [{"bearerAuth": []}] and {"401", "403", "429"} <= set(op["responses"])
    assert "security" not in schema["paths"]["/api/route"]["post"]


def test_token_file_and_env(tmp_path):
    f = tmp_path / "tokens"
    f.write_text(f"# comment\n{TOKEN}\n\n{TOKEN}-two\n")
    assert load_tokens(f, env={}) == (TOKEN, TOKEN + "-two")
    assert load_tokens(None, env={"CTMAP_API_TOKEN": TOKEN}) == (TOKEN,)
    assert load_tokens(None, env={}) == ()
    for bad in ("short", "has space inside the token"):
        f.write_text(bad + "\n")
        with pytest.raises(InvalidInput):
            load_tokens(f, env={})
    with pytest.raises(InvalidInput):
        load_tokens(tmp_path / "missing", env={})
    with pytest.raises(InvalidInput):
        api_mod.serve(tmp_path, host="0.0.0.0", allow_anonymous_writes=True)  # refused before loading


def test_rate_limit_answers_429_with_retry_after(twin):
    with TestClient(api_mod.create_app(twin=twin, rate_limit=2.0)) as c:  # burst of 4, then 2 per second
        codes = [c.get("/api/twin/landmarks").status_code for _ in range(8)]
        assert codes[:4] == [200] * 4 and 429 in codes[4:]
        r = c.get("/api/twin/landmarks")
        assert r.status_code == 429 and r.json()["code"] == "RateLimited"
        assert int(r.headers["retry-after"]) >= 1
        assert c.get("/api/health").status_code == 200  # monitoring is not counted


def test_token_bucket_against_a_clock():
    now = [0.0]
    rl = RateLimiter(5.0, clock=lambda: now[0])  # burst 10
    assert [rl.take("a") for _ in range(10)] == [None] * 10
    wait = rl.take("a")
    assert wait == pytest.approx(0.2)  # one token comes back after 1/5 s
    assert rl.take("b") is None  # another client has its own bucket
    now[0] += 0.2
    assert rl.take("a") is None and rl.take("a") is not None


def test_search_budget_refuses_what_would_cost_too_much(twin):
    walkable = int(twin.walkable.sum())
    s, d = pts(twin)
    budget = walkable * 3  # a route fits (1 search), a compare of every objective does not (7)
    assert searches_of(["shortest"], None) == 1 and searches_of(api_mod.OBJECTIVE_NAMES, None) == 7
    with TestClient(api_mod.create_app(twin=twin, max_search_cells=budget)) as c:
        assert c.post("/api/route", json={"start": s, "end": d}).status_code == 200
        r = c.post("/api/compare", json={"start": s, "end": d})
        assert r.status_code == 422 and r.json()["code"] == "TooExpensive", r.text
        assert "fewer objectives" in r.json()["message"]
        assert c.post("/api/compare", json={"start": s, "end": d, "objectives": ["shortest", "widest"]}).status_code == 200
        r = c.post("/api/route", json={"start": s, "end": d, "objective": "balanced", "max_detour": 0.2})
        assert r.status_code == 422 and "max_detour" in r.json()["message"]


def test_wall_time_budget(twin):
    s, d = pts(twin)
    with TestClient(api_mod.create_app(twin=twin, request_timeout=1e-4)) as c:
        r = c.post("/api/compare", json={"start": s, "end": d})
        assert r.status_code == 422 and r.json()["code"] == "TooExpensive" and "wall time" in r.json()["message"]
        r = c.post("/api/ask", json={"query": f"strongest signal from ({s[0]}, {s[1]}) to ({d[0]}, {d[1]})"})
        assert r.status_code == 422 and r.json()["code"] == "TooExpensive", r.text  # words are bounded too
    with TestClient(api_mod.create_app(twin=twin, max_search_cells=int(twin.walkable.sum()) - 1)) as c:
        r = c.post("/api/ask", json={"query": f"strongest signal from ({s[0]}, {s[1]}) to ({d[0]}, {d[1]})"})
        assert r.status_code == 422 and r.json()["code"] == "TooExpensive", r.text
    with TestClient(api_mod.create_app(twin=twin)) as c:
        r = c.post("/api/ask", json={"query": f"strongest signal from ({s[0]}, {s[1]}) to ({d[0]}, {d[1]})"})
        assert r.status_code == 200, r.text


def test_answers_carry_the_version_they_were_computed_on(twin):
    s, d = pts(twin)
    with TestClient(api_mod.create_app(twin=twin, tokens=[TOKEN])) as c:
        for v in (1, 2, 3):
            r = c.post("/api/route", json={"start": s, "end": d})
            assert r.headers["x-ctmap-twin-version"] == str(v) == str(r.json()["properties"]["twin_version"])
            assert r.headers["x-ctmap-worker"].isdigit() and r.headers["x-request-id"]
            assert c.get("/api/twin/heatmap.png").headers["x-ctmap-twin-version"] == str(v)
            up = c.post("/api/twin/events", json=event(twin, dp=-v), headers={"Authorization": f"Bearer {TOKEN}"})
            assert up.headers["x-ctmap-twin-version"] == str(up.json()["twin_version"]) == str(v + 1)


def test_workers_sharing_a_directory_follow_one_log(synthetic, tmp_path):
    """Two apps over one twin directory (as two workers): a write through either is served by both,
    a worker that is behind catches up before it writes, and the log on disk stays linear."""
    import time

    from ctmap.interfaces.api.follow import FOLLOW_DELAY_S, catch_up
    from ctmap.twin.live import LiveTwin
    from ctmap.twin.model import Twin

    d = tmp_path / "twin"
    synthetic.copy().save(d)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    # B polls slowly, so that it is still behind when it takes the second write
    a = api_mod.create_app(d, shared_log=True, tokens=[TOKEN], workers=2, follow_interval=0.05)
    b = api_mod.create_app(d, shared_log=True, tokens=[TOKEN], workers=2, follow_interval=3600)
    with TestClient(a) as ca, TestClient(b) as cb:
        bs = synthetic.base_stations[0]
        r = ca.post("/api/twin/events", headers=auth,
                    json={"events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 4}]})
        assert r.status_code == 200 and r.json()["twin_version"] == 2
        assert cb.get("/api/health").json()["twin_version"] == 1  # B has not looked yet
        r = cb.post("/api/twin/events", headers=auth, json={"events": [{"type": "disable_bs", "bs": bs.name}]})
        assert r.status_code == 200 and r.json()["twin_version"] == 3 and r.json()["previous_version"] == 2
        info = cb.get("/api/twin").json()  # B caught up first: version 3 holds both changes
        assert info["base_stations"][0]["power_dbm"] == bs.power_dbm - 4 and info["base_stations"][0]["enabled"] is False
        for _ in range(int(FOLLOW_DELAY_S / 0.05)):
            if ca.get("/api/health").json()["twin_version"] == 3:
                break
            time.sleep(0.05)
        assert ca.get("/api/twin").json() == info  # A follows B's write
        assert not catch_up(b.state.ctmap)  # nothing newer on disk
    assert Twin.load(d).version == 3
    assert [v["version"] for v in LiveTwin(d).versions()] == [1, 2, 3]
