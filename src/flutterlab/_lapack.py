"""LAPACK for the compiled kernels, without importing ``scipy.linalg`` (issue #13).

The compiled kernels (:mod:`flutterlab.hbm._corrector`, :mod:`flutterlab.stability._hill_track`) factorise small dense
matrices with their own loops.  From a few tens of rows on, LAPACK's blocked, vectorised ``zgetrf``/``zgetri`` and
``dgetrf``/``dgetrs`` (the OpenBLAS that scipy ships) cost less: measured under callgrind, a 27-row complex inverse's
diagonal blocks 215 000 instructions against 363 000 for the loops, a 53-row real solve 231 000 against 682 000.

Cython's ``cimport scipy.linalg.cython_lapack`` would import ``scipy.linalg`` with the kernels (0.35 s here: more than
the whole `flutterlab continue` start-up target), so the function pointers are read from the C-API capsules of the
``cython_lapack`` extension, loaded on its own (about 50 ms, once per process) and only when a model is large enough for
them to pay (:func:`pointers`).  Any failure (no scipy, another layout of its files) leaves the loops in place.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.machinery
import importlib.util
import os
import sys

__all__ = ["pointers"]

#: the LAPACK routines the kernels take (dgeev: the linear analysis' scan of large models, flutterlab._scan.eigvals)
NAMES = ("zgetrf", "zgetri", "dgetrf", "dgetrs", "dgeev")

_cache: dict | None = None
_failed = False


def _capsule_pointer(capsule) -> int:
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype = ctypes.c_char_p
    get_name.argtypes = [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype = ctypes.c_void_p
    get_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    return int(get_pointer(capsule, get_name(capsule)) or 0)


def _load_module():
    name = "scipy.linalg.cython_lapack"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec("scipy")  # the top-level package only (scipy/__init__: a few ms)
    if spec is None or spec.origin is None:
        return None
    files = glob.glob(os.path.join(os.path.dirname(spec.origin), "linalg", "cython_lapack*.so")) + \
        glob.glob(os.path.join(os.path.dirname(spec.origin), "linalg", "cython_lapack*.pyd"))
    if not files:
        return None
    loader = importlib.machinery.ExtensionFileLoader(name, files[0])
    mspec = importlib.util.spec_from_file_location(name, files[0], loader=loader)
    mod = importlib.util.module_from_spec(mspec)
    loader.exec_module(mod)
    return mod


def pointers() -> dict | None:
    """The addresses of :data:`NAMES` (a dict of ints), or None when they cannot be had (the kernels then keep their
    own loops).  Cached; the environment variable ``FLUTTERLAB_NO_LAPACK=1`` turns it off (for comparisons)."""
    global _cache, _failed
    if _cache is not None or _failed:
        return _cache
    if os.environ.get("FLUTTERLAB_NO_LAPACK", "") in ("1", "true", "yes"):
        _failed = True
        return None
    try:
        mod = _load_module()
        capi = getattr(mod, "__pyx_capi__", None) if mod is not None else None
        out = {k: _capsule_pointer(capi[k]) for k in NAMES} if capi is not None else None
        if out is None or not all(out.values()):
            raise LookupError("cython_lapack without the routines")
    except Exception:  # noqa: BLE001 - any failure keeps the kernels' own loops (same results to rounding)
        _failed = True
        return None
    _cache = out
    return out
