"""Embedded run store: one SQLite row per high-fidelity run.

A run is identified by :func:`run_key`, the SHA-256 of the canonical JSON of
``{"model": name, "fingerprint": ..., "params": ..., "settings": ..., "engine": version}`` where
floats are rounded to 12 significant digits (so ``0.1 + 0.2`` and ``0.3`` give
one key), dict keys are sorted, tuples become lists and numpy values become
plain Python values.

:class:`RunStore` keeps ``(key, status, message, result JSON, created,
updated)`` in a table ``runs`` of an SQLite file in WAL mode, commits after
every :meth:`~RunStore.put`, and opens one connection per process and thread
(the store object itself is picklable: a worker process reopens the file).
Results are dicts whose values may hold numpy arrays (real or complex, any
shape), numpy scalars, nested lists/dicts, NaN and inf; arrays come back from
:meth:`~RunStore.get` as numpy arrays of the same dtype and shape.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError

__all__ = ["RunRecord", "RunStore", "canonical_json", "run_key", "encode_result", "decode_result", "engine_version",
           "RESULTS_REVISION", "default_store_path"]

_STATUSES = ("ok", "failed")
_SIG_DIGITS = 12


# --------------------------------------------------------------------------- keys
def _canon(obj, digits):
    if isinstance(obj, dict):
        return {str(k): _canon(v, digits) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [_canon(v, digits) for v in obj]
    if isinstance(obj, np.ndarray):
        return _canon(obj.tolist(), digits)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            return repr(x)  # "nan", "inf", "-inf"
        if x == 0.0:
            return 0.0
        x = float(f"{x:.{digits}g}")
        return int(x) if x.is_integer() and abs(x) < 2**53 else x
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": _canon(obj.real, digits), "im": _canon(obj.imag, digits)}
    if obj is None or isinstance(obj, str):
        return obj
    raise ParameterError(f"cannot build a run key from a value of type {type(obj).__name__}: {obj!r}")


def canonical_json(obj, digits: int = _SIG_DIGITS) -> str:
    """Canonical JSON text of ``obj`` (sorted keys, rounded floats, no spaces)."""
    return json.dumps(_canon(obj, digits), sort_keys=True, separators=(",", ":"), allow_nan=False)


#: Revision of the numerical results of the engine: bump it with any change that alters what a
#: stored run holds (HBM residual, continuation, stability, branch features), so that a store
#: never serves runs computed by older code.  Part of every run key with the package version.
RESULTS_REVISION = 4  # 2: issue #13 (2026-12-25): Hessenberg condensation, LAPACK kernels, Hill predictor and selection;
#: 3: issue #13 (2026-12-25): Liouville's allowance at the strip's edge, the dense selection's third candidate, the split
#: p'/p kernel, TR9's Q(V) in C (multipliers at the strip's edge move by up to 2e-3, everything else by rounding);
#: 4: issue #13 (2026-12-25): secant refinement of special points (refined speeds move by up to 5e-9 relative, closer
#: to the root)


def engine_version() -> str:
    """``"<flutterlab version>+r<RESULTS_REVISION>"``: the engine version that affects results."""
    from .. import __version__

    return f"{__version__}+r{RESULTS_REVISION}"


def run_key(model: str, fingerprint, params, settings=None, digits: int = _SIG_DIGITS, engine: str | None = None) -> str:
    """SHA-256 hex key of a run: model name + fingerprint, parameters, solver settings, engine version.

    ``engine`` defaults to :func:`engine_version`, so runs of another engine version get other keys.
    """
    doc = {"model": str(model), "fingerprint": fingerprint, "params": params, "settings": settings or {},
           "engine": engine_version() if engine is None else str(engine)}
    return hashlib.sha256(canonical_json(doc, digits).encode("utf-8")).hexdigest()


# ---------------------------------------------------------------------- encoding
def _enc(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "c":
            return {"__ndarray__": "complex", "dtype": obj.dtype.str, "shape": list(obj.shape),
                    "re": _enc_list(obj.real), "im": _enc_list(obj.imag)}
        if obj.dtype.kind in "fiub":
            return {"__ndarray__": "real", "dtype": obj.dtype.str, "shape": list(obj.shape), "data": _enc_list(obj)}
        if obj.dtype.kind in "US":
            return {"__ndarray__": "str", "dtype": obj.dtype.str, "shape": list(obj.shape), "data": obj.tolist()}
        raise ParameterError(f"cannot store a numpy array of dtype {obj.dtype}")
    if isinstance(obj, dict):
        return {str(k): _enc(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_enc(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _enc_float(float(obj))
    if isinstance(obj, (complex, np.complexfloating)):
        return {"__complex__": [_enc_float(float(obj.real)), _enc_float(float(obj.imag))]}
    if obj is None or isinstance(obj, str):
        return obj
    raise ParameterError(f"cannot store a value of type {type(obj).__name__} in a run result")


def _enc_float(x):
    if math.isfinite(x):
        return x
    return {"__float__": repr(x)}


def _enc_list(a):
    flat = np.asarray(a).ravel()
    if flat.dtype.kind == "f" and not np.all(np.isfinite(flat)):
        return [v if math.isfinite(v) else repr(v) for v in flat.tolist()]
    return flat.tolist()


def _dec(obj):
    if isinstance(obj, dict):
        kind = obj.get("__ndarray__")
        if kind is not None:
            dt = np.dtype(obj["dtype"])
            shape = tuple(obj["shape"])
            if kind == "complex":
                re = np.array([float(v) for v in obj["re"]], dtype=float)
                im = np.array([float(v) for v in obj["im"]], dtype=float)
                return (re + 1j * im).astype(dt).reshape(shape)
            data = obj["data"]
            if kind == "real" and dt.kind == "f":
                return np.array([float(v) for v in data], dtype=dt).reshape(shape)
            return np.array(data, dtype=dt).reshape(shape)
        if "__complex__" in obj and len(obj) == 1:
            re, im = obj["__complex__"]
            return complex(_dec(re), _dec(im))
        if "__float__" in obj and len(obj) == 1:
            return float(obj["__float__"])
        return {k: _dec(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_dec(v) for v in obj]
    return obj


def encode_result(result) -> str:
    """JSON text of a result (numpy arrays tagged with dtype and shape)."""
    return json.dumps(_enc(result), separators=(",", ":"), allow_nan=False)


def decode_result(text: str):
    """Inverse of :func:`encode_result`."""
    return _dec(json.loads(text))


# ------------------------------------------------------------------------- store
@dataclass(frozen=True)
class RunRecord:
    """One stored run."""

    key: str
    status: str  # "ok" or "failed"
    message: str
    result: object  # decoded result (dict) or None
    created: float
    updated: float

    @property
    def ok(self) -> bool:
        return self.status == "ok"


_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    message TEXT NOT NULL DEFAULT '',
    result TEXT,
    created REAL NOT NULL,
    updated REAL NOT NULL
)
"""


class RunStore:
    """SQLite-backed store of run results, safe across threads and processes.

    Parameters
    ----------
    path : str or Path
        Database file (created with its parent directory if missing).
    timeout : float
        Seconds to wait for a lock held by another writer.
    """

    def __init__(self, path, timeout: float = 60.0):
        self.path = Path(path)
        self.timeout = float(timeout)
        if self.path.is_dir():
            raise ParameterError(f"run store {self.path}: is a folder, expected an SQLite file")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._conn()  # create the schema now, so errors surface here

    # pickling: only the path travels; each process opens its own connection
    def __getstate__(self):
        return {"path": str(self.path), "timeout": self.timeout}

    def __setstate__(self, state):
        self.path = Path(state["path"])
        self.timeout = state["timeout"]
        self._local = threading.local()

    def __repr__(self):
        return f"RunStore({str(self.path)!r})"

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        pid = getattr(self._local, "pid", None)
        if conn is None or pid != os.getpid():
            conn = sqlite3.connect(str(self.path), timeout=self.timeout, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute(f"PRAGMA busy_timeout={int(self.timeout * 1000)}")
            conn.execute(_SCHEMA)
            self._local.conn = conn
            self._local.pid = os.getpid()
        return conn

    def close(self) -> None:
        """Close this thread's connection (it reopens on next use)."""
        conn = getattr(self._local, "conn", None)
        if conn is not None and getattr(self._local, "pid", None) == os.getpid():
            conn.close()
        self._local.conn = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def put(self, key: str, result=None, status: str = "ok", message: str = "") -> None:
        """Insert or replace the run ``key``; committed before returning."""
        if status not in _STATUSES:
            raise ParameterError(f"parameter 'status' must be one of {_STATUSES}, got {status!r}")
        text = None if result is None else encode_result(result)
        now = time.time()
        conn = self._conn()
        for attempt in range(5):
            try:
                conn.execute(
                    "INSERT INTO runs (key, status, message, result, created, updated) VALUES (?, ?, ?, ?, ?, ?) "
                    "ON CONFLICT(key) DO UPDATE SET status=excluded.status, message=excluded.message, "
                    "result=excluded.result, updated=excluded.updated",
                    (str(key), status, str(message or ""), text, now, now),
                )
                return
            except sqlite3.OperationalError as exc:  # "database is locked" beyond busy_timeout
                if "locked" not in str(exc) or attempt == 4:
                    raise
                time.sleep(0.1 * (attempt + 1))

    def get(self, key: str) -> RunRecord | None:
        """The stored run ``key``, or None."""
        row = self._conn().execute(
            "SELECT key, status, message, result, created, updated FROM runs WHERE key = ?", (str(key),)
        ).fetchone()
        if row is None:
            return None
        k, status, message, text, created, updated = row
        return RunRecord(k, status, message, None if text is None else decode_result(text), created, updated)

    def get_result(self, key: str, default=None):
        """The result of a successful run ``key``, else ``default``."""
        rec = self.get(key)
        return rec.result if rec is not None and rec.ok else default

    def __contains__(self, key) -> bool:
        return self._conn().execute("SELECT 1 FROM runs WHERE key = ?", (str(key),)).fetchone() is not None

    def __len__(self) -> int:
        return self.count()

    def keys(self, status: str | None = None) -> list[str]:
        """All keys (optionally of one status), in insertion order."""
        if status is None:
            rows = self._conn().execute("SELECT key FROM runs ORDER BY rowid").fetchall()
        else:
            rows = self._conn().execute("SELECT key FROM runs WHERE status = ? ORDER BY rowid", (status,)).fetchall()
        return [r[0] for r in rows]

    def count(self, status: str | None = None) -> int:
        """Number of stored runs (optionally of one status)."""
        if status is None:
            return int(self._conn().execute("SELECT COUNT(*) FROM runs").fetchone()[0])
        return int(self._conn().execute("SELECT COUNT(*) FROM runs WHERE status = ?", (status,)).fetchone()[0])

    def delete(self, key: str) -> bool:
        """Remove run ``key``; True if it existed."""
        cur = self._conn().execute("DELETE FROM runs WHERE key = ?", (str(key),))
        return cur.rowcount > 0


def default_store_path(name: str = "app-runs.sqlite") -> Path:
    """A run store in the user's cache folder (``platformdirs.user_cache_dir("flutterlab")``).

    The folder is created owner-only (0700) and an existing store file is made owner-only (0600),
    so that other users of the machine can neither read the runs nor plant results in them (a
    predictable path in the shared temporary folder allowed both).  Without ``platformdirs``,
    ``~/.cache/flutterlab``.
    """
    try:
        from platformdirs import user_cache_dir

        base = Path(user_cache_dir("flutterlab", appauthor=False))
    except ImportError:  # pragma: no cover
        base = Path.home() / ".cache" / "flutterlab"
    base.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        os.chmod(base, 0o700)
    except OSError:  # pragma: no cover - not ours
        pass
    path = base / name
    if not path.exists():
        fd = os.open(path, os.O_CREAT | os.O_WRONLY, 0o600)
        os.close(fd)
    for p in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
        try:
            if p.exists():
                os.chmod(p, 0o600)
        except OSError:  # pragma: no cover
            pass
    return path
