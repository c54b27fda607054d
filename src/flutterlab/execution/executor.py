"""Executors: run many independent high-fidelity runs, locally or on a Dask cluster.

Every executor has one method that matters, :meth:`Executor.map_runs`::

    out = executor.map_runs(fn, items, store=store, key_fn=key_of)
    out.results   # fn(item) for each item, in input order (None where it failed)
    out.made, out.reused, out.failed

* Items whose key is already in the ``store`` with status ``"ok"`` are not run
  again (thesis Algorithm 2, line 11); items with the same key in one call run once.
* The others are submitted; each result is written to the store as soon as it
  completes (``status="ok"``), each exception as ``status="failed"`` with the
  exception's text, so an interrupted batch loses nothing already finished.
* A run whose worker process died (killed, segfault, ``os._exit``) is
  resubmitted, up to ``retries`` times, before it is recorded as failed.
  Exceptions raised by ``fn`` itself are not retried (they are deterministic).
* ``progress(fraction, message)`` is called as runs finish (fraction of the runs done;
  message ``done/total``); ``cancel`` (a callable or
  a ``threading.Event``) stops submitting, cancels what has not started and
  returns what is done, with ``out.cancelled`` true.

``fn`` must be a picklable top-level function of one argument; with a store, its
result must be storable by :class:`~flutterlab.execution.store.RunStore` (a dict
of numbers, strings, lists and numpy arrays).  Results returned for new runs are
``fn``'s own objects; results reused from the store are decoded from it
(arrays come back as arrays, tuples as lists).

Executors:

:class:`SerialExecutor`
    in the calling process (debugging, tiny batches; no worker can die).
:class:`LocalExecutor`
    a :class:`concurrent.futures.ProcessPoolExecutor` of ``max_workers``
    processes (default ``os.cpu_count() - 1``, at least 1), started with
    ``forkserver`` (``spawn`` where unavailable) so that threads of the caller
    (a Dask client, a web server) are never forked.  At most ``max_workers``
    runs are in flight, so a dying worker costs at most that many retries.
:class:`DaskExecutor`
    a :class:`distributed.Client` connected to ``address`` (or given).  Dask
    itself reschedules tasks whose worker died; a task that exhausts Dask's
    allowed failures (``KilledWorker``) is resubmitted by us up to ``retries``.

:func:`get_executor` picks one: a Dask executor when ``scheduler`` is an
address (``"tcp://host:8786"``) or a ``Client``, or when the environment
variable ``FLUTTERLAB_SCHEDULER`` holds an address; ``"local"`` / ``"serial"``
name the others; default :class:`LocalExecutor`.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing
import os
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from ..errors import ParameterError
from .._cancel import is_cancelled
from .store import RunStore, run_key

__all__ = [
    "Executor",
    "SerialExecutor",
    "LocalExecutor",
    "DaskExecutor",
    "MapResult",
    "WorkerDied",
    "SchedulerError",
    "default_key",
    "get_executor",
    "SCHEDULER_ENV",
]

SCHEDULER_ENV = "FLUTTERLAB_SCHEDULER"


class SchedulerError(RuntimeError):
    """The Dask scheduler cannot be reached, was lost, or has had no worker for too long.

    Runs finished before are in the store; the message says what to do."""


class WorkerDied(RuntimeError):
    """The process running a task died before returning (internal signal).

    ``source`` names what broke (for a process pool: the pool object), so that
    late reports from an already replaced pool do not reset the new one.
    """

    def __init__(self, message="", source=None):
        super().__init__(message)
        self.source = source


@dataclass
class MapResult:
    """Outcome of :meth:`Executor.map_runs`.

    ``results[i]`` belongs to ``items[i]`` (None if it failed or was cancelled);
    ``statuses[i]`` is ``"made"``, ``"reused"``, ``"failed"`` or ``"cancelled"``;
    ``messages[i]`` holds the failure text ('' otherwise); ``keys[i]`` the store
    key (None without a store).
    """

    results: list
    statuses: list
    messages: list
    keys: list
    made: int = 0
    reused: int = 0
    failed: int = 0
    cancelled: bool = False
    elapsed: float = 0.0
    retried: int = 0
    extra: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.results)

    def __iter__(self):
        return iter(self.results)

    def __getitem__(self, i):
        return self.results[i]

    @property
    def counts(self) -> tuple[int, int, int]:
        """``(made, reused, failed)``."""
        return self.made, self.reused, self.failed


def _fn_name(fn) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', type(fn).__name__)}"


def default_key(item, fn=None) -> str:
    """Store key of an item that is itself a JSON-able description of the run.

    The key covers the item's canonical JSON and, if given, the qualified name
    of the function run on it (so two functions over the same items do not
    share results).
    """
    return run_key(_fn_name(fn) if fn is not None else "item", None, item)




def _failure_text(exc: BaseException) -> str:
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    return text or type(exc).__name__


class Executor:
    """Base class: backends provide ``_submit``, ``_wait``, ``_outcome`` and ``capacity``."""

    #: number of runs kept in flight at once (None: all)
    capacity: int | None = None

    # -- backend hooks --------------------------------------------------------
    def _submit(self, fn, item):  # pragma: no cover - abstract
        raise NotImplementedError

    def _wait(self, futures, timeout):  # -> iterable of done futures
        raise NotImplementedError  # pragma: no cover

    def _outcome(self, future):
        """Return the result; raise :class:`WorkerDied` or the task's exception."""
        raise NotImplementedError  # pragma: no cover

    def _cancel(self, futures):
        for f in futures:
            f.cancel()

    def _after_worker_death(self, sources=()):
        """Hook: repair the backend after a worker died (e.g. rebuild a broken pool)."""

    def _abandon(self):
        """Hook: runs in flight are no longer wanted (cancel, interrupt): stop them where possible."""

    def close(self):
        """Release workers / connections."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the algorithm ---------------------------------------------------------
    def map_runs(
        self,
        fn: Callable[[Any], Any],
        items: Iterable,
        store: RunStore | None = None,
        key_fn: Callable[[Any], str] | None = None,
        progress: Callable[[float, str], None] | None = None,
        cancel=None,
        retries: int = 2,
        rerun_failed: bool = True,
    ) -> MapResult:
        """Run ``fn`` over ``items``; see the module docstring.

        Parameters
        ----------
        fn : picklable callable of one argument
        items : iterable
        store : RunStore, optional
            Results are looked up and saved here.
        key_fn : callable item -> str, optional
            Store key of an item (default :func:`default_key` of the item and
            ``fn``'s qualified name); with no store it
            is still used, if given, to run duplicate items once.
        progress : callable ``(fraction, message)``, optional
        cancel : callable or Event, optional
        retries : int
            Resubmissions of a run whose worker died.
        rerun_failed : bool
            Run again items stored as ``"failed"`` (default) instead of
            reporting the stored failure.
        """
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ParameterError(f"parameter 'retries' must be a non-negative integer, got {retries!r}")
        t0 = time.perf_counter()
        items = list(items)
        n = len(items)
        if key_fn is None and store is not None:
            key_fn = lambda it: default_key(it, fn)  # noqa: E731
        keys = [key_fn(it) for it in items] if key_fn is not None else [None] * n
        out = MapResult([None] * n, [None] * n, [""] * n, list(keys) if store is not None else [None] * n)
        done = 0

        def report():
            if progress is not None:
                progress(done / max(n, 1), f"{done}/{n}")

        # Look up the store and group duplicates: one representative per key.
        todo: list[int] = []
        followers: dict[int, list[int]] = collections.defaultdict(list)
        first_of_key: dict[str, int] = {}
        for i, k in enumerate(keys):
            if k is not None and k in first_of_key:
                followers[first_of_key[k]].append(i)
                continue
            if k is not None:
                first_of_key[k] = i
            rec = store.get(k) if (store is not None and k is not None) else None
            if rec is not None and (rec.ok or not rerun_failed):
                out.results[i] = rec.result
                out.statuses[i] = "reused" if rec.ok else "failed"
                out.messages[i] = "" if rec.ok else rec.message
                if rec.ok:
                    out.reused += 1
                else:
                    out.failed += 1
                done += 1
            else:
                todo.append(i)
        # followers of already-resolved representatives
        for i0, fol in followers.items():
            if out.statuses[i0] is not None:
                for j in fol:
                    out.results[j], out.messages[j] = out.results[i0], out.messages[i0]
                    out.statuses[j] = "reused" if out.statuses[i0] in ("reused", "made") else out.statuses[i0]
                    out.reused += out.statuses[j] == "reused"
                    out.failed += out.statuses[j] == "failed"
                    done += 1
        report()

        def settle(i, status, result=None, message=""):
            nonlocal done
            out.results[i], out.statuses[i], out.messages[i] = result, status, message
            if status == "made":
                out.made += 1
            elif status == "failed":
                out.failed += 1
            done += 1
            for j in followers.get(i, ()):
                out.results[j], out.messages[j] = result, message
                out.statuses[j] = "reused" if status == "made" else status
                out.reused += status == "made"
                out.failed += status == "failed"
                done += 1
            report()

        pending = collections.deque(todo)
        attempts = collections.Counter()
        in_flight: dict[Any, int] = {}
        cap = self.capacity or max(1, len(pending))
        ended = False
        try:
            while pending or in_flight:
                if is_cancelled(cancel):
                    out.cancelled = True
                    break
                while pending and len(in_flight) < cap:
                    i = pending.popleft()
                    try:
                        fut = self._submit(fn, items[i])
                    except WorkerDied as exc:
                        self._after_worker_death({exc.source})
                        fut = self._submit(fn, items[i])
                    in_flight[fut] = i
                finished = list(self._wait(list(in_flight), 0.25))
                died = set()
                for fut in finished:
                    i = in_flight.pop(fut)
                    try:
                        res = self._outcome(fut)
                    except SchedulerError:
                        raise
                    except WorkerDied as exc:
                        died.add(exc.source)
                        attempts[i] += 1
                        if attempts[i] <= retries:
                            out.retried += 1
                            pending.appendleft(i)
                        else:
                            msg = f"worker died {attempts[i]} times running this item: {exc}"
                            if store is not None and keys[i] is not None:
                                store.put(keys[i], None, status="failed", message=msg)
                            settle(i, "failed", None, msg)
                    except Exception as exc:  # fn raised: record, do not retry
                        msg = _failure_text(exc)
                        if store is not None and keys[i] is not None:
                            store.put(keys[i], None, status="failed", message=msg)
                        settle(i, "failed", None, msg)
                    else:
                        if store is not None and keys[i] is not None:
                            store.put(keys[i], res, status="ok")
                        settle(i, "made", res)
                if died:
                    self._after_worker_death(died)
            ended = True
        finally:
            if in_flight and (out.cancelled or not ended):
                self._abandon()  # cancelled or interrupted: runs in flight really stop
            if in_flight or pending:
                self._cancel(list(in_flight))
                for i in list(in_flight.values()) + list(pending):
                    if out.statuses[i] is None:
                        out.statuses[i] = "cancelled"
                        for j in followers.get(i, ()):
                            out.statuses[j] = "cancelled"
        out.elapsed = time.perf_counter() - t0
        return out


class SerialExecutor(Executor):
    """Runs every item in the calling process, one after another."""

    capacity = 1

    class _Done:
        def __init__(self, fn, item):
            try:
                self.value, self.exc = fn(item), None
            except Exception as exc:
                self.value, self.exc = None, exc

        def cancel(self):
            return False

    def _submit(self, fn, item):
        return self._Done(fn, item)

    def _wait(self, futures, timeout):
        return futures

    def _outcome(self, future):
        if future.exc is not None:
            raise future.exc
        return future.value

    def __repr__(self):
        return "SerialExecutor()"


def _default_workers() -> int:
    return max(1, (os.cpu_count() or 2) - 1)


def _default_context() -> str:
    methods = multiprocessing.get_all_start_methods()
    return "forkserver" if "forkserver" in methods else "spawn"


def _watch_parent(parent_pid: int, ppid0: int, interval: float = 0.5):
    """End this worker as soon as the process that started the pool is gone (SIGKILL, SIGTERM)."""
    while True:
        time.sleep(interval)
        gone = os.getppid() != ppid0  # re-parented: whoever forked us (the forkserver) died
        if not gone:
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                gone = True
            except OSError:
                pass
        if not gone:  # killed but not yet reaped (a zombie still answers kill 0)
            try:
                with open(f"/proc/{parent_pid}/stat", "rb") as fh:
                    gone = fh.read().rsplit(b")", 1)[1].split()[0] in (b"Z", b"X")
            except (OSError, IndexError):
                pass
        if gone:
            os._exit(3)


def _worker_init(n_threads, parent_pid=None):
    import signal
    import threading

    try:  # Ctrl-C reaches the whole process group: the parent alone decides (and ends the workers)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError):  # pragma: no cover - not the main thread
        pass
    if parent_pid is not None:
        threading.Thread(target=_watch_parent, args=(int(parent_pid), os.getppid()), daemon=True,
                         name="flutterlab-parent-watch").start()
    if n_threads is None:
        return
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(n_threads)
    try:  # libraries already loaded in the worker
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=int(n_threads))
    except Exception:  # pragma: no cover - threadpoolctl missing
        pass


class LocalExecutor(Executor):
    """Process pool on this machine.

    Parameters
    ----------
    max_workers : int or None
        Worker processes; None -> ``os.cpu_count() - 1`` (at least 1).
    mp_context : str or None
        Start method (None -> ``"forkserver"`` where available, else ``"spawn"``).
    worker_threads : int or None
        BLAS/OpenMP threads per worker (default 1, so workers do not oversubscribe
        the cores); None leaves the libraries' defaults.
    """

    def __init__(self, max_workers: int | None = None, mp_context: str | None = None, worker_threads: int | None = 1):
        if max_workers is None:
            max_workers = _default_workers()
        if isinstance(max_workers, bool) or not isinstance(max_workers, int) or max_workers < 1:
            raise ParameterError(f"parameter 'max_workers' must be a positive integer, got {max_workers!r}")
        self.max_workers = max_workers
        self.mp_context = mp_context or _default_context()
        self.worker_threads = worker_threads
        self._pool: cf.ProcessPoolExecutor | None = None

    @property
    def capacity(self):
        return self.max_workers

    def __repr__(self):
        return f"LocalExecutor(max_workers={self.max_workers}, mp_context={self.mp_context!r})"

    def _get_pool(self):
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.max_workers,
                mp_context=multiprocessing.get_context(self.mp_context),
                initializer=_worker_init,
                initargs=(self.worker_threads, os.getpid()),
            )
        return self._pool

    def _submit(self, fn, item):
        pool = self._get_pool()
        try:
            fut = pool.submit(fn, item)
        except cf.process.BrokenProcessPool as exc:
            raise WorkerDied(str(exc), source=pool) from exc
        fut.flutterlab_pool = pool
        return fut

    def _wait(self, futures, timeout):
        done, _ = cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def _outcome(self, future):
        pool = getattr(future, "flutterlab_pool", None)
        try:
            return future.result()
        except cf.process.BrokenProcessPool as exc:
            raise WorkerDied(str(exc) or "a worker process terminated abruptly", source=pool) from exc
        except cf.CancelledError as exc:  # cancelled by a pool shutdown, not by the task
            raise WorkerDied("the run was cancelled by a pool restart", source=None) from exc

    def _after_worker_death(self, sources=()):
        # Rebuild only if the current pool is the one that broke; reports that
        # arrive late from an earlier, already replaced pool change nothing.
        if self._pool is not None and self._pool in sources:
            pool, self._pool = self._pool, None
            pool.shutdown(wait=False, cancel_futures=True)

    def close(self):
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _abandon(self):
        # a process cannot be asked to stop a run: end the workers (the pool restarts on next use)
        self.terminate()

    def terminate(self, timeout: float = 5.0):
        """Stop at once: terminate the worker processes (runs in flight are lost), then shut down."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        for p in procs:
            try:
                p.terminate()
            except Exception:  # pragma: no cover - already gone
                pass
        t_end = time.perf_counter() + timeout
        for p in procs:
            try:
                p.join(max(0.0, t_end - time.perf_counter()))
                if p.is_alive():
                    p.kill()
            except Exception:  # pragma: no cover
                pass
        try:
            pool.shutdown(wait=True, cancel_futures=True)
        except Exception:  # pragma: no cover - a broken pool
            pass


class DaskExecutor(Executor):
    """Runs on a Dask ``distributed`` cluster.

    Parameters
    ----------
    address : str or None
        Scheduler address (``"tcp://host:8786"``); ignored if ``client`` is given.
        None with no client starts nothing and connects to
        ``FLUTTERLAB_SCHEDULER``.
    client : distributed.Client, optional
        An existing client (not closed by :meth:`close`).
    connect_timeout : float
        Seconds to wait for the scheduler to answer (then :class:`SchedulerError`).
    worker_timeout : float or None
        Seconds the scheduler may have no worker while runs wait (then :class:`SchedulerError`;
        default 180; None waits for ever).
    """

    capacity = None

    def __init__(self, address: str | None = None, client=None, connect_timeout: float = 10.0,
                 worker_timeout: float | None = 180.0, **client_kwargs):
        try:
            import distributed  # noqa: F401
        except ImportError as exc:  # pragma: no cover
            raise ParameterError("DaskExecutor needs the 'distributed' package (pip install flutterlab[dask])") from exc
        if client is None and address is None:
            address = os.environ.get(SCHEDULER_ENV) or None
            if address is None:
                raise ParameterError(f"DaskExecutor needs a scheduler address or a client (or ${SCHEDULER_ENV})")
        if isinstance(address, str) and "://" not in address and ":" not in address:
            raise ParameterError(f"scheduler {address!r}: not 'local', 'serial' nor a Dask address "
                                 "(tcp://host:port)")
        for name, v in (("connect_timeout", connect_timeout), ("worker_timeout", worker_timeout)):
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
                raise ParameterError(f"parameter {name!r} must be a positive number of seconds, got {v!r}")
        self.address = address
        self._client = client
        self._own = client is None
        self.connect_timeout = float(connect_timeout)
        self.worker_timeout = None if worker_timeout is None else float(worker_timeout)
        self._client_kwargs = client_kwargs
        self._no_worker_since = None
        self._checked = 0.0

    @property
    def client(self):
        if self._client is None:
            from distributed import Client

            try:
                self._client = Client(self.address, timeout=self.connect_timeout, **self._client_kwargs)
            except Exception as exc:  # OSError, TimeoutError, CommClosedError, ValueError of a bad address
                raise SchedulerError(f"cannot reach the Dask scheduler {self.address}: {_short(exc)} "
                                     f"(waited {self.connect_timeout:g} s; --connect-timeout sets it)") from None
        return self._client

    def _lost(self, exc):
        return SchedulerError(f"lost the Dask scheduler {self.address or ''}: {_short(exc)}; the runs finished "
                              "before are in the store (rerun with the same --store to resume)")

    def _check_workers(self):
        """Raise :class:`SchedulerError` if the scheduler has had no worker for ``worker_timeout`` s."""
        if self.worker_timeout is None:
            return
        now = time.perf_counter()
        if now - self._checked < 1.0:
            return
        self._checked = now
        try:
            n = len(self.client.scheduler_info().get("workers", {}))
        except SchedulerError:
            raise
        except Exception as exc:
            raise self._lost(exc) from None
        if n:
            self._no_worker_since = None
        elif self._no_worker_since is None:
            self._no_worker_since = now
        elif now - self._no_worker_since > self.worker_timeout:
            raise SchedulerError(f"the Dask scheduler {self.address or ''} has had no worker for "
                                 f"{self.worker_timeout:g} s; start workers (dask worker {self.address or 'ADDRESS'})"
                                 " or use --scheduler local (--worker-timeout sets the wait)")

    def __repr__(self):
        return f"DaskExecutor(address={self.address!r})" if self.address else f"DaskExecutor(client={self._client!r})"

    def _submit(self, fn, item):
        client = self.client
        try:
            return client.submit(fn, item, pure=False)
        except Exception as exc:
            raise self._lost(exc) from None

    def _wait(self, futures, timeout):
        from distributed import wait

        try:
            done = wait(futures, timeout=timeout, return_when="FIRST_COMPLETED").done
        except TimeoutError:
            done = [f for f in futures if f.done()]
        except Exception as exc:  # distributed's own TimeoutError on older versions; a closed comm
            if "Timeout" not in type(exc).__name__:
                raise self._lost(exc) from None
            done = [f for f in futures if f.done()]
        if not done and futures:
            self._check_workers()
        return done

    def _outcome(self, future):
        from distributed import KilledWorker

        try:
            if future.status == "cancelled" or (self._client is not None and self._client.status != "running"):
                raise self._lost(RuntimeError(f"client {self._client.status if self._client else 'closed'}, "
                                              f"future {future.status}"))
            return future.result()
        except KilledWorker as exc:
            raise WorkerDied(str(exc), source="dask") from exc
        except (OSError, cf.CancelledError) as exc:  # CommClosedError, FuturesCancelledError
            raise self._lost(exc) from None
        finally:
            try:
                future.release()
            except Exception:  # pragma: no cover - client gone
                pass

    def _cancel(self, futures):
        if futures:
            try:
                self.client.cancel(futures)
            except Exception:  # pragma: no cover - client already gone
                pass

    def close(self):
        if self._own and self._client is not None:
            self._client.close()
        self._client = None


def _short(exc) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def get_executor(scheduler=None, max_workers: int | None = None, **dask_options) -> Executor:
    """Choose an executor.

    ``scheduler``: an :class:`Executor` (returned as is), a ``distributed.Client``,
    a scheduler address, ``"local"`` or ``"serial"``; None -> the environment
    variable ``FLUTTERLAB_SCHEDULER`` if set, else a :class:`LocalExecutor`.
    ``dask_options`` (``connect_timeout``, ``worker_timeout``) go to a :class:`DaskExecutor`.
    """
    if isinstance(scheduler, Executor):
        return scheduler
    if scheduler is None:
        scheduler = os.environ.get(SCHEDULER_ENV) or None
    if scheduler is None:
        return LocalExecutor(max_workers=max_workers)
    if isinstance(scheduler, str):
        name = scheduler.strip()
        if name.lower() in ("local", "processes", ""):
            return LocalExecutor(max_workers=max_workers)
        if name.lower() in ("serial", "sync", "synchronous"):
            return SerialExecutor()
        return DaskExecutor(address=name, **dask_options)
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover
        Client = ()
    if Client and isinstance(scheduler, Client):
        return DaskExecutor(client=scheduler, **dask_options)
    raise ParameterError(f"parameter 'scheduler' must be an address, 'local', 'serial', a Client or an Executor, got {scheduler!r}")
