"""Browser test: the web map (Leaflet, served by the app from npm) in headless Chromium (Debian's
system browser, driven by Playwright) against a real uvicorn server on 127.0.0.1 over the small
ray-traced twin.

It clicks two points on the map and checks the route drawn and its statistics (against the API),
compare mode, the readout at the cursor, the legend, 20 random clicked pairs (each routes or is
answered at once), clicks outside the map and deep in a building (refused, nothing set), a fuzzy
place name, the phone layout with touch, the accessibility check (axe-core, from npm), the layer
switch, and an obstacle drop's progress; it saves a screenshot per viewport to ``$CTMAP_TEST_OUTPUT``
(default ``tmp/test-output/`` in the repository; ``docs/screenshots/`` holds copies).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
OUTPUT = Path(os.environ.get("CTMAP_TEST_OUTPUT", Path(__file__).resolve().parents[1] / "tmp" / "test-output"))


VENDOR = Path(os.environ.get("CTMAP_WEB_VENDOR") or Path(__file__).resolve().parents[1] / ".web-vendor") / "node_modules"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def live_server(app):
    """Serve ``app`` with a real uvicorn server on a free loopback port; yields its base URL."""
    import uvicorn

    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", access_log=False))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    url = f"http://127.0.0.1:{port}"
    for _ in range(400):
        try:
            if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.05)
    try:
        yield url
    finally:
        srv.should_exit = True
        th.join(timeout=30)


@pytest.fixture(scope="module")
def server(small_twin_dir):
    """A real uvicorn server over the small twin, on a free loopback port; yields its base URL."""
    from ctmap.interfaces.api import create_app

    with live_server(create_app(small_twin_dir, allow_anonymous_writes=True)) as url:
        yield url


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists() or shutil.which("chromium") is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    if not (VENDOR / "leaflet" / "dist" / "leaflet.js").exists():
        pytest.skip("the web map's libraries are not installed: run scripts/setup.sh (npm install of leaflet, axe-core)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def screen_of(page, x, y):
    """Page coordinates (CSS px) of world point (x, y) metres, from the Leaflet map's own transform."""
    return tuple(page.evaluate("([x, y]) => window.ctmap.screenOf(x, y)", [x, y]))


def open_page(browser, server, width, height, **context):
    ctx = browser.new_context(viewport={"width": width, "height": height}, **context)
    page = ctx.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" and "404" not in m.text else None)
    page.goto(server + "/")
    page.wait_for_selector("body[data-state=ready]", timeout=60_000)
    page.wait_for_function("() => document.querySelectorAll('.leaflet-tile-loaded').length > 0", timeout=30_000)
    return page, errors


def main_cells(t):
    from scipy import ndimage

    labels, _ = ndimage.label(t.walkable)  # 4-connected areas: the move rule's components
    main = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
    return main, np.argwhere(main)


def centre(t, cell):
    return ((cell[1] + 0.5) * t.cell_size, (cell[0] + 0.5) * t.cell_size)


def click_and_wait(page, x, y, role):
    """Click world point (x, y); wait until the page set the start (or planned, for the end) or said
    why not: the answer comes at that click, never only after a second one."""
    page.evaluate("() => { window.__s = JSON.stringify(window.ctmap.start); window.ctmap.refused = null; "
                  "document.getElementById('toast').hidden = true; }")
    page.mouse.click(*screen_of(page, x, y))
    done = ("JSON.stringify(window.ctmap.start) !== window.__s" if role == "start"
            else "window.ctmap.routes.length > 0 && !window.ctmap.busy")
    page.wait_for_function(f"() => window.ctmap.refused || !document.getElementById('toast').hidden || ({done})",
                           timeout=10_000)


def test_click_two_points_route_and_stats(server, browser, small_twin):
    t = small_twin
    page, errors = open_page(browser, server, 1400, 900)
    main, cells = main_cells(t)
    score = cells[:, 0] + cells[:, 1]
    pa, pb = centre(t, cells[np.argmin(score)]), centre(t, cells[np.argmax(score)])
    click_and_wait(page, *pa, "start")
    click_and_wait(page, *pb, "end")
    page.wait_for_selector("#stats-table tr[data-metric=length_m]", timeout=60_000)
    routes = page.evaluate("() => window.ctmap.routes.map(r => [r.objective, r.feature.geometry.coordinates.length])")
    assert len(routes) == 1 and routes[0][0] == "inverse-signal" and routes[0][1] > 10
    shown = float(page.locator("#stats-table tr[data-metric=length_m] td").nth(1).inner_text())
    ref = httpx.post(server + "/api/route", json={"start": page.evaluate("() => window.ctmap.start"),
                                                   "end": page.evaluate("() => window.ctmap.end"),
                                                   "objective": "inverse-signal", "snap": True, "snap_radius": 50,
                                                   "mode": "network"}).json()
    # the twin has a street network: the page routes along the streets by default and says how
    assert page.locator("#way-select").input_value() == "network" and page.locator("#way-row").is_visible()
    steps = page.locator("#directions-list li")
    assert steps.count() == len(ref["properties"]["instructions"]) and "Arrive" in steps.last.inner_text()
    assert page.locator(".leaflet-control-layers-overlays label", has_text="Streets").count() == 1
    page.select_option("#way-select", "grid")  # the same pair over any walkable cell: no directions
    page.wait_for_function("() => !window.ctmap.busy && window.ctmap.routes.length === 1 && "
                           "!window.ctmap.routes[0].feature.properties.instructions", timeout=30_000)
    assert page.locator("#directions-card").is_hidden()
    page.select_option("#way-select", "network")
    page.wait_for_selector("#directions-card:not([hidden])", timeout=30_000)
    assert shown == pytest.approx(ref["properties"]["stats"]["length_m"], abs=0.05)
    assert page.locator("#stats-table tr[data-metric=mean_rss_dbm]").get_attribute("title")  # rows explain themselves
    assert "Objective cost" not in page.locator("#stats-table").inner_text()
    assert "(inverse-signal)" not in page.locator("#objective-select").inner_text()  # objectives in words

    # the route is drawn: the route's own SVG path (its colour) lies under the route's middle point
    mid = ref["geometry"]["coordinates"][len(ref["geometry"]["coordinates"]) // 2]
    hit = page.evaluate("([x, y]) => document.elementsFromPoint(x, y).map(e => e.getAttribute('class') || '').join(' ')",
                        list(screen_of(page, *mid)))
    assert "route-inverse-signal" in hit
    assert page.locator("path.route-inverse-signal").get_attribute("stroke") == "#22d3ee"

    # compare mode: the shortest and the strongest-signal routes, side by side in the table
    page.click("#mode-compare")
    page.wait_for_selector("#stats-table th[data-objective=shortest]", timeout=60_000)
    visible = page.evaluate("() => window.ctmap.routes.filter(r => r.visible).map(r => r.objective)")
    assert sorted(visible) == ["inverse-signal", "shortest"]
    for row in ("mean_rss_dbm", "cum_power_ratio"):  # the numbers shown are the API's numbers
        cells_txt = page.locator(f"#stats-table tr[data-metric={row}] td").all_inner_texts()[1:]
        assert len(cells_txt) == 2 and all(c.replace(".", "").replace("-", "").isdigit() for c in cells_txt)
    assert page.locator("#stats-table thead th").count() - 1 == 2  # one column per route shown
    assert page.locator("#route-toggles .chip").count() == 6  # every objective can be switched on
    page.click("#route-toggles .chip[data-objective=widest]")
    page.wait_for_selector("#stats-table th[data-objective=widest]")
    page.click("#route-toggles .chip[data-objective=widest]")
    page.wait_for_selector("#stats-table th[data-objective=widest]", state="detached")

    # hovering: the RSS at the cursor equals the twin's; a building says so and nothing else
    iy, ix = cells[len(cells) // 3]
    page.mouse.move(*screen_of(page, *centre(t, (iy, ix))))
    tip = page.locator("#tooltip")
    tip.wait_for(state="visible")
    if t.covered[iy, ix]:
        assert f"{t.rss_dbm[iy, ix]:.1f} dBm" in tip.inner_text()
    by, bx = np.argwhere(~t.walkable)[len(np.argwhere(~t.walkable)) // 2]
    page.mouse.move(*screen_of(page, *centre(t, (by, bx))))
    page.wait_for_function("() => document.getElementById('tooltip').innerText.includes('building')")
    assert "no signal" not in tip.inner_text() and "dBm" not in tip.inner_text()
    ey, ex = np.argwhere(t.walkable & ~main)[0]
    page.mouse.move(*screen_of(page, *centre(t, (ey, ex))))
    page.wait_for_function("() => document.getElementById('tooltip').innerText.includes('enclosed area')")

    # the legend matches the map: enclosed areas and landmarks are listed, the colour bar reads in dBm
    legend = page.locator(".legend").inner_text()
    assert "enclosed area" in legend and "landmark" in legend
    ticks = page.evaluate("() => window.ctmap.colorbarTicks")
    assert ticks and all(v < 0 for v in ticks)  # e.g. "-100", never "100"
    names = {lm.name.lower() for lm in t.landmarks}
    assert page.locator("path.landmark").count() == len(names)
    page.locator("path.landmark").first.hover(force=True)
    page.wait_for_selector(".leaflet-tooltip")
    assert page.locator(".leaflet-tooltip").last.inner_text().split(" · ")[0].lower() in names

    # live update: switch the first BS off; the twin version goes up and the shown routes are re-planned
    v0 = page.evaluate("() => window.ctmap.info.version")
    page.locator("#bs-table .switch span").first.click()
    page.wait_for_selector("#event-log div", timeout=60_000)
    assert page.evaluate("() => window.ctmap.info.version") == v0 + 1
    assert page.evaluate("() => window.ctmap.info.base_stations[0].enabled") is False
    log = page.locator("#event-log div").first.inner_text()
    assert "off" in log and "re-plan" in log
    assert page.evaluate("() => window.ctmap.routes[0].feature.properties.twin_version") == v0 + 1
    page.click("#undo-btn")  # undo: the maps of v0 come back, as a new version
    page.wait_for_function("() => document.querySelectorAll('#event-log div').length === 2", timeout=60_000)
    assert page.evaluate("() => window.ctmap.info.version") == v0 + 2
    assert page.evaluate("() => window.ctmap.info.base_stations[0].enabled") is True
    assert "undo" in page.locator("#event-log div").first.inner_text()

    pbox = page.locator("#profile").bounding_box()  # the profile's linked marker, for the screenshot
    page.mouse.move(pbox["x"] + pbox["width"] * 0.55, pbox["y"] + pbox["height"] / 2)
    page.evaluate("() => { document.querySelector('.side').scrollTop = 0; }")
    OUTPUT.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(OUTPUT / "desktop.png"))
    assert (OUTPUT / "desktop.png").stat().st_size > 20_000
    assert not errors, errors
    page.close()


def test_twenty_random_clicked_pairs_route_or_say_why_at_once(server, browser, small_twin):
    """Points drawn uniformly over the whole map (streets, buildings and enclosed courtyards alike):
    every pair routes or is answered at the click that cannot be used, and at least 19 of 20 route."""
    t = small_twin
    page, errors = open_page(browser, server, 1400, 900)
    rng = np.random.default_rng(23)
    W, H = t.nx * t.cell_size, t.ny * t.cell_size
    routed, refused, kinds, hints = 0, [], set(), []
    main, _ = main_cells(t)
    for _ in range(20):
        pa, pb = rng.uniform([0, 0], [W, H]), rng.uniform([0, 0], [W, H])
        for p in (pa, pb):
            ix, iy = int(p[0] // t.cell_size), int(p[1] // t.cell_size)
            kinds.add("street" if main[iy, ix] else "enclosed" if t.walkable[iy, ix] else "building")
        page.click("#clear-btn")
        click_and_wait(page, *pa, "start")
        if page.evaluate("() => window.ctmap.refused"):
            refused.append(page.locator("#toast").inner_text())
            continue
        click_and_wait(page, *pb, "end")
        if page.evaluate("() => window.ctmap.routes.length") > 0:
            routed += 1
            hints.append(page.locator("#mode-hint").inner_text())
        else:
            refused.append(page.locator("#toast").inner_text())
    assert routed >= 19, refused
    assert kinds == {"street", "enclosed", "building"}  # the draw met every kind of place
    assert any(re.search(r"snapped \d+\.\d m to the streets", h) for h in hints), hints  # the snap distance is shown
    for msg in refused:  # specific: says where the point is and what to do, no internal code word
        assert ("enclosed" in msg or "building" in msg or "outside" in msg) and "NoRoute" not in msg, msg
    assert not errors, errors
    page.close()


def test_outside_or_deep_building_clicks_set_nothing(server, browser, small_twin):
    t = small_twin
    page, _ = open_page(browser, server, 1400, 900)
    H = t.ny * t.cell_size
    click_and_wait(page, -3.0, H / 2, "start")
    assert page.evaluate("() => window.ctmap.start") is None
    msg = page.locator("#toast").inner_text()
    assert "outside the map" in msg and "Nothing was set" in msg and "OutOfBounds" not in msg
    # deep in a building (beyond a 3 m snap radius): refused at the click, with the distance
    from scipy import ndimage

    d = ndimage.distance_transform_edt(~t.walkable)  # metres (1 m cells) to the nearest walkable cell
    iy, ix = np.unravel_index(np.argmax(d), d.shape)
    assert d[iy, ix] > 4
    page.fill("#snap-radius", "3")
    click_and_wait(page, *centre(t, (iy, ix)), "start")
    assert page.evaluate("() => window.ctmap.start") is None
    msg = page.locator("#toast").inner_text()
    assert "inside a building" in msg and "m away" in msg and "InsideBuilding" not in msg
    page.close()


def test_chat_and_fuzzy_typed_places(server, browser, small_twin):
    t = small_twin
    main, _ = main_cells(t)
    names = [lm.name for lm in t.landmarks if main[int(lm.cell_m[1] // t.cell_size), int(lm.cell_m[0] // t.cell_size)]]
    page, _ = open_page(browser, server, 1400, 900)
    page.fill("#chat-input", f"strongest signal from {names[0]} to {names[-1]}")
    page.click("#chat-send")
    page.wait_for_function("() => window.ctmap.routes.length === 1", timeout=60_000)
    answer = page.locator("#chat-log .msg.bot").last.inner_text()
    assert len(answer) > 20 and "…" != answer.strip()
    assert "m," in page.locator("#mode-hint").inner_text()  # the hint line follows the Ask box's route
    r = page.evaluate("() => window.ctmap.routes[0].feature")
    assert len(r["geometry"]["coordinates"]) > 5
    assert all(v is not None for v in r["properties"]["rss_dbm"])  # profile sampled from the grid
    # place boxes match tolerantly, on the server, with the Ask box's matcher
    page.fill("#start-input", "the " + names[0].lower())
    page.fill("#end-input", names[-1].upper())
    page.select_option("#objective-select", "shortest")
    page.wait_for_function("() => window.ctmap.routes.length === 1 && window.ctmap.routes[0].objective === 'shortest'",
                           timeout=60_000)
    lm = {l.name: l for l in t.landmarks}
    assert page.evaluate("() => window.ctmap.start") == pytest.approx(list(lm[names[0]].cell_m))
    page.fill("#end-input", "nowhere-street 99")
    page.press("#end-input", "Enter")
    page.wait_for_selector("#toast:not([hidden])")
    assert "place this map knows" in page.locator("#toast").inner_text()
    # a later success clears the old message
    page.fill("#end-input", names[-1])
    page.press("#end-input", "Enter")
    page.wait_for_selector("#toast", state="hidden", timeout=30_000)
    # nonsense is answered in plain words with an example, and nothing crashes
    page.fill("#chat-input", "bake me a cake")
    page.click("#chat-send")
    page.wait_for_selector("#chat-log .msg.err", timeout=60_000)
    err = page.locator("#chat-log .msg.err").last.inner_text()
    assert "NotUnderstood" not in err and "could not read" in err and "for example" in err
    page.close()


def test_phone_layout_touch_and_accessibility(server, browser, small_twin):
    t = small_twin
    page, errors = open_page(browser, server, 420, 800, has_touch=True, is_mobile=True)
    box = page.locator("#map").bounding_box()
    card = page.locator("#route-card").bounding_box()
    assert box["height"] >= 0.55 * 800 and box["y"] >= 0 and box["y"] + box["height"] <= 800
    assert box["y"] + box["height"] <= card["y"]  # the map comes above the cards
    _, cells = main_cells(t)
    score = cells[:, 0] + cells[:, 1]
    for cell, role in ((cells[np.argmin(score)], "start"), (cells[np.argmax(score)], "end")):
        page.touchscreen.tap(*screen_of(page, *centre(t, cell)))
        page.wait_for_function("() => window.ctmap.start" if role == "start" else "() => window.ctmap.routes.length === 1",
                               timeout=30_000)
    page.click("#fit-btn")  # the whole map in the screenshot
    page.wait_for_timeout(400)
    OUTPUT.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(OUTPUT / "phone.png"))
    for p in (page, open_page(browser, server, 1400, 900)[0]):
        p.add_script_tag(url="/vendor/axe-core/axe.min.js")
        bad = p.evaluate("""async () => (await axe.run(document)).violations
            .filter(v => v.impact === 'serious' || v.impact === 'critical')
            .map(v => v.id + ': ' + v.nodes.slice(0, 3).map(n => n.target.join(' ')).join(', '))""")
        assert not bad, bad
    assert not errors, errors


def test_one_base_station_layer(server, browser, small_twin):
    t = small_twin
    page, _ = open_page(browser, server, 1280, 900)
    name = t.base_stations[1].name
    page.locator(".leaflet-control-layers label", has_text=f"{name} only").click()
    page.wait_for_function(f"() => [...document.querySelectorAll('.leaflet-tile-loaded')].some(i => i.src.includes('/api/tiles/{name}/'))")
    iy, ix = np.argwhere(t.walkable & (t.rss_bs_mw[1] > 0))[1000]
    page.mouse.move(*screen_of(page, (ix + 0.5) * t.cell_size, (iy + 0.5) * t.cell_size))
    page.wait_for_selector("#tip-bs b", timeout=30_000)
    assert f"{t.rss_bs_dbm[1, iy, ix]:.1f} dBm" in page.locator("#tip-bs").inner_text()
    page.close()


def test_page_follows_updates_from_other_clients(server, browser, small_twin):
    page, _ = open_page(browser, server, 1280, 900)
    v0 = page.evaluate("() => window.ctmap.info.version")
    bs = small_twin.base_stations[0]
    r = httpx.post(server + "/api/twin/events", json={"events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 10}]})
    assert r.status_code == 200, r.text
    page.wait_for_function(f"() => window.ctmap.info.version === {v0 + 1}", timeout=30_000)
    assert page.evaluate("() => window.ctmap.info.base_stations[0].power_dbm") == bs.power_dbm - 10
    httpx.post(server + "/api/twin/events", json={"events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm}]})
    page.close()


def test_obstacle_drop_shows_progress_and_page_stays_usable(server, browser, small_twin, monkeypatch):
    """Last: it re-traces the twin (every BS) and changes the walkable mask. The re-tracing waits on a
    gate that the test opens once the page has planned during the update, so that the check does not
    depend on how fast this machine traces (the server runs in this process)."""
    from ctmap.twin import live

    gate, real_retrace = threading.Event(), live.retrace_bs

    def gated_retrace(*args, **kwargs):
        gate.wait(120)
        return real_retrace(*args, **kwargs)

    monkeypatch.setattr(live, "retrace_bs", gated_retrace)
    t = small_twin
    page, errors = open_page(browser, server, 1400, 900)
    page.evaluate("""() => { window.__seen = []; setInterval(() => { const j = window.ctmap.job;
        if (j) window.__seen.push([j.stage, j.fraction, j.done, document.querySelector('#live-progress span').textContent]); }, 100); }""")
    _, cells = main_cells(t)
    score = cells[:, 0] + cells[:, 1]
    a, b = centre(t, cells[np.argmin(score)]), centre(t, cells[np.argmax(score)])
    page.fill("#start-input", f"{a[0]}, {a[1]}")
    page.fill("#end-input", f"{b[0]}, {b[1]}")
    page.press("#end-input", "Enter")
    page.wait_for_function("() => window.ctmap.routes.length === 1", timeout=30_000)
    v0 = page.evaluate("() => window.ctmap.info.version")
    page.click("#obstacle-btn")
    iy, ix = cells[len(cells) // 2]
    page.mouse.click(*screen_of(page, *centre(t, (iy, ix))))
    page.wait_for_selector("#live-progress:not([hidden])", timeout=10_000)
    page.wait_for_function("() => window.ctmap.job && window.ctmap.job.stage === 'tracing'", timeout=30_000)
    # meanwhile the page answers: compare mode plans on the served version
    page.click("#mode-compare")
    page.wait_for_selector("#stats-table th[data-objective=shortest]", timeout=60_000)
    # planned during the update (held at the gate): on the version the update has not yet replaced
    still_running, planned_on = page.evaluate(
        "() => [!window.ctmap.job.done, window.ctmap.routes[0].feature.properties.twin_version]")
    gate.set()
    page.wait_for_selector("#event-log div", timeout=180_000)
    seen = page.evaluate("() => window.__seen")
    tracing = [s for s in seen if s[0] == "tracing"]
    assert tracing and all(0 < s[1] < 1 for s in tracing) and "re-tracing" in tracing[0][3] and " s" in tracing[0][3]
    assert still_running and planned_on == v0, (still_running, planned_on)  # planned while the update ran
    assert page.evaluate("() => window.ctmap.info.version") == v0 + 1
    assert "obstacle-1 dropped" in page.locator("#event-log div").first.inner_text()
    assert page.evaluate("() => window.ctmap.routes.every(r => r.feature.properties.twin_version === %d)" % (v0 + 1))
    assert page.locator("#live-progress").is_hidden()
    assert not errors, errors
    page.close()
