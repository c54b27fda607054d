"""Helpers for driving the app in a real browser (browser tests and ``bench/bench_app.py``).

* :class:`AppServer` starts ``flutterlab serve`` (or ``panel serve app/app.py``) in a
  subprocess on a free port and waits until it answers.
* :func:`launch_chromium` starts Debian's Chromium through Playwright with the flags this
  machine needs; :func:`block_external` lets only local requests through (the app must work
  offline) and records the blocked ones.
* :data:`JS_DATA` reads a named ``ColumnDataSource`` of the page's Bokeh document.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import sys
import time
import urllib.request
from pathlib import Path

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "OFFLINE_ARGS", "AppServer", "free_port", "chromium_path", "launch_chromium",
           "block_external", "record_external", "JS_DATA", "JS_POINT_XY", "JS_SET_SELECTED", "wait_for_js"]

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]

# value of a data column of the source named `name` (null when the source is not on the page)
JS_DATA = """([name, col]) => {
  for (const doc of (window.Bokeh ? Bokeh.documents : [])) {
    const m = doc.get_model_by_name(name);
    if (m) { const v = m.data[col]; return v ? Array.from(v) : null; }
  }
  return null;
}"""

JS_SET_SELECTED = """([name, i]) => {
  for (const doc of Bokeh.documents) {
    const m = doc.get_model_by_name(name);
    if (m) { m.selected.indices = [i]; return true; }
  }
  return false;
}"""


# page coordinates of point i of source `src` (columns x, y) in figure `fig`
JS_POINT_XY = """([fig, src, i, xcol, ycol]) => {
  for (const doc of Bokeh.documents) {
    const f = doc.get_model_by_name(fig), s = doc.get_model_by_name(src);
    if (!f || !s) continue;
    const view = Bokeh.index.find_one(f);
    if (!view) return null;
    const r = view.canvas_view.el.getBoundingClientRect();
    return [r.left + view.frame.x_scale.compute(s.data[xcol][i]), r.top + view.frame.y_scale.compute(s.data[ycol][i])];
  }
  return null;
}"""


def chromium_path() -> str | None:
    """Debian's Chromium, if installed."""
    if os.path.exists(CHROMIUM):
        return CHROMIUM
    return shutil.which("chromium")


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class AppServer:
    """The app served in a subprocess: ``with AppServer() as srv: page.goto(srv.url)``.

    ``how="cli"`` runs ``python -m flutterlab.cli serve`` (plus ``args``); ``how="panel"`` runs
    ``panel serve app/app.py`` from the repository root (``root``); ``how="script"`` runs
    ``python SCRIPT --port P --address 127.0.0.1`` (plus ``args``), a script that serves the app
    like the serve command (e.g. with a probe of the test's own).
    """

    def __init__(self, how: str = "cli", port: int | None = None, root: str | Path | None = None,
                 timeout: float = 60.0, env: dict | None = None, args=(), script: str | Path | None = None):
        if (how == "script") != (script is not None):
            raise ValueError("a script is given with how='script', and only then")
        self.how = how
        self.script = script
        self.args = [str(a) for a in args]  # more options of the serve command
        self.port = port or free_port()
        self.root = Path(root) if root else Path(__file__).resolve().parents[3]
        self.timeout = timeout
        self.env = env
        self.proc: subprocess.Popen | None = None
        self.log_path = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/app"

    def start(self):
        env = dict(os.environ)
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        src = str(self.root / "src")
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        # a cold run store per server: results stored by earlier test runs must not shortcut this one
        env["FLUTTERLAB_APP_STORE"] = os.path.join(tempfile.mkdtemp(prefix="flutterlab-app-store-"), "runs.sqlite")
        if self.env:
            env.update(self.env)
        if self.how == "cli":
            cmd = [sys.executable, "-m", "flutterlab.cli", "serve", "--port", str(self.port), "--address", "127.0.0.1",
                   *self.args]
        elif self.how == "script":
            cmd = [sys.executable, str(self.script), "--port", str(self.port), "--address", "127.0.0.1", *self.args]
        else:
            cmd = [sys.executable, "-m", "panel", "serve", str(self.root / "app" / "app.py"), "--port", str(self.port),
                   "--address", "127.0.0.1", "--allow-websocket-origin", f"127.0.0.1:{self.port}", "--warm"]
        fd, self.log_path = tempfile.mkstemp(prefix="flutterlab-app-", suffix=".log")
        self._log = os.fdopen(fd, "w")
        self.proc = subprocess.Popen(cmd, cwd=str(self.root), env=env, stdout=self._log, stderr=subprocess.STDOUT)
        t_end = time.time() + self.timeout
        while time.time() < t_end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"app server exited with {self.proc.returncode}:\n{self.log()}")
            try:
                with urllib.request.urlopen(self.url, timeout=10) as r:
                    if r.status == 200:
                        return self
            except Exception:
                time.sleep(0.3)
        self.stop()
        raise TimeoutError(f"app server did not answer within {self.timeout} s:\n{self.log()}")

    def log(self) -> str:
        try:
            return Path(self.log_path).read_text()[-4000:]
        except Exception:
            return ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        try:
            self._log.close()
        except Exception:
            pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


# every host name but the local ones resolves to nothing: requests that leave the machine fail
# inside Chromium, without a Python route handler in the way (used for timing)
OFFLINE_ARGS = ["--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost, EXCLUDE 127.0.0.1"]


def launch_chromium(playwright, headless: bool = True, offline: bool = False):
    """Chromium through Playwright (Debian's binary, flags this machine needs).

    ``offline=True`` also makes every non-local host name unresolvable (see :func:`record_external`).
    """
    args = CHROMIUM_ARGS + (OFFLINE_ARGS if offline else [])
    return playwright.chromium.launch(executable_path=chromium_path(), args=args, headless=headless)


def record_external(page) -> list:
    """Collect the URLs of requests to other machines (with ``offline=True`` they fail)."""
    seen: list[str] = []
    local = ("http://127.0.0.1", "ws://127.0.0.1", "http://localhost", "ws://localhost", "data:", "blob:")
    page.on("request", lambda r: None if r.url.startswith(local) else seen.append(r.url))
    return seen


def block_external(page) -> list:
    """Abort every request that is not to this machine; returns the list of blocked URLs."""
    blocked: list[str] = []
    local = ("http://127.0.0.1", "ws://127.0.0.1", "http://localhost", "ws://localhost", "data:", "blob:")

    def route(r):
        u = r.request.url
        if u.startswith(local):
            r.continue_()
        else:
            blocked.append(u)
            r.abort()

    page.route("**/*", route)
    return blocked


def wait_for_js(page, fn: str, arg=None, timeout: float = 30.0, interval: float = 0.05):
    """Poll ``page.evaluate(fn, arg)`` until truthy (returns it) or raise TimeoutError."""
    t_end = time.perf_counter() + timeout
    while True:
        v = page.evaluate(fn, arg)
        if v:
            return v
        if time.perf_counter() > t_end:
            raise TimeoutError(f"timed out waiting for {fn[:60]!r}")
        time.sleep(interval)
