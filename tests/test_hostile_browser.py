"""Hostile input in the page (issue #9): stored XSS through uploaded names, websocket origins, signed sessions.

The XSS test uploads a model file and a ``records.json`` whose model name, description, DoF and
parameter names and file name are HTML that would run script (``onerror=...``) if rendered
unescaped, and checks in Chromium that no script ran, that no such element exists in the page
and that the names are shown as text.  The origin tests speak the websocket handshake directly.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = (ROOT / "assets" / "example_model.toml").read_text()
TR9_RECORDS = ROOT / "tests" / "data" / "tr9_pseudo1_records.json"

XSS_NAME = '<img src=x1 onerror="window.__xss=(window.__xss||[]).concat([1])">'
XSS_DESC = '<script>window.__xss=(window.__xss||[]).concat([2])</script>'
XSS_PARAM = '<img src=x3 onerror="window.__xss=(window.__xss||[]).concat([3])">'
XSS_DOF = '<img src=x4 onerror="window.__xss=(window.__xss||[]).concat([4])">'
XSS_FILE = '<img src=x5 onerror=window.__xss=5>.toml'
XSS_REC = '<img src=x6 onerror="window.__xss=(window.__xss||[]).concat([6])">'


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["FLUTTERLAB_APP_STORE"] = os.path.join(tempfile.mkdtemp(prefix="flutterlab-hostile-"), "runs.sqlite")
    for k in ("BOKEH_SECRET_KEY", "FLUTTERLAB_SECRET_KEY"):
        env.pop(k, None)
    env.update(extra)
    return env


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def Server(*args, env=None):
    """``flutterlab serve --address 127.0.0.1 ARGS`` in a subprocess (a cold store, no secret unless given)."""
    from flutterlab.ui.testing import AppServer

    srv = AppServer(how="cli", timeout=90, args=args, env={"BOKEH_SECRET_KEY": "", "FLUTTERLAB_SECRET_KEY": "",
                                                            **(env or {})})
    srv.output = srv.log
    return srv


def _ws_handshake(port, origin, path="/app/ws"):
    """Status line of a websocket upgrade request to ``path`` sent with ``Origin: origin``."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall((f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                   f"Origin: {origin}\r\n\r\n").encode())
        return s.recv(4096).decode("latin-1").split("\r\n", 1)[0]


# ------------------------------------------------------------------ serve options (no browser)
@pytest.mark.parametrize("args,needle", [
    (["--address", "0.0.0.0"], "--allow-websocket-origin"),
    (["--address", "0.0.0.0", "--allow-websocket-origin", "*"], "wildcard"),
    (["--allow-websocket-origin", "http://evil.example/x"], "HOST[:PORT]"),
])
def test_serve_refuses_open_origins(args, needle):
    r = subprocess.run([sys.executable, "-m", "flutterlab.cli", "serve", "--port", str(_free_port()), *args],
                       env=_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_websocket_from_another_origin_is_refused():
    with Server() as srv:
        bad = _ws_handshake(srv.port, "http://evil.example")
        assert " 403" in bad, bad
        good = _ws_handshake(srv.port, f"http://127.0.0.1:{srv.port}")
        assert " 403" not in good or "origin" not in good.lower(), good


def test_signed_sessions_refuse_forged_ids():
    secret = "s" * 40
    with Server("--allow-websocket-origin", "lab.example:5006", env={"BOKEH_SECRET_KEY": secret}) as srv:
        assert "sessions signed" in srv.output()
        assert "lab.example:5006" in srv.output()
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(srv.url + "?bokeh-session-id=forged-session-id", timeout=20)
        assert e.value.code == 403
        assert " 403" in _ws_handshake(srv.port, "http://evil.example")


def test_serve_secret_must_be_long():
    r = subprocess.run([sys.executable, "-m", "flutterlab.cli", "serve", "--port", str(_free_port())],
                       env=_env(BOKEH_SECRET_KEY="short"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "32 bytes" in r.stderr


# ----------------------------------------------------------------------------- XSS in Chromium
sync_api = pytest.importorskip("playwright.sync_api")
from flutterlab.ui.testing import block_external, chromium_path, launch_chromium  # noqa: E402


def _hostile_model() -> bytes:
    text = EXAMPLE.replace('name = "my-aerofoil"', f"name = {json.dumps(XSS_NAME)}")
    text = text.replace(text.split("\n")[3], f"description = {json.dumps(XSS_DESC)}") \
        if text.split("\n")[3].startswith("description") else text
    text = text.replace('dofs = ["h", "alpha"]', f'dofs = [{json.dumps(XSS_DOF)}, "alpha"]')
    return text.replace('names = ["Ka2", "Ka3"]', f'names = [{json.dumps(XSS_PARAM)}, "Ka3"]').encode()


def _hostile_records() -> bytes:
    return TR9_RECORDS.read_text().replace('"Kb2"', json.dumps(XSS_REC)).encode()


# all text of the page, shadow roots included (Panel renders its panes in shadow DOM)
ALL_TEXT = """() => {
    let t = document.body.innerText;
    const walk = (root) => { for (const el of root.querySelectorAll('*')) {
        if (el.shadowRoot) { t += ' ' + (el.shadowRoot.textContent || ''); walk(el.shadowRoot); } } };
    walk(document);
    return t;
}"""


def _wait_text(page, needle, timeout=60.0):
    t_end = time.time() + timeout
    while needle not in page.evaluate(ALL_TEXT):
        if time.time() > t_end:
            raise AssertionError(f"{needle!r} not in the page: {page.evaluate(ALL_TEXT)[-3000:]}")
        time.sleep(0.2)


@pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed")
def test_hostile_names_are_shown_as_text_and_never_run():
    with Server() as srv, sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1150})
            (ROOT / "tests" / "artifacts").mkdir(exist_ok=True)
            blocked = block_external(page)
            page.goto(srv.url)
            page.locator("input[type=file]").first.wait_for(state="attached", timeout=60000)
            _wait_text(page, "v_max reached")  # the first continuation has ended
            page.locator("input[type=file]").first.set_input_files(
                files=[{"name": XSS_FILE, "mimeType": "text/plain", "buffer": _hostile_model()}])
            # the upload is taken and continued: its (hostile) name appears as text in the status
            _wait_text(page, "concat([1])")
            _wait_text(page, "points in")
            shown = page.evaluate(ALL_TEXT)  # the model name, its parameter name as text (explorer tab)
            assert 'window.__xss=(window.__xss||[]).concat([1])' in shown, shown[-3000:]
            assert 'window.__xss=(window.__xss||[]).concat([3])' in shown, shown[-3000:]
            page.screenshot(path=str(ROOT / "tests" / "artifacts" / "hostile_model_as_text.png"), full_page=True)
            # the identify pane opens records.json with a hostile parameter name
            page.get_by_text("Identify", exact=True).click()
            page.locator(".ident-records-upload input[type=file]").set_input_files(
                files=[{"name": "records.json", "mimeType": "application/json", "buffer": _hostile_records()}])
            _wait_text(page, "Iteration 2 of 2")
            time.sleep(1.0)
            ARTIFACTS = ROOT / "tests" / "artifacts"
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "hostile_names_as_text.png"), full_page=True)
            ran = page.evaluate("() => window.__xss || null")
            assert ran is None, f"script from an uploaded name ran: {ran}"
            # no element was made from a name (shadow roots included), no attribute carries it
            made = page.evaluate("""() => {
                const found = [];
                const walk = (root) => {
                    for (const el of root.querySelectorAll('*')) {
                        if (el.tagName === 'IMG' && /x[1-6]$/.test(el.getAttribute('src') || '')) found.push(el.outerHTML);
                        if (el.tagName === 'SCRIPT' && (el.textContent || '').includes('__xss')) found.push('script');
                        for (const a of el.attributes) if (a.name.startsWith('on') && a.value.includes('__xss')) found.push(a.name);
                        if ((el.getAttribute('class') || '').includes('<')) found.push('class ' + el.getAttribute('class'));
                        if (el.shadowRoot) walk(el.shadowRoot);
                    }
                };
                walk(document);
                return found;
            }""")
            assert made == [], made
            body = page.evaluate(ALL_TEXT)
            assert "window.__xss=(window.__xss||[]).concat([6])" in body  # the records' parameter name, as text
            assert blocked == [], blocked
        finally:
            browser.close()
    assert "Traceback" not in srv.output(), srv.output()
