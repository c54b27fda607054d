"""The prior-box rules of IDB / PIDB (thesis Algorithm 2, line 26, and issue #14).

- :func:`box_from_posterior`: the next box, ``mean +- k std`` (3-sigma rule) or the posterior's
  support (0.1 / 99.9 % quantiles widened by 5 %), within the initial prior; with ``extend`` it
  contains the current box and reaches half a width beyond the edges the posterior pressed against.
- :func:`touching_edges`: the edges (inside the initial prior) a posterior presses against (more than
  2 % of its mass within 5 % of the width).
- :func:`mode_boxes`, :func:`pressed_edges`, :func:`next_boxes`: the same rules per separated mode
  (:mod:`flutterlab.identify.modes`): every mode keeps a box, extended where it presses.
"""

from __future__ import annotations

import numpy as np

from ..inference import Posterior
from .modes import mode_posterior

__all__ = ["touching_edges", "box_from_posterior", "mode_boxes", "pressed_edges", "next_boxes", "extension"]


def touching_edges(post: Posterior, lo, hi, lo0, hi0, edge: float = 0.05, mass: float = 0.02):
    """Box edges (inside the initial prior) that the posterior presses against: more than ``mass``
    of its weight lies within ``edge`` box widths of the edge.  ``(low_touch, high_touch)`` bool arrays.

    An untruncated Gaussian posterior in its own 3-sigma box puts 0.35 % there, one cut at 1.4 sigma 3.8 %."""
    w = hi - lo
    x = post.samples
    wts = np.full(x.shape[0], 1.0 / x.shape[0]) if post.weights is None else post.weights
    eps = 1e-9 * (hi0 - lo0)
    m_lo = wts @ (x <= lo + edge * w)
    m_hi = wts @ (x >= hi - edge * w)
    return (m_lo > mass) & (lo > lo0 + eps), (m_hi > mass) & (hi < hi0 - eps)


def box_from_posterior(post: Posterior, lo, hi, rule: str, k: float, lo0, hi0, extend=None):
    """Next prior box: the posterior's box (3-sigma rule or support) within the initial prior.

    ``extend = (low_touch, high_touch)``: the posterior pressed against those edges of the current
    box in what should have been the last iteration; the next box then contains the current one and
    reaches half a box width beyond each pressed edge."""
    if rule == "3sigma":
        m, s = post.mean(), post.std()
        nlo, nhi = m - k * s, m + k * s
    else:
        q = post.quantile([0.001, 0.999])
        w = q[1] - q[0]
        nlo, nhi = q[0] - 0.05 * w, q[1] + 0.05 * w
    if extend is not None:
        t_lo, t_hi = extend
        w = hi - lo
        nlo, nhi = np.minimum(nlo, lo), np.maximum(nhi, hi)
        nlo = np.where(t_lo, np.minimum(nlo, lo - 0.5 * w), nlo)
        nhi = np.where(t_hi, np.maximum(nhi, hi + 0.5 * w), nhi)
    nlo, nhi = np.maximum(lo0, nlo), np.minimum(hi0, nhi)
    tiny = 1e-6 * (hi0 - lo0)
    bad = ~(nhi - nlo > tiny)
    if np.any(bad):
        c = 0.5 * (nlo + nhi)
        nlo = np.where(bad, np.maximum(lo0, c - tiny), nlo)
        nhi = np.where(bad, np.minimum(hi0, c + tiny), nhi)
    return nlo, nhi


def mode_boxes(post: Posterior, modes, boxes) -> list:
    """The box of ``boxes`` that holds most of each mode's mass (one ``(lower, upper)`` per mode)."""
    out = []
    for md in modes:
        mp = mode_posterior(post, md.members)
        bi = int(np.argmax([np.sum(np.all((mp.samples >= b[0]) & (mp.samples <= b[1]), axis=1) * mp._w())
                            for b in boxes]))
        out.append(boxes[bi])
    return out


def pressed_edges(post: Posterior, modes, mode_box, lo0, hi0, names) -> tuple[list, list]:
    """Per mode ``(low_touch, high_touch)`` of :func:`touching_edges` in its box (None where it presses
    nowhere), and labels of the pressed edges (``"Ka2 low (mode 1)"``)."""
    extend, pressed = [None] * len(modes), []
    for i, md in enumerate(modes):
        mp = mode_posterior(post, md.members)
        t_lo, t_hi = touching_edges(mp, mode_box[i][0], mode_box[i][1], lo0, hi0, mass=0.02)
        if t_lo.any() or t_hi.any():
            extend[i] = (t_lo, t_hi)
            pressed += [f"{nm} {'low' if a else 'high'}" + (f" (mode {i + 1})" if len(modes) > 1 else "")
                        for nm, a, b in zip(names, t_lo, t_hi) if a or b]
    return extend, pressed


def next_boxes(post: Posterior, modes, mode_box, extend, lo, hi, rule: str, k: float, lo0, hi0):
    """The boxes and masses of the next iteration: one box around the posterior (current hull
    ``[lo, hi]``), or with several modes a box per mode (a box around one mode would drop the others)."""
    if len(modes) <= 1:
        nb = box_from_posterior(post, lo, hi, rule, k, lo0, hi0, extend=extend[0] if extend else None)
        return [nb], [1.0]
    boxes = [box_from_posterior(mode_posterior(post, md.members), mb[0], mb[1], rule, k, lo0, hi0, extend=ex)
             for md, mb, ex in zip(modes, mode_box, extend)]
    return boxes, [md.mass for md in modes]


def extension(post: Posterior, modes, mode_box, lo0, hi0, names, extensions: int, max_extensions: int):
    """The box-extension rule of a last iteration: ``(extend, extended, message, truncating)``.

    When the posterior (a mode) presses against an edge of its box inside the initial prior and fewer
    than ``max_extensions`` extensions were made, ``extended`` is True (the iteration is not the last)
    and ``extend`` the pressed edges per mode (for :func:`next_boxes`); after ``max_extensions`` (also
    with ``max_extensions = 0``) ``truncating`` lists the pressed edges and the message warns that the
    box truncates the posterior."""
    extend, pressed = pressed_edges(post, modes, mode_box, lo0, hi0, names)
    if not pressed:
        return extend, False, "", []
    if extensions < max_extensions:
        return extend, True, f"; posterior presses against the box ({', '.join(pressed)}): box extended", []
    return [None] * len(modes), False, (f"; posterior presses against the box ({', '.join(pressed)}) after "
                                        f"{extensions} extension(s): the box may truncate the posterior"), pressed
