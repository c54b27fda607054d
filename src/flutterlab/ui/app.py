"""The app's page: Explore (continuation), Identify (IDB/PIDB iterations), Model selection.

:func:`create_app` builds one session's page (called once per browser session by
``panel serve app/app.py`` and by ``flutterlab serve``); :func:`configure` loads the Panel
extensions the page needs, with every resource served by the Panel server itself (no CDN,
no web fonts), so the app works offline.
"""

from __future__ import annotations

import logging

__all__ = ["configure", "create_app", "APP_CSS"]

log = logging.getLogger(__name__)

APP_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif; }
.fl-header { background: #1f3b73; color: white; padding: 6px 16px; }
.fl-header h1 { margin: 4px 0; font-size: 22px; }
"""

_configured = False


def configure():
    """Load the Panel extensions of the app (idempotent); resources are served locally."""
    global _configured
    import panel as pn

    if _configured and pn.state.curdoc is None:
        return
    pn.extension("tabulator", raw_css=[APP_CSS], design="native", notifications=False, inline=False)
    _configured = True


def create_app(model: str | None = None, threaded: bool | None = None):
    """One session's page: a ``pn.Column`` with the header and the tabs.

    When served, closing the tab cancels the session's background work.
    """
    import panel as pn

    from .explorer import Explorer
    from .picker import DEFAULT_MODEL

    explorer = Explorer(model=model or DEFAULT_MODEL, threaded=threaded)
    viewers = [explorer]

    shared = {}

    def identify_viewer():
        if "identify" not in shared:
            from .identify import IdentifyViewer

            shared["identify"] = IdentifyViewer(threaded=threaded)
            viewers.append(shared["identify"])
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
        "<h1>flutterlab</h1><div>limit-cycle oscillations of nonlinear aeroelastic systems: harmonic-balance "
        "continuation, Floquet stability, Bayesian identification</div>",
        css_classes=["fl-header"], sizing_mode="stretch_width",
    )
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
