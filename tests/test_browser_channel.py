"""Every change the app makes to a page goes to the browser through one channel, in order.

Panel writes a change it makes (a placeholder swapped for its figure, a status text) itself, and
queues it when the socket is busy; Bokeh sends a change made to one of its models directly (a
figure's title, a source's data) through its own channel.  When both carry one update, the second
can overtake the first: the browser is then told about renderers it has not yet been sent,
drops the change ("reference pNNNN isn't known") and the diagram never appears.  That happened on
a loaded machine (CI, and 3 of 4 local runs of the rig tour with both cores busy), so a timing
test would be flaky; this test checks the cause instead, on any machine: once Panel's channel
is in use (the session has loaded), no patch of the document is made by Bokeh's own channel, for a run started by the page,
a run started by typing a parameter, a point clicked in the diagram (a Bokeh callback), the
diagram redrawn for another DoF and the Identify tab built on its first opening.

The server (``record_patches_server.py``, in a subprocess) writes down every message where it is
made (``bokeh.protocol.messages.patch_doc.patch_doc.create``, wrapped) and which channel asked.
"""

import json
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

sync_api = pytest.importorskip("playwright.sync_api")
from flutterlab.ui.testing import (JS_DATA, JS_POINT_XY, AppServer, block_external, chromium_path,  # noqa: E402
                                   launch_chromium, wait_for_js)

if chromium_path() is None:
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)

PANEL_CHANNEL = "panel.io.document"  # the module whose functions make Panel's patches
HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The app served by ``record_patches_server.py`` (a subprocess): its URL and its patch log."""
    log = tmp_path_factory.mktemp("channel") / "patches.jsonl"
    srv = AppServer(how="script", script=HERE / "record_patches_server.py", args=["--log", str(log)], timeout=90)
    srv.start()
    yield srv.url, log
    srv.stop()


def patches(log) -> list:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


def _final(page, generation_above=-1, timeout=120):
    js = ("() => { const f = (" + JS_DATA + ")(['src_run', 'final']); const g = (" + JS_DATA +
          f")(['src_run', 'generation']); return f && f[0] === true && g[0] > {generation_above} ? g[0] : 0; }}")
    return wait_for_js(page, js, timeout=timeout)


def test_every_page_update_goes_through_one_channel(served):
    url, log = served
    with sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_context(viewport={"width": 1500, "height": 1000}).new_page()
            blocked = block_external(page)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            wait_for_js(page, "() => window.Bokeh && Bokeh.documents.length > 0", timeout=60)
            n_loaded = len(patches(log))
            # 1. the first run, started by the page
            g1 = _final(page)
            assert len(page.evaluate(JS_DATA, ["src_points", "V"])) > 5
            # 2. a run started by typing a nonlinear parameter (a Panel widget event)
            entry = page.locator(".nl-Ka3 input")
            entry.fill("6000")
            entry.press("Enter")
            _final(page, generation_above=g1)
            # 3. a point of the diagram clicked (a Bokeh callback on the server): the multipliers follow
            mult = page.evaluate(JS_DATA, ["src_mult", "re"])
            x, y = page.evaluate(JS_POINT_XY, ["mu_max", "src_points", 8, "V", "mu"])
            page.mouse.click(x, y)
            wait_for_js(page, "() => { const a = " + json.dumps(mult) + "; const d = (" + JS_DATA +
                        ")(['src_mult', 're']); return d && JSON.stringify(d) !== JSON.stringify(a); }", timeout=30)
            # 4. the diagram redrawn for another DoF (a Select; Panel's callback changes Bokeh models)
            y0 = page.evaluate(JS_DATA, ["src_points", "y"])
            page.locator("select").filter(has_text="alpha").first.select_option("alpha")
            wait_for_js(page, "() => { const a = " + json.dumps(y0) + "; const d = (" + JS_DATA +
                        ")(['src_points', 'y']); return d && JSON.stringify(d) !== JSON.stringify(a); }", timeout=30)
            # 5. the Identify tab, built and drawn when it is first opened
            page.locator(".bk-tab", has_text="Identify").first.click()
            page.get_by_role("button", name="Run identification").wait_for(timeout=60000)
            time.sleep(0.5)
            assert errors == [], errors
            assert blocked == [], blocked
        finally:
            browser.close()
    # until the session counts as loaded Panel, too, sends through Bokeh's channel (one channel);
    # from Panel's first patch on, every patch must take Panel's
    time.sleep(1)  # the last messages are written
    session = [(p["caller"], p["events"]) for p in patches(log)[n_loaded:]]
    first = next((k for k, (c, _) in enumerate(session) if c == PANEL_CHANNEL), None)
    assert first is not None and len(session) - first > 10, session  # the updates above were seen
    other = [(c, names) for c, names in session[first:] if c != PANEL_CHANNEL]
    assert other == [], f"patches made outside Panel's channel after its first one: {other}"
