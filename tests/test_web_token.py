"""Browser test of the page's write credentials: on a server with a token, the page asks for the
token before it shows the live-update controls, then sends it with every write (and a wrong one
is refused, and asked for again). Headless Chromium, a real uvicorn server on 127.0.0.1."""

from __future__ import annotations

import threading
import time

import httpx
import pytest
from test_web import browser, free_port  # noqa: F401 (the browser fixture)

pytestmark = pytest.mark.browser
TOKEN = "page-test-token-0123456789abcdef"


@pytest.fixture(scope="module")
def token_server(synthetic, tmp_path_factory):
    import uvicorn

    from ctmap.interfaces.api import create_app

    d = tmp_path_factory.mktemp("web_token") / "twin"
    synthetic.copy().save(d)
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(create_app(d, tokens=[TOKEN]), host="127.0.0.1", port=port,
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


def test_page_asks_for_the_token_before_live_controls(token_server, browser):  # noqa: F811
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.goto(token_server + "/")
    page.wait_for_selector("body[data-state=ready]", timeout=60_000)
    assert page.locator("#token-form").is_visible()
    assert not page.locator("#bs-table").is_visible() and not page.locator("#obstacle-btn").is_visible()
    # a wrong token: the write is refused (401) and the page asks again
    page.fill("#token-input", "not-the-token-at-all-000")
    page.click("#token-form button")
    page.wait_for_selector("#bs-table", state="visible")
    page.locator("#bs-table .switch span").first.click()
    page.wait_for_selector("#token-form", state="visible", timeout=30_000)
    assert page.evaluate("() => sessionStorage.getItem('ctmap.apiToken')") is None
    assert httpx.get(token_server + "/api/health").json()["twin_version"] == 1
    # the right token: the controls appear and a switch makes a new version
    page.fill("#token-input", TOKEN)
    page.click("#token-form button")
    page.wait_for_selector("#bs-table", state="visible")
    page.locator("#bs-table .switch span").first.click()
    page.wait_for_selector("#event-log div", timeout=60_000)
    assert page.evaluate("() => window.ctmap.info.version") == 2
    assert httpx.get(token_server + "/api/health").json()["twin_version"] == 2
    page.close()
