"""The app in a real browser: Playwright driving Debian's Chromium against ``flutterlab serve``.

One server (a subprocess on a free port) and one browser serve every test of the module; each
test gets its own browser context (its own session).  Requests that leave the machine are
blocked and must not happen (the app works offline).  Every test leaves a screenshot in
``tests/artifacts/``.
"""

import re
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

sync_api = pytest.importorskip("playwright.sync_api")
from flutterlab.ui.testing import (JS_DATA, JS_POINT_XY, AppServer, block_external, chromium_path,  # noqa: E402
                                   launch_chromium, wait_for_js)

if chromium_path() is None:
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
from flutterlab.ui.explorer import rig_data_path  # noqa: E402

DATA = rig_data_path() or Path("/nonexistent")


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


@pytest.fixture
def page(browser, server, request):
    ARTIFACTS.mkdir(exist_ok=True)
    ctx = browser.new_context(viewport={"width": 1500, "height": 1150})
    pg = ctx.new_page()
    pg.blocked = block_external(pg)
    pg.errors = []
    pg.on("console", lambda m: m.type == "error" and pg.errors.append(m.text))
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    yield pg
    try:
        pg.screenshot(path=str(ARTIFACTS / f"{request.node.name}_end.png"), full_page=True)
    finally:
        ctx.close()
    assert pg.blocked == [], f"requests left the machine: {pg.blocked}"
    assert server.alive(), "the server died"


def data(pg, name, col):
    return pg.evaluate(JS_DATA, [name, col])


def wait_data(pg, name, col, cond_js, arg=None, timeout=30.0):
    """Wait until ``cond_js(d, arg)`` holds for the column (JS expression over d and arg)."""
    fn = "([n, c, a]) => { const d = (" + JS_DATA + ")([n, c]); return d !== null && (" + cond_js + "); }"
    return wait_for_js(pg, fn, [name, col, arg], timeout=timeout)


def text_of(pg, selector):
    loc = pg.locator(selector)
    return loc.inner_text() if loc.count() else ""


def wait_text(pg, selector, needle, timeout=30.0):
    t_end = time.time() + timeout
    while needle not in text_of(pg, selector):
        if time.time() > t_end:
            raise AssertionError(f"{needle!r} not in {text_of(pg, selector)!r}")
        time.sleep(0.1)


def open_app(pg, server):
    pg.goto(server.url)
    wait_data(pg, "src_points", "V", "d.length > 10", timeout=60)
    t_end = time.time() + 30
    while "v_max reached" not in text_of(pg, ".run-status p") and time.time() < t_end:
        time.sleep(0.1)


def shot(pg, name):
    pg.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


# ----------------------------------------------------------------------------- tests
def test_open_app_and_change_nonlinear_parameter(page, server):
    open_app(page, server)
    assert "Ka3=5007.38" in text_of(page, ".run-status p")
    assert page.errors == []
    y0 = data(page, "src_points", "y")
    folds0 = data(page, "src_special", "label")
    assert any(lb.startswith("fold 14.68") for lb in folds0)
    shot(page, "explore_default")

    entry = page.locator(".nl-Ka3 input")
    entry.fill("7000")
    entry.press("Enter")
    wait_data(page, "src_points", "y", "JSON.stringify(d) !== JSON.stringify(a)", y0)
    t_end = time.time() + 30
    while not re.search(r"v_max reached.*Ka3=7000", text_of(page, ".run-status p")) and time.time() < t_end:
        time.sleep(0.1)
    status = text_of(page, ".run-status p")
    assert "Ka3=7000" in status and "v_max reached" in status
    y1 = data(page, "src_points", "y")
    assert y1 != y0
    # (the status pane and the sources are separate messages: wait for the labels' own update)
    try:
        wait_data(page, "src_special", "label", "d.some(l => l.startsWith('fold') && !l.startsWith('fold 14.68'))",
                  timeout=15)
    except Exception:  # noqa: BLE001 - the assertion below says what is drawn
        pass
    labels = data(page, "src_special", "label")
    fold = [lb for lb in labels if lb.startswith("fold")]
    assert fold and not fold[0].startswith("fold 14.68")  # the fold moved
    time.sleep(0.3)
    shot(page, "explore_after_ka3_change")


def selected(pg):
    return pg.evaluate("() => Array.from(Bokeh.documents[0].get_model_by_name('src_points').selected.indices)")


def test_selection_in_one_plot_updates_the_others(page, server):
    open_app(page, server)
    time.sleep(0.5)
    mult0 = data(page, "src_mult", "re")
    th0 = data(page, "src_th_rec", "x")
    # hovering a point of the bifurcation diagram selects it in every plot
    x, y = page.evaluate(JS_POINT_XY, ["bifurcation", "src_points", 3, "V", "y"])
    page.mouse.move(x, y)
    wait_for_js(page, "() => JSON.stringify(Array.from(Bokeh.documents[0].get_model_by_name('src_points')"
                      ".selected.indices)) === '[3]'", timeout=10)
    wait_data(page, "src_mult", "re", "JSON.stringify(d) !== JSON.stringify(a)", mult0)
    wait_data(page, "src_th_rec", "x", "JSON.stringify(d) !== JSON.stringify(a)", th0)
    assert len(data(page, "src_mult", "re")) == 6
    shot(page, "explore_hover_selects")
    # tapping a point of the mu_max plot selects that one
    mult3 = data(page, "src_mult", "re")
    x, y = page.evaluate(JS_POINT_XY, ["mu_max", "src_points", 12, "V", "mu"])
    page.mouse.click(x, y)
    wait_for_js(page, "() => Bokeh.documents[0].get_model_by_name('src_points').selected.indices[0] === 12", timeout=10)
    wait_data(page, "src_mult", "re", "JSON.stringify(d) !== JSON.stringify(a)", mult3)
    assert selected(page) == [12]
    # request the time-integration check of the selected LCO
    page.get_by_role("button", name="Check by time integration").click()
    wait_data(page, "src_th_int", "t", "d.length > 100", timeout=60)
    time.sleep(0.3)
    shot(page, "explore_selected_point_integrated")


def test_upload_bad_model_file_shows_error(page, server):
    open_app(page, server)
    n0 = len(data(page, "src_points", "V"))
    page.locator("input[type=file]").first.set_input_files(
        files=[{"name": "broken.toml", "mimeType": "text/plain",
                "buffer": b"name = 'broken'\ndofs = ['h', 'alpha']\n[first_order]\nQ = [[1, 2], [3]]\nq_n = [0, 0, 0, 0]\n"}])
    t_end = time.time() + 20
    while "broken.toml" not in text_of(page, ".model-error p") and time.time() < t_end:
        time.sleep(0.1)
    msg = text_of(page, ".model-error p")
    assert "broken.toml" in msg and "Q" in msg
    assert len(data(page, "src_points", "V")) == n0  # the diagram is kept
    shot(page, "upload_bad_model_error")
    # a valid file is taken and continued
    page.locator("input[type=file]").first.set_input_files(str(ROOT / "assets" / "example_model.toml"))
    t_end = time.time() + 30
    while "my-aerofoil" not in text_of(page, ".run-status p") and time.time() < t_end:
        time.sleep(0.1)
    assert "my-aerofoil" in text_of(page, ".run-status p")
    assert not page.locator(".model-error").is_visible() or text_of(page, ".model-error p").strip() == ""
    shot(page, "upload_good_model")


def test_exports_download(browser, server):
    ctx = browser.new_context(accept_downloads=True, viewport={"width": 1500, "height": 1150})
    try:
        page = ctx.new_page()
        blocked = block_external(page)
        open_app(page, server)
        got = {}
        for label in ("Diagram PNG", "Branches CSV", "Plots HTML"):
            with page.expect_download(timeout=30000) as dl:
                page.get_by_role("button", name=label).click()
            d = dl.value
            got[d.suggested_filename] = Path(d.path()).read_bytes()
        assert got["bifurcation.png"][:8] == b"\x89PNG\r\n\x1a\n"
        assert got["branches.csv"].decode().startswith("branch,s,V,omega,stable,mu_max")
        html = got["flutterlab_plots.html"].decode()
        assert "<html" in html.lower() and "rig-cfg1-lee" in html  # the CLI figure of the branch
        (ARTIFACTS / "exported_bifurcation.png").write_bytes(got["bifurcation.png"])
        assert blocked == []
    finally:
        ctx.close()


@pytest.mark.skipif(not DATA.exists(), reason="rig data not present")
def test_run_small_idb_and_step_iterations(page, server):
    pytest.importorskip("flutterlab.identify")
    open_app(page, server)
    page.get_by_text("Identify", exact=True).click()
    page.get_by_role("button", name="Run identification").wait_for(timeout=30000)
    page.get_by_role("button", name="idb", exact=True).click()
    page.locator("select").filter(has_text="demo").select_option("demo")  # the default budget takes a minute
    harm = page.locator(".bk-input-group", has_text="Harmonics").locator("input").first
    harm.fill("3")
    harm.press("Enter")
    page.locator("select").filter(has_text="processes").select_option("thread")
    page.get_by_role("button", name="Run identification").click()
    wait_data(page, "it_conv", "iteration", "d.length >= 2", timeout=150)
    t_end = time.time() + 60
    while text_of(page, ".ident-status p").startswith("running") and time.time() < t_end:
        time.sleep(0.2)
    status = text_of(page, ".ident-status p")
    assert re.match(r"(completed|not converged|stopped by an error): \d iteration", status), status
    if status.startswith("stopped"):  # an engine failure is shown in the page, iterations kept
        assert "identification failed" in text_of(page, ".ident-error p")
    assert data(page, "it_conv", "sigma_p")[:2] == [pytest.approx(1.2), pytest.approx(0.6)]  # (L + 1 - n) sigma_p
    n_it = len(data(page, "it_conv", "iteration"))
    wait_text(page, ".it-info p", f"Iteration {n_it} of {n_it}")
    box_last = [data(page, "it_box", k)[0] for k in ("left", "right", "bottom", "top")]
    assert box_last != [-1000.0, 1000.0, -10000.0, 10000.0]  # later boxes come from the posteriors
    assert len(data(page, "it_bands", "amplitude")) > 5
    assert len(data(page, "it_obs", "V")) == 8
    time.sleep(0.5)
    shot(page, "identify_idb_last_iteration")
    page.locator(".it-keys").first.click()  # (focus out of any input: the arrow keys step)
    for _ in range(n_it - 1):
        page.keyboard.press("ArrowLeft")
    wait_text(page, ".it-info p", f"Iteration 1 of {n_it}")
    wait_data(page, "it_box", "left", "d[0] === 0")  # the fundamental domain Ka2 >= 0 (issue #14)
    assert [data(page, "it_box", k)[0] for k in ("left", "right", "bottom", "top")] == [0.0, 1000.0, -10000.0, 10000.0]
    time.sleep(0.3)
    shot(page, "identify_idb_first_iteration")
    for _ in range(n_it - 1):
        page.keyboard.press("ArrowRight")
    wait_text(page, ".it-info p", f"Iteration {n_it} of {n_it}")
    assert [data(page, "it_box", k)[0] for k in ("left", "right", "bottom", "top")] == box_last


TR9_RECORDS = ROOT / "tests" / "data" / "tr9_pseudo1_records.json"


@pytest.mark.slow
def test_tr9_pseudo_data_and_arclength_iterations(page, server):
    """tr9 in the Identify pane: the pseudo data of thesis §6.5 are generated by the server and drawn;
    the iterations of a TR9 identification (precomputed with the app's demo budget by
    tests/data/make_tr9_records.py: running it here takes about two minutes) open and step."""
    pytest.importorskip("flutterlab.identify")
    t0 = time.time()
    open_app(page, server)
    page.get_by_text("Identify", exact=True).click()
    page.get_by_role("button", name="Run identification").wait_for(timeout=30000)
    page.locator(".ident-model select").select_option("tr9")
    wait_text(page, ".ident-status p", "generating TR9 pseudo data 1", timeout=30)
    # the status and the data-source widget are separate document updates: under load the browser may show
    # the first before the second (seen once in a full-suite run), so wait for the widget's value too
    t_end = time.time() + 30
    while page.locator(".ident-source select").input_value() != "TR9 pseudo data 1 (beta_1C)" and time.time() < t_end:
        time.sleep(0.1)
    assert page.locator(".ident-source select").input_value() == "TR9 pseudo data 1 (beta_1C)"
    wait_text(page, ".ident-status p", "6 observations of beta_1C", timeout=120)  # H = 12 continuation
    status = text_of(page, ".ident-status p")
    assert "truth Kb2 = -31.32, Kb3 = 590.6" in status, status
    assert page.locator(".ident-dof select").input_value() == "beta_1C"
    wait_data(page, "it_obs", "V", "d.length === 6")
    V = data(page, "it_obs", "V")
    assert all(150 < v < 350 for v in V)
    assert data(page, "it_box", "left") == [-40.0] and data(page, "it_box", "top") == [800.0]  # the prior box
    shot(page, "identify_tr9_pseudo_data")
    t_data = time.time() - t0
    # the iterations of an identification on these data, saved as records.json, open in the pane
    page.locator(".ident-records-upload input[type=file]").set_input_files(str(TR9_RECORDS))
    wait_text(page, ".ident-status p", "opened tr9_pseudo1_records.json", timeout=30)
    assert "(arclength surrogates, 6 observations of beta_1C)" in text_of(page, ".ident-status p")
    wait_text(page, ".it-info p", "Iteration 2 of 2")
    wait_data(page, "it_arc_ellipses", "V", "d.length >= 10")
    ell_last = data(page, "it_arc_ellipses", "V")
    xs = data(page, "it_arc_ellipses", "xs")
    assert len(xs) == len(ell_last) and all(len(x) > 20 for x in xs)
    p = data(page, "it_arc_ellipses", "p_stable")
    assert all(0.0 <= v <= 1.0 for v in p)
    mean = data(page, "it_arc_mean_stable", "xs") + data(page, "it_arc_mean_unstable", "xs")
    assert mean and sum(len(m) for m in mean) >= len(ell_last)
    assert data(page, "it_bands", "amplitude") == []  # the amplitude bands are not drawn for these records
    assert len(data(page, "it_obs", "V")) == 6 and data(page, "it_truth", "x") == [-31.32]
    assert len(data(page, "it_stab", "x")) == len(ell_last)
    time.sleep(0.5)
    shot(page, "identify_tr9_arclength_last_iteration")
    page.locator(".it-keys").first.click()
    page.keyboard.press("Home")
    wait_text(page, ".it-info p", "Iteration 1 of 2")
    wait_data(page, "it_arc_ellipses", "V", "JSON.stringify(d) !== JSON.stringify(a)", ell_last)
    assert data(page, "it_box", "left") == [-40.0]
    time.sleep(0.3)
    shot(page, "identify_tr9_arclength_first_iteration")
    page.keyboard.press("End")
    wait_text(page, ".it-info p", "Iteration 2 of 2")
    wait_data(page, "it_arc_ellipses", "V", "JSON.stringify(d) === JSON.stringify(a)", ell_last)
    assert page.errors == [], page.errors
    print(f"TR9 pseudo data shown after {t_data:.1f} s; test {time.time() - t0:.1f} s")


def test_sessions_keep_separate_state(browser, server):
    """Two sessions: their state is their own, and one's identification does not block the other's page."""
    ctxs = [browser.new_context(viewport={"width": 1400, "height": 1000}) for _ in range(2)]
    try:
        a, b = (c.new_page() for c in ctxs)
        blocked = block_external(a) + block_external(b)
        open_app(a, server)
        open_app(b, server)
        yb = data(b, "src_points", "y")
        # session b starts a long identification (thesis budget, a seed not in the run store)
        b.get_by_text("Identify", exact=True).click()
        b.get_by_role("button", name="Run identification").wait_for(timeout=30000)
        b.locator("select").filter(has_text="demo").select_option("thesis")
        seed = b.locator(".bk-input-group", has_text="Seed").locator("input").first
        seed.fill(str(int(time.time()) % 100000 + 1000))
        seed.press("Enter")
        b.get_by_role("button", name="Run identification").click()
        wait_text(b, ".ident-status p", "HBM runs", timeout=60)
        # meanwhile session a changes a parameter and gets its new diagram promptly
        entry = a.locator(".nl-Ka2 input")
        entry.fill("900")
        t0 = time.time()
        entry.press("Enter")
        wait_text(a, ".run-status p", "Ka2=900")
        while "v_max reached" not in text_of(a, ".run-status p") and time.time() < t0 + 30:
            time.sleep(0.05)
        assert "v_max reached" in text_of(a, ".run-status p")
        # not blocked: a's diagram arrived while b's identification (minutes long) is still running
        assert text_of(b, ".ident-status p").startswith("running"), text_of(b, ".ident-status p")
        assert data(a, "src_points", "y") != yb
        # session b's explorer is untouched
        assert data(b, "src_points", "y") == yb
        b.get_by_text("Explore", exact=True).click()
        wait_text(b, ".run-status p", "Ka2=750.67")
        b.get_by_text("Identify", exact=True).click()
        b.get_by_role("button", name="Stop").last.click()
        wait_text(b, ".ident-status p", "cancelled", timeout=60)
        a.screenshot(path=str(ARTIFACTS / "sessions_a.png"), full_page=True)
        b.screenshot(path=str(ARTIFACTS / "sessions_b.png"), full_page=True)
        assert blocked == []
    finally:
        for c in ctxs:
            c.close()
    assert server.alive()


def test_closing_the_tab_ends_the_sessions_work(browser, server):
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = ctx.new_page()
    block_external(page)
    open_app(page, server)
    # a long run (about a minute): many harmonics, a wide speed range and time-domain stability at
    # every point (with Hill stability the same branch now takes seconds and could end first)
    page.get_by_role("button", name="time", exact=True).click()
    page.locator(".bk-input-group", has_text="Max points").locator("input").first.fill("5000")
    page.locator(".bk-input-group", has_text="Max points").locator("input").first.press("Enter")
    vmax = page.locator(".bk-input-group", has_text="V max").locator("input").first
    vmax.fill("500")
    vmax.press("Enter")
    h = page.locator(".bk-input-group", has_text="Harmonics H").locator("input").first
    h.fill("40")
    h.press("Enter")
    wait_text(page, ".run-status p", "H=40 time")
    n_before = server.log().count("closed; cancelled its continuation")
    ctx.close()
    t_end = time.time() + 30
    while server.log().count("closed; cancelled its continuation") == n_before and time.time() < t_end:
        time.sleep(0.2)
    assert server.log().count("closed; cancelled its continuation") > n_before, server.log()[-1500:]
    assert server.alive()
