"""The app's page: Explore (continuation), Identify (IDB/PIDB iterations), Model selection.

:func:`create_app` builds one session's page (called once per browser session by
``panel serve app/app.py`` and by ``flutterlab serve``); :func:`configure` loads the Panel
extensions the page needs, with every resource served by the Panel server itself (no CDN,
no web fonts), so the app works offline.
"""

from __future__ import annotations

import json
import logging
import math

__all__ = ["configure", "create_app", "APP_CSS", "URL_KEYS", "link_state"]

log = logging.getLogger(__name__)

#: Explorer parameters kept in the page's query string (a link reopens the same view); ``model``
#: (the picker's), ``nl`` (nonlinear parameter values, JSON) and ``tab`` are added to these.
URL_KEYS = {"harmonics": "H", "stability": "method", "v_min": "vmin", "v_max": "vmax", "max_points": "points",
            "follow": "branches", "dof": "dof", "measure": "measure", "nonlinear": "nl"}
TAB_NAMES = ("explore", "identify", "selection")
_MAX_ARG = 2000  # longest query value read (a link is typed or pasted: anything longer is not ours)


def link_state(args: dict) -> tuple[dict, str | None, list[str]]:
    """Read a link's query arguments (``{name: [bytes or str]}``, hostile) into Explorer keyword
    arguments, the model and the tab; returns ``(kwargs, model, problems)``.  A value that is not
    valid for its parameter is left out and named in ``problems`` (the page says so)."""
    from .. import get_model, list_presets
    from .explorer import Explorer

    def one(name):
        v = args.get(name)
        if not v:
            return None
        v = v[0] if isinstance(v, (list, tuple)) else v
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        return None if len(v) > _MAX_ARG else str(v)

    problems, kw = [], {}
    model = one("model")
    if model is not None and model not in list_presets():
        problems.append(f"model {model[:40]!r} is not a preset")
        model = None
    p = Explorer.param
    for attr, key in URL_KEYS.items():
        raw = one(key)
        if raw is None:
            continue
        try:
            if attr == "nonlinear":
                val = json.loads(raw)
                names = get_model(model).nonlinear_parameters if model else {}
                if not isinstance(val, dict) or set(val) != set(names):
                    raise ValueError
                val = {k: float(v) for k, v in val.items()}
                if not all(math.isfinite(v) for v in val.values()):
                    raise ValueError
            elif attr in ("harmonics", "max_points"):
                val = int(raw)
                lo, hi = p[attr].bounds
                if not lo <= val <= hi:
                    raise ValueError
            elif attr in ("v_min", "v_max"):
                val = float(raw)
                if not math.isfinite(val) or not 0 <= val <= 1e5:
                    raise ValueError
            elif attr == "dof":
                val = raw  # checked against the model's DoFs by the explorer
            else:
                val = raw.strip('"')
                if val not in p[attr].objects:
                    raise ValueError
            kw[attr] = val
        except (ValueError, TypeError, json.JSONDecodeError):
            problems.append(f"{key} = {raw[:40]!r} is not valid")
    if ("v_min" in kw) != ("v_max" in kw) or kw.get("v_min", 0) >= kw.get("v_max", 1):
        for k in ("v_min", "v_max"):
            if k in kw:
                problems.append(f"{URL_KEYS[k]} needs a valid vmin < vmax")
                kw.pop(k)
    if "dof" in kw and model is not None and kw["dof"] not in get_model(model).dofs:
        problems.append(f"dof = {kw.pop('dof')[:20]!r} is not a DoF of {model}")
    tab = one("tab")
    return kw, model, problems + ([] if tab is None or tab.strip('"') in TAB_NAMES else [f"tab {tab[:20]!r} is unknown"])


class _QuietClosedSockets(logging.Filter):
    """A browser tab closing while the server writes to it is normal: log one info line, no traceback."""

    def filter(self, record):
        exc = record.exc_info[1] if record.exc_info else None
        names = {type(exc).__name__} if exc is not None else set()
        text = record.getMessage()
        if names & {"WebSocketClosedError", "StreamClosedError"} or "WebSocketClosedError" in text \
                or "StreamClosedError" in text:
            record.levelno, record.levelname = logging.INFO, "INFO"
            record.exc_info, record.exc_text, record.stack_info = None, None, None
            record.msg, record.args = "flutterlab: a browser connection closed while a message was sent", ()
            return logging.getLogger(record.name).isEnabledFor(logging.INFO)
        return True


def _quiet_logs():
    f = _QuietClosedSockets()
    for name in ("tornado.application", "tornado.general", "asyncio", "bokeh.server.views.ws",
                 "bokeh.server.protocol_handler", "bokeh.server.session", "bokeh.document.document"):
        lg = logging.getLogger(name)
        if not any(isinstance(x, _QuietClosedSockets) for x in lg.filters):
            lg.addFilter(f)

APP_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif; }
.fl-header { background: #1f3b73; color: white; padding: 2px 16px; }
.fl-header h1 { margin: 2px 12px 0 0; font-size: 20px; display: inline-block; }
.fl-header span { font-size: 13px; opacity: 0.9; }
"""

_configured = False


def configure():
    """Load the Panel extensions of the app (idempotent); resources are served locally."""
    global _configured
    import panel as pn

    if _configured and pn.state.curdoc is None:
        return
    from . import stepper  # noqa: F401  (its ReactiveHTML model is registered before the first page)

    pn.extension("tabulator", raw_css=[APP_CSS], design="native", notifications=False, inline=False)
    _quiet_logs()
    _configured = True


def _local_stylesheets(doc) -> None:
    """Point the session's component stylesheets at this server, never the CDN.

    Panel takes a model's stylesheet urls from the document's ``dist_url`` template variable, and falls back to its
    CDN when it is not set; it sets it only when it renders the page (and then patches the models under the page's
    roots).  Once, in CI with Panel 1.9.6, a session's page asked the CDN for listpanel.css, the theme's default.css
    and native.css, button.css, ... (the browser tests refuse any request that leaves the machine); not reproduced
    since, so which models kept CDN urls is inferred.  Set here, before any model of the session is built, it is the
    same value Panel sets for a server with local resources.
    """
    from panel.io.resources import LOCAL_DIST
    from panel.io.state import state

    doc._template_variables.setdefault("dist_url", f"{state.rel_path}/{LOCAL_DIST}" if state.rel_path else LOCAL_DIST)


def create_app(model: str | None = None, threaded: bool | None = None):
    """One session's page: a ``pn.Column`` with the header and the tabs.

    When served, closing the tab cancels the session's background work.
    """
    import panel as pn

    from .explorer import Explorer
    from .picker import DEFAULT_MODEL

    served = pn.state.curdoc is not None and pn.state.curdoc.session_context is not None
    if served:
        _local_stylesheets(pn.state.curdoc)
    kw, link_model, problems = link_state(pn.state.session_args or {}) if served and model is None else ({}, None, [])
    explorer = Explorer(model=model or link_model or DEFAULT_MODEL, threaded=threaded, **kw)
    if problems:
        explorer.error = "this link has values that were ignored: " + "; ".join(problems)
    viewers = [explorer]

    shared = {}

    def identify_viewer():
        if "identify" not in shared:
            from .identify import IdentifyViewer

            iv = shared["identify"] = IdentifyViewer(threaded=threaded)
            viewers.append(iv)
            # the Identify pane opens on the model being explored, when it can identify it
            if explorer.picker.model in iv.param.model.objects and iv.model != explorer.picker.model:
                iv.model = explorer.picker.model
        return shared["identify"]

    def identify_tab():
        try:
            return identify_viewer()
        except ImportError as exc:  # the identification engine is optional for the explorer
            return pn.pane.Alert(f"identification is not available: {exc}", alert_type="warning")

    def selection_tab():
        try:
            from .identify import SelectionViewer

            sv = SelectionViewer(source=identify_viewer(), threaded=threaded)
        except ImportError as exc:
            return pn.pane.Alert(f"model selection is not available: {exc}", alert_type="warning")
        viewers.append(sv)
        return sv

    header = pn.pane.HTML(
        "<div style='color:white;white-space:nowrap;overflow:hidden;text-overflow:ellipsis'>"
        "<span style='font-size:20px;font-weight:bold;margin-right:14px'>flutterlab</span>"
        "<span style='font-size:13px;opacity:0.9'>limit-cycle oscillations of nonlinear aeroelastic systems: "
        "harmonic-balance continuation, Floquet stability, Bayesian identification</span></div>",
        css_classes=["fl-header"], sizing_mode="stretch_width",
    )
    # "copy link": the page's address holds the configuration (see URL_KEYS)
    copy_btn = pn.widgets.Button(label="Copy link", width=100, css_classes=["copy-link"], margin=(6, 16, 4, 0),
                                 description="copy a link that reopens this view (model, parameters, H, method, range, tab)")
    copy_btn.js_on_click(code="""
const url = window.location.href;
const done = () => { cb_obj.label = 'Link copied'; setTimeout(() => { cb_obj.label = 'Copy link'; }, 2000); };
if (navigator.clipboard && window.isSecureContext) {
  navigator.clipboard.writeText(url).then(done, () => { window.prompt('Copy this link:', url); });
} else { window.prompt('Copy this link:', url); }
""")
    header = pn.Row(header, copy_btn, sizing_mode="stretch_width", styles={"background": "#1f3b73"})
    # the Identify and Model selection panes are built the first time their tab is opened (once:
    # the placeholder's content is set a single time, so no widget is ever re-rendered under the user)
    def boundaries_tab():  # issue #12: fold and Hopf curves; a clicked point opens its branch in Explore
        from .boundaries import BoundariesViewer

        bv = BoundariesViewer(explorer, threaded=threaded, on_show=lambda: setattr(tabs, "active", 0),
                              identification=lambda: shared.get("identify"))
        viewers.append(bv)
        return bv

    lazy = {1: (pn.Column(sizing_mode="stretch_width"), identify_tab),
            2: (pn.Column(sizing_mode="stretch_width"), selection_tab),
            3: (pn.Column(sizing_mode="stretch_width"), boundaries_tab)}
    tabs = pn.Tabs(("Explore", explorer), ("Identify", lazy[1][0]), ("Model selection", lazy[2][0]),
                   ("Boundaries", lazy[3][0]), dynamic=True, sizing_mode="stretch_width")

    def on_tab(event):
        entry = lazy.pop(event.new, None)
        if entry is not None:
            holder, build = entry
            holder.objects = [build()]

    tabs.param.watch(on_tab, "active")

    if served and pn.state.location is not None:
        loc = pn.state.location
        tab = (pn.state.session_args or {}).get("tab")
        if tab:
            name = (tab[0].decode("utf-8", "replace") if isinstance(tab[0], bytes) else str(tab[0])).strip('"')
            if name in TAB_NAMES and TAB_NAMES.index(name) != tabs.active:
                tabs.active = TAB_NAMES.index(name)
        from urllib.parse import urlencode

        def query() -> dict:
            q = {}
            if not explorer.picker.model.startswith("upload:"):  # an uploaded file cannot travel in a link
                q["model"] = explorer.picker.model
            for attr, key in URL_KEYS.items():
                v = getattr(explorer, attr)
                if attr == "nonlinear":
                    if "model" in q:
                        q[key] = json.dumps({k: float(x) for k, x in v.items()})
                elif isinstance(v, float):
                    q[key] = f"{v:.10g}"
                else:
                    q[key] = str(v)
            q["tab"] = TAB_NAMES[tabs.active] if 0 <= tabs.active < len(TAB_NAMES) else TAB_NAMES[0]
            return q

        def push(*_):
            search = "?" + urlencode(query())
            if loc.search != search:
                loc.search = search

        explorer.param.watch(push, list(URL_KEYS))
        explorer.picker.param.watch(push, "model")
        tabs.param.watch(push, "active")
        pn.state.onload(push)

    def cleanup(session_context):
        busy = []
        for v in viewers:
            for w in (getattr(v, "worker", None), getattr(v, "aux", None)):
                if w is not None and w.busy and w.current is not None:
                    busy.append(w.current.name)
            try:
                v.close()
            except Exception:  # pragma: no cover
                log.exception("flutterlab ui: closing a viewer failed")
        sid = getattr(session_context, "id", "?")
        print(f"flutterlab: session {sid} closed" + (f"; cancelled its {', '.join(busy)}" if busy else ""),
              flush=True)

    if pn.state.curdoc is not None and pn.state.curdoc.session_context is not None:
        pn.state.on_session_destroyed(cleanup)
    page = pn.Column(header, tabs, sizing_mode="stretch_width")
    page.explorer = explorer  # handles for tests and notebooks
    page.viewers = viewers
    return page
