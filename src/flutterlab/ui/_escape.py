"""Escaping of user-provided text for the page (one place; every pane showing user strings calls it).

Model names, descriptions, DoF and parameter names, column names and file names come from
uploaded files and are hostile until escaped: a parameter named ``<img src=x onerror=...>``
must show as that text and never run.  Panel's ``Markdown``/``Alert``/``HTML`` panes and
Tabulator's column titles render HTML, so text shown there goes through :func:`text` (or
:func:`markdown_text` for panes bound to a parameter); a user string that names a CSS class goes
through :func:`css_class` (never the raw string).
"""

from __future__ import annotations

import hashlib
import html
import re

__all__ = ["text", "markdown_text", "css_class", "titles", "bound_markdown", "error_alert"]

_MD_LINK = str.maketrans({"[": "&#91;", "]": "&#93;", "`": "&#96;"})
_CSS_OK = re.compile(r"[^A-Za-z0-9_-]")
#: a dot before a letter of any script (a domain name to the renderer's linkify, evil.com or evil.рф; numbers such as
#: 1.5 keep theirs)
_AUTOLINK_DOT = re.compile(r"\.(?=[^\W\d_])")
#: an empty inline element: it splits the text the renderer scans for links and adds no character (the page's text,
#: search and copy stay the same; a zero-width space would not)
_BREAK = "<span></span>"


def text(s) -> str:
    """``s`` as inert HTML text: ``& < > " '`` become entities (shows the same characters)."""
    return html.escape("" if s is None else str(s), quote=True)


def markdown_text(s) -> str:
    """Text for a Markdown pane: HTML-escaped, without link/code syntax (``[]`` and backticks) and without the
    shapes the renderer turns into links by itself (``https://...``, ``www.``, ``evil.com/x``, ``me@evil.com``:
    an empty ``<span>`` splits their ``//``, and goes before their dots and ``@``, so the text reads the same
    and links nowhere).

    Markdown emphasis written by the app itself (``**bold**``, ``_italic_``) still renders.
    """
    t = text(s).translate(_MD_LINK)
    # "//" too: linkify takes "//host/x" (protocol-relative, an IP or localhost) as a link on its own
    t = _AUTOLINK_DOT.sub(_BREAK + ".", t).replace("//", "/" + _BREAK + "/").replace("@", _BREAK + "@")
    return t


def css_class(prefix: str, s) -> str:
    """A CSS class for a user string: ``prefix-`` + its safe characters (+ a short hash if any were dropped)."""
    raw = "" if s is None else str(s)
    safe = _CSS_OK.sub("_", raw)[:40]
    if safe != raw:
        safe += "-" + hashlib.sha1(raw.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{prefix}-{safe}"


def titles(columns) -> dict:
    """Tabulator ``titles`` (column name -> escaped title): Tabulator renders titles as HTML."""
    return {str(c): text(c) for c in columns}


def bound_markdown(parameter):
    """``pn.pane.Markdown(bound_markdown(self.param.status))``: the parameter's value, escaped, kept in sync."""
    import panel as pn

    return pn.bind(markdown_text, parameter)


def error_alert(owner, name: str = "error", **pane_options):
    """A danger ``pn.pane.Alert`` that shows parameter ``name`` of ``owner`` (an error message, often quoting a user's
    file or typed text) through :func:`markdown_text`, visible while the message is not empty."""
    import panel as pn

    alert = pn.pane.Alert(markdown_text(getattr(owner, name)), alert_type="danger", visible=bool(getattr(owner, name)),
                          **pane_options)

    def show(event):
        alert.object = markdown_text(event.new)
        alert.visible = bool(event.new)

    owner.param.watch(show, name)
    return alert
