"""One way to step through iterations: a player with its slider, plus the keyboard.

:func:`iteration_stepper` returns a Panel layout that steps ``viewer.index`` (0-based) of an
object with ``index`` and ``n_records`` parameters: the player's buttons (first, previous,
play/pause, next, last) and its slider show the iteration 1-based, and while the stepper is
on the page the arrow keys step, Home goes to the first and End to the last iteration (keys
typed into an input field are left alone).
"""

from __future__ import annotations

import param
from panel.reactive import ReactiveHTML

__all__ = ["KeyStepper", "iteration_stepper"]

_KEYS = {"ArrowLeft": -1, "ArrowUp": -1, "ArrowRight": 1, "ArrowDown": 1, "PageUp": -1, "PageDown": 1}


class KeyStepper(ReactiveHTML):
    """Listens to the page's keyboard while visible; ``key`` holds the last stepping key and a counter."""

    key = param.String(default="")
    hint = param.String(default="keys: \u2190 \u2192 step, Home / End first / last")

    _template = '<div id="keys" class="it-keys" style="font-size:11px;color:#555;white-space:nowrap">${hint}</div>'
    _scripts = {
        "render": """
state.n = 0;
state.handler = (e) => {
  if (keys.offsetParent === null) { return; }           // not on the visible tab
  const t = e.composedPath ? e.composedPath()[0] : e.target;
  const tag = (t && t.tagName) ? t.tagName.toLowerCase() : '';
  if (tag === 'input' || tag === 'textarea' || tag === 'select' || (t && t.isContentEditable)) { return; }
  const ok = ['ArrowLeft', 'ArrowRight', 'ArrowUp', 'ArrowDown', 'Home', 'End', 'PageUp', 'PageDown'];
  if (!ok.includes(e.key) || e.altKey || e.ctrlKey || e.metaKey) { return; }
  e.preventDefault();
  state.n += 1;
  data.key = e.key + ':' + state.n;
};
document.addEventListener('keydown', state.handler);
""",
        "remove": "document.removeEventListener('keydown', state.handler);",
    }


def step_index(index: int, n: int, key: str) -> int:
    """The index after pressing ``key`` (a ``KeyboardEvent.key`` name) at ``index`` of ``n`` records."""
    if n <= 0:
        return 0
    if key == "Home":
        return 0
    if key == "End":
        return n - 1
    return min(max(index + _KEYS.get(key, 0), 0), n - 1)


def iteration_stepper(viewer, interval_ms: int = 1200):
    """Player (with slider, 1-based) and keyboard stepping of ``viewer.index``."""
    import panel as pn

    n0 = max(viewer.n_records, 1)
    player = pn.widgets.Player(label="iteration", start=1, end=max(n0, 2), value=viewer.index + 1, interval=interval_ms,
                               loop_policy="once", width=300, show_loop_controls=False, show_value=False,
                               css_classes=["it-player"],
                               visible_buttons=["first", "previous", "pause", "play", "next", "last"])
    keys = KeyStepper()

    def sync(event=None):
        n = viewer.n_records
        player.end = max(n, 2)  # a player needs start < end; with one record it is disabled
        player.disabled = n < 2
        if player.value != viewer.index + 1:
            player.value = viewer.index + 1

    def from_player(event):
        i = int(event.new) - 1
        if 0 <= i < viewer.n_records and i != viewer.index:
            viewer.index = i

    def from_keys(event):
        name = (event.new or "").split(":")[0]
        i = step_index(viewer.index, viewer.n_records, name)
        if i != viewer.index:
            viewer.index = i

    player.param.watch(from_player, "value")
    keys.param.watch(from_keys, "key")
    viewer.param.watch(sync, ["index", "n_records"])
    sync()
    return pn.Row(player, pn.Column(pn.Spacer(height=14), keys), css_classes=["it-stepper"])
