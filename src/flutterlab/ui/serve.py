"""``flutterlab serve``: the app of ``panel serve app/app.py`` on a Panel server, offline."""

from __future__ import annotations

import sys

__all__ = ["serve", "MAX_MESSAGE_BYTES"]

MAX_MESSAGE_BYTES = 16 * 1024 * 1024  # caps an upload's websocket message (files are checked again, smaller)


def _origins(address: str, port: int):
    if address in ("0.0.0.0", "::", "", "*"):
        return "*"  # listening on every interface: pages may come from any host name
    return sorted({f"{address}:{port}", f"localhost:{port}", f"127.0.0.1:{port}"})


def warm_up():
    """Import everything a session needs and run one small continuation (first page loads fast)."""
    from .app import create_app

    try:
        page = create_app(threaded=False)
        page.explorer.close()
    except Exception as exc:  # warming must never stop the server from starting
        print(f"flutterlab serve: warm-up failed ({exc}); continuing", file=sys.stderr)


def serve(port: int = 5006, address: str = "localhost", show: bool = False, warm: bool = True,
          **kwargs) -> int:
    """Serve :func:`flutterlab.ui.app.create_app` at ``http://address:port/`` until interrupted.

    Every browser session gets its own app (own state and worker threads).  All JavaScript and
    CSS is served by this server (no CDN).  Returns 0 on a clean stop, 2 if the port is taken.
    """
    import panel as pn

    from .app import configure, create_app

    configure()
    try:
        server = pn.serve(
            {"app": create_app}, port=int(port), address=address, show=bool(show), start=False,
            title="flutterlab", websocket_max_message_size=MAX_MESSAGE_BYTES,
            websocket_origin=kwargs.pop("websocket_origin", _origins(address, int(port))), threaded=False,
            # a closed tab's session (and its background work) ends within seconds
            check_unused_sessions_milliseconds=kwargs.pop("check_unused_sessions_milliseconds", 1000),
            unused_session_lifetime_milliseconds=kwargs.pop("unused_session_lifetime_milliseconds", 3000),
            **kwargs,
        )
    except OSError as exc:
        print(f"flutterlab serve: error: cannot listen on {address}:{port}: {exc}", file=sys.stderr)
        return 2
    if warm:  # after binding: a taken port is reported at once
        warm_up()
    url = f"http://{address}:{server.port}/app"
    print(f"flutterlab app at {url}", flush=True)
    try:
        server.start()
        if show:
            server.show("/app")
        server.io_loop.start()
    except KeyboardInterrupt:
        pass
    finally:
        try:
            server.stop()
        except Exception:
            pass
    return 0
