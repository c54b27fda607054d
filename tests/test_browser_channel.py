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

The server runs in this process so that the messages can be seen where they are made
(``bokeh.protocol.messages.patch_doc.patch_doc.create``, wrapped for the test).
"""

import importlib
import sys
import threading
import time

import pytest

pytestmark = pytest.mark.browser

sync_api = pytest.importorskip("playwright.sync_api")
from flutterlab.ui.testing import (JS_DATA, JS_POINT_XY, block_external, chromium_path, free_port,  # noqa: E402
                                   launch_chromium, wait_for_js)

if chromium_path() is None:
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)

PANEL_CHANNEL = "panel.io.document"  # the module whose functions make Panel's patches


@pytest.fixture(scope="module")
def patches():
    """Every PATCH-DOC message made in this process: (module of the caller, event names, time)."""
    mod = importlib.import_module("bokeh.protocol.messages.patch_doc")
    cls = mod.patch_doc
    original = cls.__dict__["create"]
    seen: list = []
    lock = threading.Lock()

    def create(klass, events, use_buffers=True, **metadata):
        f = sys._getframe(1)  # the first caller outside bokeh.protocol (which makes every message)
        while f is not None and f.f_globals.get("__name__", "").startswith("bokeh.protocol"):
            f = f.f_back
        caller = f.f_globals.get("__name__", "?") if f is not None else "?"
        names = [f"{type(e).__name__}:{getattr(e, 'attr', '')}:{type(getattr(e, 'model', None)).__name__}" for e in events]
        with lock:
            seen.append((caller, names, time.perf_counter()))
        return original.__func__(klass, events, use_buffers=use_buffers, **metadata)

    cls.create = classmethod(create)
    try:
        yield seen
    finally:
        cls.create = original


@pytest.fixture(scope="module")
def url(patches):
    import panel as pn

    from flutterlab.ui.app import configure, create_app

    configure()
    port = free_port()
    server = pn.serve({"app": create_app}, port=port, address="127.0.0.1", show=False, threaded=True,
                      websocket_origin=[f"127.0.0.1:{port}"], title="flutterlab")
    t_end = time.time() + 60
    while getattr(server, "server", None) is None and time.time() < t_end:
        time.sleep(0.1)
    yield f"http://127.0.0.1:{port}/app"
    server.stop()


def _final(page, generation_above=-1, timeout=120):
    js = ("() => { const f = (" + JS_DATA + ")(['src_run', 'final']); const g = (" + JS_DATA +
          f")(['src_run', 'generation']); return f && f[0] === true && g[0] > {generation_above} ? g[0] : 0; }}")
    return wait_for_js(page, js, timeout=timeout)


def test_every_page_update_goes_through_one_channel(patches, url):
    with sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_context(viewport={"width": 1500, "height": 1000}).new_page()
            blocked = block_external(page)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            wait_for_js(page, "() => window.Bokeh && Bokeh.documents.length > 0", timeout=60)
            n_loaded = len(patches)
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
            wait_for_js(page, "() => { const a = " + repr(mult).replace("None", "null") + "; const d = (" + JS_DATA +
                        ")(['src_mult', 're']); return d && JSON.stringify(d) !== JSON.stringify(a); }", timeout=30)
            # 4. the diagram redrawn for another DoF (a Select; Panel's callback changes Bokeh models)
            y0 = page.evaluate(JS_DATA, ["src_points", "y"])
            page.locator("select").filter(has_text="alpha").first.select_option("alpha")
            wait_for_js(page, "() => { const a = " + repr(y0) + "; const d = (" + JS_DATA +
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
    session = patches[n_loaded:]
    first = next((k for k, (c, _, _) in enumerate(session) if c == PANEL_CHANNEL), None)
    assert first is not None and len(session) - first > 10, session  # the updates above were seen
    other = [(c, names) for c, names, _ in session[first:] if c != PANEL_CHANNEL]
    assert other == [], f"patches made outside Panel's channel after its first one: {other}"
