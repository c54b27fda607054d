"""HBM runs shipped with the package, for identifications whose budget is too large to compute live.

The app's default TR9 identification (dataset 1 of thesis §6.5: PIDB on ``Kb2, Kb3`` from the second
flutter onset, ``flutterlab.ui.identify.ARCLENGTH_BUDGETS["default"]``) needs about 330 HBM runs at
H = 8, about 8 minutes on two idle cores.  Those runs were computed once (``bench/make_shipped_runs.py``)
and are shipped here as the records of a run store: run key (:func:`flutterlab.execution.run_key`,
which includes :func:`~flutterlab.execution.engine_version`), status, message and the stored result
text, unchanged.  :func:`seed_store` copies them into a writable :class:`~flutterlab.execution.RunStore`
(the shipped file is only read), so the executor finds them under exactly the keys it computes and
reuses them instead of running them again; any run the file does not hold is computed as usual.

The file records the engine version that computed the runs.  Runs of another engine version are
never served: :func:`seed_store` then copies nothing (and :func:`shipped_runs_info` says why), so a
changed engine recomputes rather than reuse stale results.
"""

from __future__ import annotations

import gzip
import json
import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path

from ..errors import FlutterlabError

__all__ = ["SHIPPED_RUNS_FILE", "ShippedRunsInfo", "shipped_runs_info", "seed_store", "export_runs"]

#: the shipped records (gzip-compressed JSON; see :func:`export_runs` for the format)
SHIPPED_RUNS_FILE = Path(__file__).with_name("data") / "shipped_runs.json.gz"
_FORMAT = "flutterlab-shipped-runs"
_FORMAT_VERSION = 1
_LOCK = threading.Lock()
_CACHE: dict = {}


@dataclass(frozen=True)
class ShippedRunsInfo:
    """What a shipped-runs file holds: ``n_runs`` records computed by engine ``engine``; ``usable``
    when that is this engine's version; ``description`` says which identification they belong to."""

    path: str
    n_runs: int
    engine: str
    usable: bool
    description: str


def _load(path: Path) -> dict:
    path = Path(path)
    with _LOCK:
        stamp = path.stat().st_mtime_ns if path.exists() else None
        hit = _CACHE.get(str(path))
        if hit is not None and hit[0] == stamp:
            return hit[1]
        if stamp is None:
            raise FlutterlabError(f"shipped runs: {path} does not exist")
        try:
            with gzip.open(path, "rt", encoding="utf-8") as f:
                doc = json.load(f)
        except (OSError, ValueError) as exc:
            raise FlutterlabError(f"shipped runs: {path} is not a gzip-compressed JSON file: {exc}") from None
        if not isinstance(doc, dict) or doc.get("format") != _FORMAT or not isinstance(doc.get("runs"), list):
            raise FlutterlabError(f"shipped runs: {path} is not a {_FORMAT} file")
        for r in doc["runs"]:
            if not (isinstance(r, dict) and isinstance(r.get("key"), str) and isinstance(r.get("status"), str)
                    and (r.get("result") is None or isinstance(r.get("result"), str))):
                raise FlutterlabError(f"shipped runs: {path} holds a malformed record")
        _CACHE[str(path)] = (stamp, doc)
        return doc


def shipped_runs_info(path=SHIPPED_RUNS_FILE) -> ShippedRunsInfo:
    """Summary of the shipped runs at ``path`` (default: the package's file)."""
    from ..execution import engine_version

    doc = _load(path)
    eng = str(doc.get("engine", ""))
    return ShippedRunsInfo(str(path), len(doc["runs"]), eng, eng == engine_version(), str(doc.get("description", "")))


def seed_store(store, path=SHIPPED_RUNS_FILE) -> int:
    """Copy the shipped runs at ``path`` into ``store`` (a RunStore or the path of one), keeping the
    runs the store already has; return how many were added (0 when the file's engine version is not
    this engine's: stale runs are never served).  The shipped file is only read."""
    from ..execution import RunStore, engine_version

    doc = _load(path)
    if str(doc.get("engine", "")) != engine_version():
        return 0
    own = not isinstance(store, RunStore)
    st = RunStore(store) if own else store
    try:
        have = set(st.keys())
        added = 0
        for r in doc["runs"]:
            if r["key"] in have:
                continue
            _put_text(st, r)
            added += 1
        return added
    finally:
        if own:
            st.close()


def _put_text(store, rec: dict) -> None:
    """Insert a record with its stored result text as it is (no decode / encode round trip)."""
    import time

    now = time.time()
    conn = store._conn()
    for attempt in range(50):
        try:
            with conn:
                conn.execute("INSERT OR IGNORE INTO runs (key, status, message, result, created, updated) "
                             "VALUES (?, ?, ?, ?, ?, ?)",
                             (rec["key"], rec["status"], str(rec.get("message") or ""), rec.get("result"), now, now))
            return
        except sqlite3.OperationalError as exc:  # database is locked: another session writes
            if "locked" not in str(exc) or attempt == 49:
                raise
            time.sleep(0.1)


def export_runs(store, out, keys=None, description: str = "") -> int:
    """Write the runs of ``store`` (all, or ``keys``) to ``out`` as a shipped-runs file:
    gzip-compressed JSON ``{"format", "format_version", "engine", "description", "runs": [{"key",
    "status", "message", "result"}]}`` with ``result`` the store's own text.  Returns the count."""
    from ..execution import RunStore, engine_version

    own = not isinstance(store, RunStore)
    st = RunStore(store) if own else store
    try:
        conn = st._conn()
        rows = conn.execute("SELECT key, status, message, result FROM runs ORDER BY key").fetchall()
    finally:
        if own:
            st.close()
    want = None if keys is None else set(keys)
    runs = [{"key": k, "status": s, "message": m, "result": r} for k, s, m, r in rows if want is None or k in want]
    doc = {"format": _FORMAT, "format_version": _FORMAT_VERSION, "engine": engine_version(),
           "description": description, "runs": runs}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(out, "wt", encoding="utf-8", compresslevel=9) as f:
        json.dump(doc, f, separators=(",", ":"))
    return len(runs)
