"""App responsiveness measured in a real browser (Playwright + Debian's Chromium).

* first page ready: from navigation start in a fresh browser context to the default diagram
  (rig-cfg1-lee, H = 5) drawn, i.e. the run marker says "final" and two animation frames have
  passed since (target < 5 s);
* update after a parameter change: from pressing Enter in the Ka3 entry to the complete new
  diagram on screen (same criterion; target < 1 s), and to the first streamed points.

The server is ``flutterlab serve`` in a subprocess (warmed up as it always is).  Timing runs
in the browser (``performance.now()``), polled on animation frames.  Writes
``bench/results/app.json`` and prints it.

    python bench/bench_app.py [--repeats 5] [--changes 10] [--stability koopman] [--model tr9]

With ``--model tr9`` the page opens on ``?model=tr9`` (a link): "ready" is both branches (from
the onsets at 273.8 and 296.2 m/s) drawn, and the changes are made to Kb3.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flutterlab.ui.testing import AppServer, chromium_path, launch_chromium, record_external  # noqa: E402

# resolves with performance.now() when the run marker matches and two frames have been painted
JS_WAIT_FINAL = """([label]) => new Promise((resolve) => {
  function marker() {
    for (const doc of (window.Bokeh ? Bokeh.documents : [])) {
      const m = doc.get_model_by_name("src_run");
      if (m) return m;
    }
    return null;
  }
  let first = null;
  function poll() {
    const m = marker();
    if (m) {
      const lab = m.data.label[0], fin = m.data.final[0];
      if (first === null && lab.includes(label) && m.data.n[0] > 0) first = performance.now();
      if (lab.includes(label) && fin) {
        requestAnimationFrame(() => requestAnimationFrame(() => resolve([performance.now(), first])));
        return;
      }
    }
    requestAnimationFrame(poll);
  }
  poll();
})"""


def first_page(browser, url, label):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1100})
    page = ctx.new_page()
    blocked = record_external(page)
    page.goto(url, wait_until="commit")
    t_done, _ = page.evaluate(JS_WAIT_FINAL, [label])
    nav = page.evaluate("() => performance.timeOrigin")
    # performance.now() counts from the navigation's time origin
    return ctx, page, t_done / 1000.0, blocked, nav


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5, help="fresh page loads")
    ap.add_argument("--changes", type=int, default=10, help="parameter changes")
    ap.add_argument("--stability", default="hill", choices=["hill", "koopman", "time", "none"])
    ap.add_argument("--model", default="rig-cfg1-lee", choices=["rig-cfg1-lee", "tr9"])
    ap.add_argument("--out", default=None, help="default bench/results/app.json (app_tr9.json with --model tr9)")
    ap.add_argument("--screenshot", help="save the page after the last update to this PNG file")
    args = ap.parse_args(argv)
    nl_name, nl0, nl_step = {"rig-cfg1-lee": ("Ka3", 5007.38, 150.0), "tr9": ("Kb3", 590.6, 20.0)}[args.model]
    if args.out is None:
        args.out = str(ROOT / "bench" / "results" / ("app.json" if args.model == "rig-cfg1-lee" else "app_tr9.json"))
    if chromium_path() is None:
        print("chromium not installed; nothing measured", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    load0 = os.getloadavg()
    out = {"benchmark": "app responsiveness in Chromium", "model": args.model, "harmonics": 5,
           "stability": args.stability}
    with AppServer(how="cli", timeout=120) as srv, sync_playwright() as p:
        browser = launch_chromium(p, offline=True)
        first = []
        blocked_all = []
        for k in range(args.repeats):
            url = srv.url + ("" if args.model == "rig-cfg1-lee" else f"?model={args.model}")
            ctx, page, t, blocked, _ = first_page(browser, url, f"{nl_name}={nl0:.6g}")
            first.append(t)
            blocked_all += blocked
            if k < args.repeats - 1:
                ctx.close()
                time.sleep(1.0)
        # parameter changes in the last page
        if args.stability != "hill":  # the app default
            page.get_by_role("button", name=args.stability, exact=True).click()
            page.evaluate(JS_WAIT_FINAL, [f"H=5 {args.stability}"])
        entry = page.locator(f".nl-{nl_name} input")
        updates, firsts = [], []
        for i in range(args.changes):
            value = nl0 + nl_step * (i + 1) * (1 if i % 2 == 0 else -1)
            entry.fill(f"{value:g}")
            t0 = page.evaluate("() => performance.now()")
            entry.press("Enter")
            t_done, t_first = page.evaluate(JS_WAIT_FINAL, [f"{nl_name}={value:.6g}"])
            updates.append((t_done - t0) / 1000.0)
            if t_first is not None:
                firsts.append((t_first - t0) / 1000.0)
            time.sleep(0.3)
        if args.screenshot:
            page.screenshot(path=args.screenshot)
        n_branches = page.evaluate("""() => { for (const d of Bokeh.documents) { const m = d.get_model_by_name("src_run");
                                           if (m && m.data.branches) return m.data.branches[0]; } return null; }""")
        n_points = page.evaluate("""() => { for (const d of Bokeh.documents) { const m = d.get_model_by_name("src_run");
                                           if (m) return m.data.n[0]; } return null; }""")
        ctx.close()
        browser.close()
    out.update({
        "first_page_ready_s": {"median": statistics.median(first), "max": max(first), "all": first},
        "update_after_change_s": {"median": statistics.median(updates), "max": max(updates), "all": updates},
        "first_points_after_change_s": {"median": statistics.median(firsts) if firsts else None,
                                        "all": firsts},
        "points_in_last_diagram": n_points,
        "branches_in_last_diagram": n_branches,
        "targets_s": {"first_page_ready": 5.0, "update_after_change": 1.0},
        "meets_targets": {"first_page_ready": max(first) < 5.0, "update_after_change": max(updates) < 1.0},
        "external_requests": blocked_all,
        "load_average_before": load0,
        "load_average_after": os.getloadavg(),
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    })
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
