"""``flutterlab serve``: the app of ``panel serve app/app.py`` on a Panel server, offline."""

from __future__ import annotations

import sys

__all__ = ["serve", "MAX_MESSAGE_BYTES", "is_local", "session_secret", "SECRET_ENV"]

MAX_MESSAGE_BYTES = 16 * 1024 * 1024  # caps an upload's websocket message (files are checked again, smaller)


_LOCAL = {"localhost", "127.0.0.1", "::1", "[::1]"}
#: environment variables holding the secret that signs session ids (Bokeh's own first)
SECRET_ENV = ("BOKEH_SECRET_KEY", "FLUTTERLAB_SECRET_KEY")


def is_local(address: str) -> bool:
    """True for a loopback address (only this machine can connect)."""
    return str(address).strip().lower() in _LOCAL


def _check_origin(origin: str) -> str:
    import re

    o = str(origin).strip()
    if o in ("*", "") or "*" in o:
        raise ValueError(f"--allow-websocket-origin {origin!r}: a wildcard lets any web page drive a session; "
                         "name the host (and port) the app is reached at, e.g. lab.example.org:5006")
    if "://" in o or "/" in o:
        raise ValueError(f"--allow-websocket-origin {origin!r}: give HOST[:PORT], without scheme or path")
    if not re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+)(:[0-9]{1,5})?", o):
        raise ValueError(f"--allow-websocket-origin {origin!r}: not a HOST[:PORT]")
    return o


def _origins(address: str, port: int, allowed=None) -> list[str]:
    """Websocket origins accepted: this machine's names on ``port`` for a local address, plus ``allowed``.

    A non-local address needs ``allowed`` (never ``"*"``: any web page could open and drive a
    session); raises ``ValueError`` otherwise.
    """
    allowed = [_check_origin(o) for o in (allowed or [])]
    if not is_local(address) and not allowed:
        raise ValueError(f"--address {address} listens beyond this machine: pass --allow-websocket-origin "
                         "HOST[:PORT] (repeatable) with the host name(s) browsers use to reach the app")
    local = [f"localhost:{port}", f"127.0.0.1:{port}"] if is_local(address) else []
    return sorted(set(local) | set(allowed))


def session_secret() -> tuple[str, bool]:
    """The secret that signs session ids: ``(secret, from_environment)``; generated when not set."""
    import os

    for var in SECRET_ENV:
        v = os.environ.get(var)
        if v:
            if len(v.encode()) < 32:
                raise ValueError(f"${var} must be at least 32 bytes long to sign sessions")
            return v, True
    from bokeh.util.token import generate_secret_key

    return generate_secret_key(), False


def warm_up():
    """Import everything a session needs and run one small continuation (first page loads fast)."""
    from .app import create_app

    try:
        page = create_app(threaded=False)
        page.explorer.close()
    except Exception as exc:  # warming must never stop the server from starting
        print(f"flutterlab serve: warm-up failed ({exc}); continuing", file=sys.stderr)


def serve(port: int = 5006, address: str = "localhost", show: bool = False, warm: bool = True,
          allow_websocket_origin=None, sign_sessions: bool | None = None, **kwargs) -> int:
    """Serve :func:`flutterlab.ui.app.create_app` at ``http://address:port/`` until interrupted.

    Every browser session gets its own app (own state and worker threads).  All JavaScript and
    CSS is served by this server (no CDN).  ``allow_websocket_origin``: the ``HOST[:PORT]`` names
    browsers reach the app at (required, and never ``"*"``, on a non-local ``address``).  Session
    ids are signed (Bokeh's signed sessions) on a non-local address, or whenever a secret is set in
    ``$BOKEH_SECRET_KEY`` / ``$FLUTTERLAB_SECRET_KEY`` (else a secret is generated per server
    start); ``sign_sessions`` forces either way.  Returns 0 on a clean stop, 2 on bad options or a
    taken port.
    """
    import os

    try:
        origins = kwargs.pop("websocket_origin", None) or _origins(address, int(port), allow_websocket_origin)
        if sign_sessions is None:
            sign_sessions = not is_local(address) or any(os.environ.get(v) for v in SECRET_ENV)
        if sign_sessions:
            secret, from_env = session_secret()
            kwargs.update(sign_sessions=True, secret_key=secret, generate_session_ids=True)
    except ValueError as exc:
        print(f"flutterlab serve: error: {exc}", file=sys.stderr)
        return 2

    import panel as pn

    from .app import configure, create_app

    configure()
    try:
        server = pn.serve(
            {"app": create_app}, port=int(port), address=address, show=bool(show), start=False,
            title="flutterlab", websocket_max_message_size=MAX_MESSAGE_BYTES,
            websocket_origin=origins, threaded=False,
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
    if not is_local(address) or allow_websocket_origin:
        print(f"accepting pages from {', '.join(origins)}; sessions "
              f"{'signed' if sign_sessions else 'not signed'}", flush=True)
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
