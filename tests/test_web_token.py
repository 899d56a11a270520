"""Browser test of the page's write credentials: on a server with a token, the page asks for the
token before it shows the live-update controls, then sends it with every write (and a wrong one
is refused, and asked for again). Headless Chromium, a real uvicorn server on 127.0.0.1."""

from __future__ import annotations

import httpx
import pytest
from test_web import browser, live_server  # noqa: F401 (the browser fixture)

pytestmark = pytest.mark.browser
TOKEN = "page-test-token-0123456789abcdef"


@pytest.fixture(scope="module")
def token_server(synthetic, tmp_path_factory):
    from ctmap.interfaces.api import create_app

    d = tmp_path_factory.mktemp("web_token") / "twin"
    synthetic.copy().save(d)
    with live_server(create_app(d, tokens=[TOKEN])) as url:
        yield url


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
