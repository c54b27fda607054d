"""Time of ``flutterlab plot`` per output kind (PNG + standalone HTML), cold and warm.

Makes one output of each command in a temporary folder (continue, convergence, simulate, pseudo,
flutter, a small identify), then measures

* cold: ``flutterlab plot PATH`` in a fresh process (imports of matplotlib, Bokeh and flutterlab
  included), best of ``--repeats``;
* warm: :func:`flutterlab.figures.plot_output` in this process after a first call, best of
  ``--repeats``, split into PNG (matplotlib) and HTML (Bokeh) time;

and the file sizes.  Prints the table and writes ``bench/results/figures.json`` with the load average.

    python bench/bench_figures.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flutterlab import __version__  # noqa: E402
from flutterlab.cli import main  # noqa: E402

COMMANDS = {
    "continue": (["continue", "rig-cfg1-lee", "-H", "8", "--v-max", "22", "--out", "{d}/b1"], "b1"),
    "convergence": (["convergence", "rig-cfg1-lee", "--harmonics", "1,3,5,8", "--speeds", "16", "--v-max", "18.5",
                     "--out", "{d}/conv"], "conv"),
    "simulate": (["simulate", "rig-cfg1-lee", "--speed", "16", "--t-end", "60", "--dt", "0.005",
                  "--out", "{d}/th.csv"], "th.csv"),
    "pseudo": (["pseudo", "rig-cfg1-lee", "--seed", "1", "--out", "{d}/ps.csv"], "ps.csv"),
    "flutter": (["flutter", "rig-cfg1-lee", "--v-max", "40", "--out", "{d}/fl"], "fl"),
    "identify": (["identify", "rig-cfg1-lee", "--data", "{d}/ps.csv", "--dof", "h", "--params", "Ka2,Ka3",
                  "--prior", "Ka2=300:1200", "--prior", "Ka3=2000:8000", "--method", "sdb", "--scheduler", "serial",
                  "--setting", "n_increment=10,n_validation=6,min_train=20,max_train=30,n_samples=400",
                  "--out", "{d}/id"], "id"),
}


def main_(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    from flutterlab.figures import load_output
    from flutterlab.figures.static import render_png
    from flutterlab.figures.web import render_html

    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OPENBLAS_NUM_THREADS="1")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (cmd, rel) in COMMANDS.items():
            assert main([c.format(d=tmp) for c in cmd]) in (0, 1), name
        for name, (_, rel) in COMMANDS.items():
            path = Path(tmp) / rel
            cold = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "flutterlab.cli", "plot", str(path)], env=env, check=True,
                               capture_output=True)
                cold.append(time.perf_counter() - t0)
            out = load_output(path)
            render_png(out), render_html(out)  # warm-up
            load, png, html = [], [], []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                out = load_output(path)
                t1 = time.perf_counter()
                p = render_png(out)
                t2 = time.perf_counter()
                h = render_html(out)
                t3 = time.perf_counter()
                load.append(t1 - t0), png.append(t2 - t1), html.append(t3 - t2)
            rows[name] = {"cold_s": min(cold), "warm_load_s": min(load), "warm_png_s": min(png),
                          "warm_html_s": min(html), "png_bytes": p.stat().st_size, "html_bytes": h.stat().st_size}
    print(f"{'output':12s} {'cold s':>8s} {'load s':>8s} {'PNG s':>8s} {'HTML s':>8s} {'PNG kB':>8s} {'HTML kB':>8s}")
    for k, r in rows.items():
        print(f"{k:12s} {r['cold_s']:8.2f} {r['warm_load_s']:8.3f} {r['warm_png_s']:8.3f} {r['warm_html_s']:8.3f} "
              f"{r['png_bytes'] / 1e3:8.0f} {r['html_bytes'] / 1e3:8.0f}")
    res = {"flutterlab_version": __version__, "command": "python bench/bench_figures.py --repeats "
           f"{args.repeats}", "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "load_average": os.getloadavg(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
           "outputs": rows}
    out = ROOT / "bench" / "results" / "figures.json"
    out.write_text(json.dumps(res, indent=2))
    print(f"load average {os.getloadavg()}; wrote {out}")


if __name__ == "__main__":
    main_()
