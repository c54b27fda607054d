"""A scripted tour of every tab in Chromium, on the rig and on ``tr9``, at 1280 x 800 and 1920 x 1080.

Checks what a user sees: no console warning or error (Bokeh's "could not set initial ranges"
included), no traceback in the server's log, both TR9 flutter onsets (273.8 and 296.2 m/s)
with a branch each, no empty legend entry or marker label, Run and the exports visible
without scrolling, the page's address holding the configuration (a link reopens the same
view in a fresh browser context; "Copy link" copies it), and stepping iterations with the
keyboard.  Screenshots go to ``test-artifacts/tour/`` (git-ignored); look at them.
"""

import re
import time
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import pytest

pytestmark = pytest.mark.browser

sync_api = pytest.importorskip("playwright.sync_api")
from flutterlab.ui.testing import JS_DATA, AppServer, block_external, chromium_path, launch_chromium, wait_for_js  # noqa: E402

if chromium_path() is None:
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "test-artifacts" / "tour"
TR9_RECORDS = ROOT / "tests" / "data" / "tr9_pseudo1_records.json"
SIZES = {"1280x800": (1280, 800), "1920x1080": (1920, 1080)}

# every visible legend entry and every marker label of the page, with whether it has data / text
JS_LABELS = """() => {
  const out = {legend: [], empty_labels: [], axes_without_label: []};
  for (const doc of Bokeh.documents) {
    // a legend counts only when its figure is on the screen (not hidden, not in a tab that is not open)
    const hidden = new Set();
    for (const m of doc.all_models) {
      const n = m.constructor.__name__;
      if (n === 'Figure' || n.endsWith('Plot')) {
        const v = Bokeh.index.find_one ? Bokeh.index.find_one(m) : null;
        const shown = v ? v.el.getClientRects().length > 0 : m.visible !== false;
        if (!shown) {
          for (const side of ['center', 'left', 'right', 'above', 'below']) { for (const x of (m[side] || [])) hidden.add(x); }
        }
      }
    }
    for (const m of doc.all_models) {
      const t = m.constructor.__name__;
      if (t === 'Legend' && m.visible && !hidden.has(m)) {
        for (const it of m.items) {
          if (!it.visible) continue;
          const n = it.renderers.reduce((a, r) => a + (r.data_source ? r.data_source.get_length() || 0 : 0), 0);
          const lab = it.label ? (it.label.value !== undefined ? it.label.value : ('field:' + it.label.field)) : '';
          out.legend.push([lab, n]);
        }
      }
      if (t === 'LabelSet') {
        const f = m.text && m.text.field;
        const col = f ? (m.source.data[f] || []) : [];
        for (const v of col) { if (!String(v).trim()) out.empty_labels.push(f); }
      }
    }
  }
  return out;
}"""


@pytest.fixture(scope="module")
def server():
    srv = AppServer(how="cli", timeout=90)
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = launch_chromium(p)
        yield b
        b.close()


class Tour:
    """One browser context (a session) with its console messages collected."""

    def __init__(self, browser, size, url):
        w, h = SIZES[size]
        self.size = size
        self.ctx = browser.new_context(viewport={"width": w, "height": h})
        try:
            self.ctx.grant_permissions(["clipboard-read", "clipboard-write"], origin=re.sub(r"/app.*", "", url))
        except Exception:
            pass
        self.page = self.ctx.new_page()
        self.blocked = block_external(self.page)
        self.console = []
        self.step = "load"  # the last screenshot taken: page errors name it
        self.page.on("requestfailed", lambda r: self.console.append(
            f"requestfailed: {r.url[:120]} ({r.failure}) after step {self.step!r}"))
        self.page.on("console", lambda m: m.type in ("warning", "error") and self.console.append(f"{m.type}: {m.text}"))
        self.page.on("pageerror", lambda e: self.console.append(f"pageerror: {e} (after step {self.step!r})"))
        t0 = time.perf_counter()
        self.page.goto(url)
        self.t_load = None
        self.t0 = t0

    def data(self, name, col):
        return self.page.evaluate(JS_DATA, [name, col])

    def wait_final(self, timeout=120):
        try:
            wait_for_js(self.page, "() => { const d = (" + JS_DATA + ")(['src_run', 'final']); return d && d[0] === true; }",
                        timeout=timeout)
        except TimeoutError:
            self.shot("timeout")
            raise AssertionError(f"no final diagram after {timeout} s; status {self.text('.run-status p')!r}; "
                                 f"run {self.data('src_run', 'final')}; console {self.console}")
        if self.t_load is None:
            self.t_load = time.perf_counter() - self.t0

    def text(self, sel):
        loc = self.page.locator(sel)
        return loc.first.inner_text() if loc.count() else ""

    def wait_text(self, sel, needle, timeout=60):
        t_end = time.time() + timeout
        while needle not in self.text(sel):
            if time.time() > t_end:
                raise AssertionError(f"{needle!r} not in {self.text(sel)!r}")
            time.sleep(0.1)

    def shot(self, name):
        SHOTS.mkdir(parents=True, exist_ok=True)
        time.sleep(0.6)  # let the last redraw finish
        self.page.screenshot(path=str(SHOTS / f"{name}_{self.size}.png"))
        self.step = name

    def href(self):
        return self.page.evaluate("() => window.location.href")  # (page.url lags behind replaceState)

    def query(self):
        return {k: v[0] for k, v in parse_qs(urlparse(self.href()).query).items()}

    def wait_query(self, key, value, timeout=120):
        t_end = time.time() + timeout
        while self.query().get(key) != value:
            if time.time() > t_end:
                raise AssertionError(f"{key}={value!r} not in the address {self.href()}")
            time.sleep(0.1)

    def tab(self, name):
        self.page.locator(".bk-tab", has_text=name).first.click()

    def check_labels(self):
        got = self.page.evaluate(JS_LABELS)
        assert got["empty_labels"] == [], got
        for lab, n in got["legend"]:
            assert lab and n > 0, f"legend entry {lab!r} without data ({got['legend']})"
        return got

    def in_viewport(self, locator):
        box = locator.bounding_box()
        w, h = SIZES[self.size]
        return box is not None and box["y"] >= 0 and box["y"] + box["height"] <= h and box["x"] + box["width"] <= w

    def close(self):
        self.ctx.close()


def server_problems(server):
    log = server.log()
    return [ln for ln in log.splitlines() if re.search(r"Traceback|ERROR|WebSocketClosedError|Exception", ln)]


@pytest.mark.parametrize("size", list(SIZES))
def test_tour_tr9_both_onsets_every_tab(browser, server, size):
    t = Tour(browser, size, server.url + "?model=tr9")
    try:
        t.wait_final(timeout=300)
        ons = t.data("src_onsets", "V")
        assert len(ons) == 2 and ons[0] == pytest.approx(273.8, abs=0.1) and ons[1] == pytest.approx(296.2, abs=0.1)
        labels = t.data("src_special", "label")
        assert any(lb.startswith("Hopf 273.8") for lb in labels) and any(lb.startswith("Hopf 296.2") for lb in labels)
        branches = set(t.data("src_points", "branch"))
        assert branches == {1, 2}
        assert len(set(t.data("src_points", "color"))) == 2  # one colour per branch
        assert "273.8 m/s" in t.text(".onsets div") and "296.2 m/s" in t.text(".onsets div")
        t.wait_text(".run-status p", "2 branches", timeout=60)  # (the status is a message of its own)
        # no rig overlay offered for a model that is not the rig
        assert t.page.get_by_text("show measured LCOs (rig)").count() == 0 or \
            not t.page.get_by_text("show measured LCOs (rig)").first.is_visible()
        got = t.check_labels()
        assert not any("measured" in lab for lab, _ in got["legend"])
        # Run and the exports without scrolling
        assert t.in_viewport(t.page.get_by_role("button", name="Run", exact=True))
        assert t.in_viewport(t.page.get_by_role("button", name="Branches CSV"))
        q = t.query()
        assert q["model"] == "tr9" and q["H"] == "5" and q["method"] == "hill"
        t.shot("tr9_explore")
        t.tab("Root locus")
        wait_for_js(t.page, "() => !!Bokeh.documents[0].get_model_by_name('locus_damping')", timeout=30)
        t.check_labels()
        t.shot("tr9_root_locus")
        t.tab("Identify")
        t.page.get_by_role("button", name="Run identification").wait_for(timeout=60000)
        t.wait_text(".ident-status p", "observations of beta_1C", timeout=400)
        t.wait_query("tab", "identify")
        t.check_labels()
        t.shot("tr9_identify_data")
        # the iterations of a TR9 identification, stepped with the keyboard
        t.page.locator(".ident-records-upload input[type=file]").set_input_files(str(TR9_RECORDS))
        t.wait_text(".it-info p", "Iteration 2 of 2", timeout=60)
        t.page.locator(".it-keys").first.click()
        t.page.keyboard.press("Home")
        t.wait_text(".it-info p", "Iteration 1 of 2", timeout=20)
        t.page.keyboard.press("ArrowRight")
        t.wait_text(".it-info p", "Iteration 2 of 2", timeout=20)
        t.page.keyboard.press("ArrowLeft")
        t.wait_text(".it-info p", "Iteration 1 of 2", timeout=20)
        t.page.keyboard.press("End")
        t.wait_text(".it-info p", "Iteration 2 of 2", timeout=20)
        info = t.text(".it-info p")
        assert re.search(r"\d+ training \(\d+ new, \d+ held", info) and "validation" in info, info
        t.check_labels()
        t.shot("tr9_identify_iterations")
        t.tab("Model selection")
        t.wait_query("tab", "selection")
        t.check_labels()
        t.shot("tr9_model_selection")
        assert t.blocked == [], t.blocked
        assert t.console == [], t.console
        print(f"{size}: tr9 explorer, both branches final {t.t_load:.1f} s after goto")
    finally:
        t.close()
    time.sleep(4)  # the closed session is cleaned up
    assert server_problems(server) == [], server.log()[-3000:]


@pytest.mark.parametrize("size", list(SIZES))
def test_tour_rig_every_tab_and_link_round_trip(browser, server, size):
    t = Tour(browser, size, server.url)
    try:
        t.wait_final(timeout=240)
        assert len(t.data("src_onsets", "V")) == 1
        assert set(t.data("src_points", "branch")) == {1}
        assert t.page.get_by_text("show measured LCOs (rig)").first.is_visible()
        got = t.check_labels()
        assert any("measured LCOs" in lab for lab, _ in got["legend"])
        assert t.in_viewport(t.page.get_by_role("button", name="Run", exact=True))
        assert t.in_viewport(t.page.get_by_role("button", name="Plots HTML"))
        t.shot("rig_explore")
        # edit H and Ka3: the address follows; the model line shows the edited value
        h = t.page.locator(".bk-input-group", has_text="Harmonics H").locator("input").first
        h.fill("4")
        h.press("Enter")
        entry = t.page.locator(".nl-Ka3 input")
        entry.fill("6000")
        entry.press("Enter")
        t.wait_text(".run-status p", "Ka3=6000", timeout=60)
        t.wait_text(".run-status p", "v_max reached", timeout=60)
        t.wait_text(".model-info p", "Ka3 = 6000", timeout=10)
        t.tab("Time history")
        t.tab("Identify")
        t.page.get_by_role("button", name="Run identification").wait_for(timeout=60000)
        assert t.in_viewport(t.page.get_by_role("button", name="Run identification"))
        assert t.in_viewport(t.page.get_by_role("button", name="Records JSON"))
        t.check_labels()
        t.shot("rig_identify")
        t.tab("Model selection")
        t.wait_query("tab", "selection")
        t.page.get_by_role("button", name="Rank candidates").wait_for(timeout=30000)
        t.check_labels()
        t.shot("rig_model_selection")
        q = t.query()
        assert q["H"] == "4" and q["tab"] == "selection" and q["model"] == "rig-cfg1-lee", q
        assert '"Ka3": 6000' in q["nl"], q
        # "Copy link" copies this address
        t.page.get_by_role("button", name="Copy link").click()
        try:
            copied = t.page.evaluate("() => navigator.clipboard.readText()")
        except Exception:
            copied = None
        if copied is not None:
            assert copied == t.href()
        link = t.href()
        assert t.blocked == [], t.blocked
        assert t.console == [], t.console
    finally:
        t.close()
    # the link reopens the same view in a fresh context (a new browser session)
    u = Tour(browser, size, link)
    try:
        # the tab of the link is open: Model selection
        u.page.get_by_role("button", name="Rank candidates").wait_for(timeout=120000)
        u.shot("rig_link_reopened_selection")
        assert u.query() == {k: v[0] for k, v in parse_qs(urlparse(link).query).items()}
        u.tab("Explore")
        u.wait_final(timeout=120)
        u.wait_text(".run-status p", "Ka3=6000", timeout=60)
        assert "H=4" in u.text(".run-status p")
        u.wait_text(".model-info p", "Ka3 = 6000", timeout=10)
        assert u.page.locator(".bk-input-group", has_text="Harmonics H").locator("input").first.input_value() == "4"
        u.shot("rig_link_reopened")
        assert u.console == [], u.console
    finally:
        u.close()
    time.sleep(4)
    assert server_problems(server) == [], server.log()[-3000:]
