"""The TR9 pseudo observations of the app, generated once per (dataset, seed) and shared by the sessions."""

from __future__ import annotations

import copy
import threading

__all__ = ["tr9_observations", "tr9_cached"]

# (dataset, seed) -> Observations fields.  Pure values (the same call gives the same data), so the
# server's sessions share them; a per-key lock makes a second request wait for the first one's result.
_PSEUDO_CACHE: dict = {}
_PSEUDO_LOCKS: dict = {}
_PSEUDO_GUARD = threading.Lock()


def tr9_observations(dataset: int, seed: int):
    """The TR9 pseudo observations of thesis §6.5 (dataset 1: beta_1C, 2: tip deflection) for ``seed``.

    :func:`flutterlab.identify.pseudo.tr9_pseudo_data` (``dataset, rng=seed``; a continuation at H = 12,
    tens of seconds) the first time, kept for the process afterwards.  Returns a new
    :class:`~flutterlab.identify.Observations` on every call."""
    from ...identify import Observations

    key = (int(dataset), int(seed))
    with _PSEUDO_GUARD:
        fields = _PSEUDO_CACHE.get(key)
        lock = _PSEUDO_LOCKS.setdefault(key, threading.Lock())
    if fields is None:
        with lock:
            fields = _PSEUDO_CACHE.get(key)
            if fields is None:
                from ...identify.pseudo import tr9_pseudo_data

                pd = tr9_pseudo_data(key[0], rng=key[1])
                fields = pd.observation_fields()
                with _PSEUDO_GUARD:
                    _PSEUDO_CACHE[key] = fields
    return Observations(**copy.deepcopy(fields))


def tr9_cached(dataset: int, seed: int) -> bool:
    """Whether the pseudo data of ``(dataset, seed)`` are ready (no wait)."""
    with _PSEUDO_GUARD:
        return (int(dataset), int(seed)) in _PSEUDO_CACHE
