"""Named plug-ins: the one registry behind samplers, stability methods and surrogates.

A :class:`Registry` maps a name to an object, in registration order; a name is stored and looked
up the same way (stripped and in lower case; exactly as given with ``fold_case=False``: the
stability methods, whose names the continuation also compares as given), and registering a taken name needs
``replace=True``.  Each plug-in family adds its own check of what may be
registered and its own resolution of instances and classes (``flutterlab.inference.registry``,
``flutterlab.stability.methods``, ``flutterlab.surrogate.registry``).
"""

from __future__ import annotations

from typing import Callable

from .errors import ParameterError

__all__ = ["Registry"]


class Registry:
    """Name -> object, for the plug-ins of one ``kind`` ("sampler", "stability method", "surrogate");
    ``option`` is how a caller names the choice in messages (e.g. "parameter 'sampler'")."""

    def __init__(self, kind: str, option: str, load: Callable[[], None] | None = None, fold_case: bool = True):
        self.kind, self.option, self.fold_case = kind, option, fold_case
        self._items: dict = {}
        self._load = load  # registers the built-ins on first use (lazy imports)

    def key(self, name: str) -> str:
        """The stored form of ``name``."""
        return name.strip().lower() if self.fold_case else name

    def copy(self) -> "Registry":
        """A registry with the same entries (and the same pending built-ins)."""
        new = Registry(self.kind, self.option, self._load, self.fold_case)
        new._items = dict(self._items)
        return new

    def _builtins(self):
        if self._load is not None:
            load, self._load = self._load, None
            load()

    def add(self, name: str, obj, replace: bool = False):
        """Register ``obj`` under ``name``; returns ``obj``."""
        if not isinstance(name, str) or not name.strip():
            raise ParameterError(f"a {self.kind} name must be a non-empty string, got {name!r}")
        self._builtins()
        key = self.key(name)
        if key in self._items and not replace:
            raise ParameterError(f"a {self.kind} named {key!r} is already registered (pass replace=True)")
        self._items[key] = obj
        return obj

    def get(self, name: str, alternative: str):
        """The object registered as ``name``; ``alternative`` names what else the caller accepts."""
        self._builtins()
        key = self.key(name)
        if key not in self._items:
            raise ParameterError(f"{self.option} must be one of {', '.join(self._items)} or {alternative}, "
                                 f"got {name[:40]!r}")
        return self._items[key]

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        self._builtins()
        return tuple(self._items)
