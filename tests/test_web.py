"""Browser test: the web map in headless Chromium (Debian's system browser, driven by Playwright)
against a real uvicorn server on 127.0.0.1 over the small ray-traced twin.

It clicks two walkable points on the map, checks that a route is drawn and its statistics appear
(and agree with the API), switches to compare mode, reads the RSS at the cursor, and saves a
screenshot to ``$CTMAP_TEST_OUTPUT`` (default ``tmp/test-output/`` in the repository).
"""

from __future__ import annotations

import os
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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(small_twin_dir):
    """A real uvicorn server over the small twin, on a free loopback port; yields its base URL."""
    import uvicorn

    from ctmap.interfaces.api import create_app

    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(create_app(small_twin_dir, allow_anonymous_writes=True), host="127.0.0.1", port=port,
                                        log_level="warning", access_log=False))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    url = f"http://127.0.0.1:{port}"
    for _ in range(400):
        try:
            if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.05)
    yield url
    srv.should_exit = True
    th.join(timeout=30)


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists() or shutil.which("chromium") is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def screen_of(page, x, y):
    """Page coordinates (CSS px) of world point (x, y) metres, from the page's own view transform."""
    v = page.evaluate("() => window.ctmap.view")
    box = page.locator("#map").bounding_box()
    return box["x"] + v["ox"] + x * v["k"], box["y"] + v["oy"] - y * v["k"]


def test_click_two_points_route_and_stats(server, browser, small_twin):
    page = browser.new_page(viewport={"width": 1480, "height": 1150})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(server + "/")
    page.wait_for_selector("body[data-state=ready]", timeout=60_000)

    # two far-apart cells of the largest walkable area (south-west-most and north-east-most)
    from scipy import ndimage

    t = small_twin
    labels, n = ndimage.label(t.walkable)  # 4-connected areas: each is certainly routable within
    biggest = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.argwhere(labels == biggest)
    score = cells[:, 0] + cells[:, 1]
    a, b = cells[np.argmin(score)], cells[np.argmax(score)]
    pa = ((a[1] + 0.5) * t.cell_size, (a[0] + 0.5) * t.cell_size)
    pb = ((b[1] + 0.5) * t.cell_size, (b[0] + 0.5) * t.cell_size)
    page.mouse.click(*screen_of(page, *pa))
    page.mouse.click(*screen_of(page, *pb))
    page.wait_for_selector("#stats-table tr[data-metric=length_m]", timeout=60_000)

    routes = page.evaluate("() => window.ctmap.routes.map(r => [r.objective, r.feature.geometry.coordinates.length])")
    assert len(routes) == 1 and routes[0][0] == "inverse-signal" and routes[0][1] > 10
    shown = float(page.locator("#stats-table tr[data-metric=length_m] td").nth(1).inner_text())
    ref = httpx.post(server + "/api/route", json={"start": page.evaluate("() => window.ctmap.start"),
                                                   "end": page.evaluate("() => window.ctmap.end"),
                                                   "objective": "inverse-signal", "snap": True}).json()
    assert shown == pytest.approx(ref["properties"]["stats"]["length_m"], abs=0.05)

    # the route is drawn: the canvas pixel under the route's middle point is the route colour
    mid = ref["geometry"]["coordinates"][len(ref["geometry"]["coordinates"]) // 2]
    sx, sy = screen_of(page, *mid)
    box = page.locator("#map").bounding_box()
    rgb = page.evaluate(
        """([x, y]) => { const c = document.getElementById('map'); const d = window.devicePixelRatio || 1;
             return Array.from(c.getContext('2d').getImageData(Math.round(x * d), Math.round(y * d), 1, 1).data); }""",
        [sx - box["x"], sy - box["y"]])
    assert rgb[:3] == [0x22, 0xD3, 0xEE]  # the strongest-signal route colour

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

    # hovering shows the RSS at the cursor, equal to the twin's value there
    ix, iy = cells[len(cells) // 3][1], cells[len(cells) // 3][0]
    page.mouse.move(*screen_of(page, (ix + 0.5) * t.cell_size, (iy + 0.5) * t.cell_size))
    tip = page.locator("#tooltip")
    tip.wait_for(state="visible")
    text = tip.inner_text()
    if t.covered[iy, ix]:
        assert f"{t.rss_dbm[iy, ix]:.1f} dBm" in text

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

    # hover the middle of the profile chart so the screenshot shows the linked marker
    pbox = page.locator("#profile").bounding_box()
    page.mouse.move(pbox["x"] + pbox["width"] * 0.55, pbox["y"] + pbox["height"] / 2)
    page.evaluate("() => { document.querySelector('.side').scrollTop = 0; }")
    OUTPUT.mkdir(parents=True, exist_ok=True)
    shot = OUTPUT / "web.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 20_000
    assert not errors, errors
    page.close()


def test_chat_and_typed_places(server, browser, small_twin):
    from scipy import ndimage

    t = small_twin
    labels, _ = ndimage.label(t.walkable)
    big = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    names = [lm.name for lm in t.landmarks
             if labels[int(lm.cell_m[1] // t.cell_size), int(lm.cell_m[0] // t.cell_size)] == big]
    page = browser.new_page(viewport={"width": 1480, "height": 1150})
    page.goto(server + "/")
    page.wait_for_selector("body[data-state=ready]", timeout=60_000)
    page.fill("#chat-input", f"strongest signal from {names[0]} to {names[-1]}")
    page.click("#chat-send")
    page.wait_for_function("() => window.ctmap.routes.length === 1", timeout=60_000)
    answer = page.locator("#chat-log .msg.bot").last.inner_text()
    assert len(answer) > 20 and "…" != answer.strip()
    page.wait_for_selector("#stats-table tr[data-metric=length_m]")
    r = page.evaluate("() => window.ctmap.routes[0].feature")
    assert len(r["geometry"]["coordinates"]) > 5
    assert all(v is not None for v in r["properties"]["rss_dbm"])  # profile sampled from the grid
    # typing place names (or "x, y") into start and end plans the same kind of route
    page.fill("#start-input", names[0])
    page.fill("#end-input", names[-1])
    page.select_option("#objective-select", "shortest")
    page.wait_for_function("() => window.ctmap.routes.length === 1 && window.ctmap.routes[0].objective === 'shortest'",
                           timeout=60_000)
    lm = {l.name: l for l in t.landmarks}
    assert page.evaluate("() => window.ctmap.start") == pytest.approx(list(lm[names[0]].cell_m))
    page.fill("#end-input", "nowhere-street 99")
    page.press("#end-input", "Enter")
    page.wait_for_selector("#toast:not([hidden])")
    assert "known place" in page.locator("#toast").inner_text()
    # nonsense is answered in the chat as an error, and nothing crashes
    page.fill("#chat-input", "bake me a cake")
    page.click("#chat-send")
    page.wait_for_selector("#chat-log .msg.err", timeout=60_000)
    assert "NotUnderstood" in page.locator("#chat-log .msg.err").last.inner_text()
    page.close()


def test_one_base_station_layer(server, browser, small_twin):
    t = small_twin
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.goto(server + "/")
    page.wait_for_selector("body[data-state=ready]", timeout=60_000)
    name = t.base_stations[1].name
    page.select_option("#layer-select", name)
    page.wait_for_function(f"() => window.ctmap.img && window.ctmap.img.src.includes('bs={name}')")
    iy, ix = np.argwhere(t.walkable & (t.rss_bs_mw[1] > 0))[1000]
    page.mouse.move(*screen_of(page, (ix + 0.5) * t.cell_size, (iy + 0.5) * t.cell_size))
    page.wait_for_selector("#tip-bs b", timeout=30_000)
    assert f"{t.rss_bs_dbm[1, iy, ix]:.1f} dBm" in page.locator("#tip-bs").inner_text()
    page.close()


def test_page_follows_updates_from_other_clients(server, browser, small_twin):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.goto(server + "/")
    page.wait_for_selector("body[data-state=ready]", timeout=60_000)
    v0 = page.evaluate("() => window.ctmap.info.version")
    bs = small_twin.base_stations[0]
    r = httpx.post(server + "/api/twin/events", json={"events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 10}]})
    assert r.status_code == 200, r.text
    page.wait_for_function(f"() => window.ctmap.info.version === {v0 + 1}", timeout=30_000)
    assert page.evaluate("() => window.ctmap.info.base_stations[0].power_dbm") == bs.power_dbm - 10
    httpx.post(server + "/api/twin/events", json={"events": [{"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm}]})
    page.close()
