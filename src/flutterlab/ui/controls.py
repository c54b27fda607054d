"""Controls of the explorer built from a model: its nonlinear-parameter sliders, the DoF tooltip and the
list of flutter onsets (widgets and escaped text; no state of their own)."""

from __future__ import annotations

import math

from . import _escape as _esc
from .plots import BRANCH_COLORS, split_unit

__all__ = ["nonlinear_sliders", "dof_tooltip", "onsets_html", "checked_input"]

_MEASURE_WORDS = {"amp": "half the peak-to-peak of the reconstructed signal", "a1": "amplitude of the first harmonic",
                  "max": "largest value over a period", "min": "smallest value over a period"}


def checked_input(owner, name: str, label: str, width: int, on_error, integer: bool = False):
    """A number input for parameter ``name`` of ``owner`` that says why it refuses a typed value.

    A widget made with ``from_param`` carries the parameter's bounds to the browser, which then keeps a typed
    value outside them (999 harmonics, NaN) in the field without sending it: nothing happens and nothing is
    said.  This input has no bounds of its own; a value outside the parameter's bounds, or not finite, is
    answered by ``on_error(message)`` and the field goes back to the value in use."""
    import panel as pn

    par = owner.param[name]
    lo, hi = par.bounds if getattr(par, "bounds", None) else (None, None)
    cls = pn.widgets.IntInput if integer else pn.widgets.FloatInput
    w = cls(label=label, value=getattr(owner, name), width=width)
    busy = {"on": False}

    def from_widget(event):
        if busy["on"]:
            return
        v = event.new
        bad = v is None or not math.isfinite(float(v)) or (lo is not None and v < lo) or (hi is not None and v > hi)
        if not bad:
            try:
                setattr(owner, name, v)
                return
            except ValueError:
                bad = True
        rng = f" (allowed: {lo:g} to {hi:g})" if lo is not None and hi is not None else ""
        on_error(f"{label} = {v}: not accepted{rng}; kept {getattr(owner, name)}")
        busy["on"] = True
        try:
            w.value = getattr(owner, name)
        finally:
            busy["on"] = False

    def from_owner(event):
        busy["on"] = True
        try:
            w.value = event.new
        finally:
            busy["on"] = False

    w.param.watch(from_widget, "value")
    owner.param.watch(from_owner, name)
    return w


def nonlinear_sliders(system, values: dict, on_change, on_error=None) -> list:
    """A slider (with its tooltip) per nonlinear parameter of ``system``, at ``values`` (default the
    preset's), spanning +-2 |preset value| around it; ``on_change(name, value)`` is called on a change,
    ``on_error(message)`` for a typed value that is not a finite number (the slider goes back).
    A model without nonlinear parameters gets a note instead."""
    import panel as pn

    out = []
    for k, v in system.nonlinear_parameters.items():
        full = system.units.get(k, "") if getattr(system, "units", None) else ""
        unit, note = split_unit(full)
        span = 2 * abs(v) if v != 0 else 1.0
        name = _esc.text(f"{k} [{unit}]" if unit else k)  # a user string: escaped, never a raw CSS class
        w = pn.widgets.EditableFloatSlider(label=name, value=float(values.get(k, v)),
                                           start=float(v - span), end=float(v + span), step=float(span / 1000),
                                           format="0[.]00000", sizing_mode="stretch_width",
                                           css_classes=[_esc.css_class("nl", k)])
        def changed(event, k=k, w=w):
            if event.new is None:
                return
            if math.isfinite(float(event.new)):
                on_change(k, float(event.new))
            elif event.old is not None and math.isfinite(float(event.old)):
                if on_error is not None:
                    on_error(f"{k} = {event.new}: not a finite number; kept {event.old:g}")
                w.value = event.old

        w.param.watch(changed, "value")
        tip = f"{k}: nonlinear stiffness coefficient of the model" + (f", in {full}" if full else "")
        if note:
            tip += f" ({note})"
        out.append(pn.Row(w, pn.widgets.TooltipIcon(value=_esc.text(tip), margin=(22, 0, 0, 0)),  # renders HTML
                          sizing_mode="stretch_width"))
    if not out:
        out.append(pn.pane.Markdown("_this model has no nonlinear parameters_"))
    return out


def dof_tooltip(system, dof: str, measure: str) -> str:
    """Escaped tooltip text of ``dof`` of ``system`` (its unit and meaning) and the amplitude ``measure``."""
    full = system.units.get(dof, "") if getattr(system, "units", None) else ""
    unit, note = split_unit(full)
    return _esc.text(f"{dof}: {note or 'degree of freedom'}" + (f", in {unit}" if unit else "") +
                     f". Measure: {_MEASURE_WORDS.get(measure, measure)}.")  # a tooltip renders HTML


def onsets_html(onsets, speed_units) -> str:
    """HTML list of the flutter ``onsets`` ``[(V, frequency_Hz), ...]`` in the model's ``speed_units``,
    each in its branch's colour."""
    su = speed_units
    if not onsets:
        return "<div class='fl-onsets'>no flutter onset in the speed range</div>"
    rows = "".join(
        f"<li><span style='color:{BRANCH_COLORS[k % len(BRANCH_COLORS)]};font-weight:bold'>&#9632;</span> "
        f"branch {k + 1}: {su.eq(V, '.4g')}, {su.freq(2 * math.pi * f, '.4g')}</li>"
        for k, (V, f) in enumerate(onsets))
    return f"<div class='fl-onsets'><b>Flutter onsets in range</b><ul style='margin:2px 0 0 0;padding-left:16px'>{rows}</ul></div>"
