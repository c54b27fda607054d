"""The cancel convention of long work: ``None``, a ``threading.Event``-like object, or a callable."""


def is_cancelled(cancel) -> bool:
    """True when ``cancel`` (None, an object with ``is_set()``, or a callable) asks to stop."""
    if cancel is None:
        return False
    if hasattr(cancel, "is_set"):
        return bool(cancel.is_set())
    return bool(cancel())
