"""Background work for one session: a worker thread per lane and a dispatcher to the page.

Heavy work (a continuation, a time integration, an identification) runs in a
:class:`Worker`'s thread so that the page stays responsive.  Results go back to the
page only through a :class:`Dispatcher`: on a Panel/Bokeh server it schedules the update
on the session's document (``add_next_tick_callback``), where Bokeh models may be
changed safely, and batches bursts of updates into one; without a server (tests,
notebooks run headless) it calls the update at once under a lock.

A :class:`Worker` runs one job at a time.  Submitting a job with ``replace=True`` (the
default) cancels the running one and drops any queued ones: the latest parameter change
wins.  Every exception of a job goes to its ``on_error`` callback (shown in the page), never
up into the server.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import queue
import threading
import time
import traceback
import weakref
from typing import Callable

log = logging.getLogger(__name__)

__all__ = ["Dispatcher", "Job", "Worker", "after_updates", "current_document", "page_update", "run_after_updates"]


def current_document():
    """The Bokeh document of the current server session, or None (no server session)."""
    try:
        import panel as pn

        doc = pn.state.curdoc
    except Exception:  # pragma: no cover - Panel not importable
        return None
    if doc is None or getattr(doc, "session_context", None) is None:
        return None
    return doc


# document -> checks to run after each of its page updates (see :func:`after_updates`)
_AFTER_UPDATES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def after_updates(check: Callable[[], bool], doc=None) -> None:
    """Run ``check()`` at the end of every page update of the session's document (``doc``, default
    the current one) until it returns True.

    For what a Bokeh ``on_change`` callback would do after a change the app makes itself (a
    placeholder swapping in its figure once its source has data): page updates run inside a hold of
    the document, where Bokeh invokes no Python callbacks.  Without a server document (tests,
    notebooks) nothing is registered.
    """
    doc = doc if doc is not None else current_document()
    if doc is None:
        return
    _AFTER_UPDATES.setdefault(doc, []).append(check)


def run_after_updates(doc) -> None:
    """Run the checks registered for ``doc``; those that return True are dropped."""
    checks = _AFTER_UPDATES.get(doc) if doc is not None else None
    if checks:
        _AFTER_UPDATES[doc] = [c for c in checks if not c()]


def page_update(fn):
    """Decorator: ``fn`` (a callback of a widget or parameter change) runs as one page update.

    Panel runs the callbacks of a change made in the browser without holding the document, so
    what ``fn`` changes in Bokeh models directly would go to the browser through Bokeh's channel,
    beside Panel's (see :meth:`Dispatcher.wrap`).  Inside a served session the call is held (or
    joins the update already held) and the :func:`after_updates` checks run at its end; without a
    server session ``fn`` is simply called.
    """

    @functools.wraps(fn)
    def run(*args, **kwargs):
        doc = current_document()
        if doc is None:
            return fn(*args, **kwargs)
        with _one_update(doc):
            return fn(*args, **kwargs)

    return run


@contextlib.contextmanager
def _one_update(doc, hold: bool = True):
    """The body as one page update of ``doc``: inside a hold of the document (when ``hold``, the
    document is served and not held already), then the :func:`after_updates` checks."""
    if hold and getattr(doc, "session_context", None) is not None and doc.callbacks.hold_value is None:
        from panel.io import hold as hold_document

        with hold_document(doc):
            yield
            run_after_updates(doc)
    else:
        yield
        run_after_updates(doc)


class Dispatcher:
    """Runs callables where the page's models may be changed.

    ``call(fn)`` schedules ``fn`` on the document's event loop (or runs it directly when
    there is no server document).  ``throttled(key, fn, interval)`` coalesces calls with the
    same key: at most one pending call per key, and at most one per ``interval`` seconds;
    the pending call always runs the latest ``fn`` (so the last state is never lost).

    ``hold=False``: updates do not hold the document (their Bokeh changes take Bokeh's channel;
    see :meth:`wrap`).  The Identify pane uses it: held, drawing the TR9 arclength iterations
    made BokehJS fail while painting a legend ("Offset is outside the bounds of the DataView").
    """

    def __init__(self, doc=None, hold: bool = True):
        self.doc = doc
        self.holds_document = bool(hold)  # whether each update holds the document (see wrap)
        self._lock = threading.RLock()
        self._pending: dict[str, Callable] = {}
        self._last: dict[str, float] = {}
        self.closed = False

    # -------------------------------------------------------------- basics
    def wrap(self, fn):
        """``fn`` as a callback of the session's document: run with the document current, skipped after
        :meth:`close`, an exception logged instead of ending the session's loop."""
        doc = self.doc

        def run():
            if self.closed:
                return
            try:
                from panel.io.state import set_curdoc

                # every change of the update goes to the browser through Panel's channel, in order: a
                # Bokeh model changed directly (a figure's title, a source's data) would otherwise go out
                # through Bokeh's own channel and could overtake a message Panel had queued while the
                # socket was busy, e.g. the one that brings a new figure's renderers: the browser then
                # drops the later change ("reference pNNNN isn't known") and a diagram never appears
                # (seen on a loaded machine).  Inside a hold Bokeh runs no Python ``on_change``
                # callbacks of the changes made: the checks registered with :func:`after_updates` run
                # at the end instead.
                with set_curdoc(doc), _one_update(doc, hold=self.holds_document):
                    fn()
            except Exception:  # never let an update kill the session loop
                log.exception("flutterlab ui: page update failed")

        return run

    def call(self, fn: Callable[[], None]) -> None:
        if self.closed:
            return
        if self.doc is None:
            with self._lock:
                try:
                    fn()
                except Exception:
                    log.exception("flutterlab ui: page update failed")
            return
        try:
            self.doc.add_next_tick_callback(self.wrap(fn))
        except Exception:  # document already gone (session closed)
            self.closed = True

    def throttled(self, key: str, fn: Callable[[], None], interval: float = 0.1) -> None:
        """Coalesced ``call``: bursts of updates under one key become one per ``interval``."""
        if self.doc is None:
            self.call(fn)
            return
        with self._lock:
            pending = key in self._pending
            self._pending[key] = fn
            if pending:
                return
            wait = self._last.get(key, 0.0) + interval - time.perf_counter()

        def flush():
            with self._lock:
                f = self._pending.pop(key, None)
                self._last[key] = time.perf_counter()
            if f is not None:
                f()

        if wait <= 0:
            self.call(flush)
        else:
            try:
                self.doc.add_timeout_callback(self.wrap(flush), int(wait * 1000) + 1)
            except Exception:
                self.closed = True

    def hold(self, key: str) -> None:
        """Start a new burst under ``key``: its first throttled call waits a full interval."""
        with self._lock:
            self._last[key] = time.perf_counter()

    def flush_now(self, key: str, fn: Callable[[], None]) -> None:
        """Drop any pending throttled call under ``key`` and schedule ``fn`` at once."""
        with self._lock:
            self._pending.pop(key, None)
            self._last[key] = time.perf_counter()
        self.call(fn)

    def close(self):
        self.closed = True


class Job:
    """A unit of background work.

    ``fn(job)`` does the work; it should look at ``job.cancelled`` between steps (or set
    ``job.on_cancel`` to a callable that stops its inner loop, e.g. ``Continuation.cancel``).
    ``on_error(message)`` receives the message of any exception; ``on_done()`` runs after
    ``fn`` returns or fails.  Both are called in the worker thread: dispatch page updates.
    """

    def __init__(self, fn, name: str = "job", on_error=None, on_done=None):
        self.fn = fn
        self.name = name
        self.on_error = on_error
        self.on_done = on_done
        self.on_cancel = None
        self.cancelled = False
        self.finished = threading.Event()
        self.error: str | None = None

    def cancel(self):
        self.cancelled = True
        cb = self.on_cancel
        if cb is not None:
            try:
                cb()
            except Exception:  # pragma: no cover
                log.exception("flutterlab ui: cancel callback failed")

    def run(self):
        try:
            if not self.cancelled:
                self.fn(self)
        except Exception as exc:  # shown in the page; the server never dies
            self.error = _message(exc)
            if not isinstance(exc, ValueError):
                log.warning("flutterlab ui: job %s failed:\n%s", self.name, traceback.format_exc())
            if self.on_error is not None:
                try:
                    self.on_error(self.error)
                except Exception:  # pragma: no cover
                    log.exception("flutterlab ui: error callback failed")
        finally:
            try:
                if self.on_done is not None:
                    self.on_done()
            finally:
                self.finished.set()


def _message(exc: BaseException) -> str:
    name = type(exc).__name__
    text = str(exc) or repr(exc)
    return f"{name}: {text}"


class Worker:
    """One background thread running :class:`Job`s in order (``threaded=False``: run inline).

    Inline mode runs each job in the caller's thread at ``submit`` (used by notebooks and
    tests that want deterministic, synchronous viewers).
    """

    def __init__(self, name: str = "flutterlab-worker", threaded: bool = True):
        self.name = name
        self.threaded = threaded
        self._queue: "queue.Queue[Job | None]" = queue.Queue()
        self._thread: threading.Thread | None = None
        self._current: Job | None = None
        self._lock = threading.Lock()
        self._closed = False

    @property
    def busy(self) -> bool:
        return self._current is not None or not self._queue.empty()

    @property
    def current(self) -> Job | None:
        return self._current

    def _ensure_thread(self):
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
            self._thread.start()

    def _loop(self):
        while True:
            job = self._queue.get()
            if job is None:
                return
            with self._lock:
                self._current = job
            try:
                job.run()
            finally:
                with self._lock:
                    self._current = None

    def submit(self, job: Job, replace: bool = True) -> Job:
        if self._closed:
            job.cancelled = True
            job.finished.set()
            return job
        if replace:
            self.cancel()
        if not self.threaded:
            self._current = job
            try:
                job.run()
            finally:
                self._current = None
            return job
        self._queue.put(job)
        self._ensure_thread()
        return job

    def cancel(self):
        """Cancel the running job and drop the queued ones."""
        while True:
            try:
                j = self._queue.get_nowait()
            except queue.Empty:
                break
            if j is not None:
                j.cancelled = True
                j.finished.set()
        cur = self._current
        if cur is not None:
            cur.cancel()

    def wait(self, timeout: float = 60.0) -> bool:
        """Block until the queue is empty and no job runs (tests); True if idle in time."""
        t_end = time.perf_counter() + timeout
        while time.perf_counter() < t_end:
            if not self.busy:
                return True
            time.sleep(0.01)
        return False

    def close(self):
        """Cancel everything and end the thread (session closed)."""
        self._closed = True
        self.cancel()
        if self._thread is not None:
            self._queue.put(None)
