"""Output folders and files of the commands: checked before any work, written atomically, kept on a signal.

* :func:`check_out_dir`: ``--out DIR`` must be creatable, writable and not a file, and a folder that a result
  replaces must be empty or a flutterlab result (before any computation);
* :func:`save_atomic`: results are written into a fresh folder beside ``DIR`` and moved into place only
  when complete, so an interrupted run never leaves a half-written folder, and a cancelled run never
  replaces a completed result (it goes to ``DIR.cancelled``);
* :class:`stop_on_signals`: SIGTERM is handled like Ctrl-C (a :class:`Terminate`, a ``KeyboardInterrupt``),
  so a command can stop cleanly and keep what it finished.

Used by ``continue``, ``simulate``, ``identify`` and ``select``; imports nothing but the standard library
(``continue`` stays free of the identification engine).
"""

from __future__ import annotations

from .errors import ParameterError

__all__ = ["UNFINISHED", "RESULT_MARKERS", "RESULT_FILES", "check_out_dir", "replaceable", "save_atomic", "stop_on_signals",
           "Terminate"]


#: files that mark a folder as a flutterlab result, which a new result may replace (see :func:`replaceable`)
RESULT_MARKERS = ("summary.json", "ranking.json")

#: the names flutterlab results write.  When a result replaces an earlier one, every other entry of the old folder
#: (a user's notes, an onset result or a run store kept inside it, a hidden file) is carried over into the new one:
#: only flutterlab's own files are replaced (see :func:`save_atomic`)
RESULT_FILES = frozenset({
    "summary.json", "branch.csv", "branch.npz", "posterior.csv", "posterior.nc", "iterations.csv", "bands.csv",
    "observations.csv", "records.json", "ranking.json", "ranking.csv", "curve.csv", "curve.npz", "convergence.csv",
    "rootlocus.csv", "onset.csv", "draws.csv", "figure.png", "figure.html"})


def _visible(d) -> list:
    """The entries of folder ``d`` that are not hidden (``.DS_Store``, ``.gitkeep`` and the like do not count)."""
    return [f for f in d.iterdir() if not f.name.startswith(".")]


def replaceable(d) -> bool:
    """Whether a result may be written to the folder ``d``: it does not exist, holds nothing but hidden files, or is a
    flutterlab result (it holds one of :data:`RESULT_MARKERS`).  A folder of other files is refused: a result never
    deletes them (and in a result folder, the entries that are not flutterlab's own are carried over)."""
    from pathlib import Path

    d = Path(d)
    if not d.exists():
        return True
    if not d.is_dir():
        return False
    try:
        entries = _visible(d)
    except OSError:
        return False
    return not entries or any((d / m).is_file() for m in RESULT_MARKERS)


def _finished(d) -> bool:
    """Whether ``d`` holds a finished result that a cancelled or failed run must not replace: anything but nothing and
    an unfinished flutterlab result (``summary.json`` with a status of :data:`UNFINISHED`)."""
    import json
    from pathlib import Path

    d = Path(d)
    if not d.exists():
        return False
    try:
        if not _visible(d):
            return False
        status = json.loads((d / "summary.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return True  # ranking.json alone, a flutter or convergence result, or anything unreadable: keep it
    return status not in UNFINISHED


def check_out_dir(out, replaces: bool = True):
    """``--out DIR``: creatable, writable and not a file; checked before any computation.

    ``replaces``: the result replaces the folder whole (``continue``, ``identify``, ``select``), so an existing
    folder must be empty or a flutterlab result (:func:`replaceable`); a folder with other files is refused
    instead of deleted.  Returns the path.  Raises :class:`~flutterlab.errors.ParameterError` naming the problem.
    """
    import os
    import tempfile
    from pathlib import Path

    if not str(out).strip():
        raise ParameterError("--out: empty folder name")
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise ParameterError(f"--out {d}: is a file, expected a folder")
    if replaces and d.exists():
        here = Path.cwd().resolve()
        if d.resolve() == here or d.resolve() in here.parents:
            raise ParameterError(f"--out {d}: is the current folder or holds it; a result replaces its folder whole, "
                                 f"so give a new folder name")
        if not replaceable(d):
            names = sorted(f.name for f in _visible(d))
            shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
            raise ParameterError(f"--out {d}: is a folder with other files ({shown}) and no flutterlab result in "
                                 f"it; a result replaces its folder whole, so give a new or empty folder")
    p = d
    while not p.exists():  # the first existing ancestor must be a writable folder
        if p.parent == p:
            break
        p = p.parent
    if p.exists() and not p.is_dir():
        raise ParameterError(f"--out {d}: {p} is a file, so the folder cannot be created under it")
    if not os.access(p, os.W_OK | os.X_OK):
        raise ParameterError(f"--out {d}: folder {p} is not writable")
    try:  # a real test (os.access says yes as root, e.g. under /proc)
        os.rmdir(tempfile.mkdtemp(prefix=".flutterlab-check-", dir=p))
    except OSError as exc:
        raise ParameterError(f"--out {d}: cannot create a folder in {p} ({exc.strerror or exc})") from None
    if d.exists() and any(not os.access(f, os.W_OK) for f in d.iterdir() if f.is_file()):
        raise ParameterError(f"--out {d}: holds files that are not writable")
    return d


class Terminate(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: stop cleanly, keep what is done."""


class stop_on_signals:
    """While active, SIGTERM raises :class:`Terminate` in the main thread and SIGINT KeyboardInterrupt.

    The signal is also remembered (``received``: "Ctrl-C" or "SIGTERM") and every callable in ``callbacks``
    is called first (e.g. ``Identification.cancel``): an exception raised by a signal handler is lost when
    the handler happens to run inside a finaliser or a callback that Python calls from C ("Exception ignored
    in ..."), and the work must stop all the same.  An ignored SIGINT inherited from the parent (a background
    job of a shell script, which is not meant to get the terminal's Ctrl-C) stays ignored."""

    def __enter__(self):
        import signal
        import threading

        self._old = None
        self.received = None
        self.callbacks = []
        if threading.current_thread() is threading.main_thread():
            def on_signal(signum, frame):
                self.received = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
                for cb in list(self.callbacks):
                    try:
                        cb()
                    except Exception:  # noqa: BLE001 - the interrupt itself must still be raised
                        pass
                raise Terminate() if signum == signal.SIGTERM else KeyboardInterrupt()

            old_term = signal.signal(signal.SIGTERM, on_signal)
            old_int = signal.getsignal(signal.SIGINT)
            if old_int is signal.SIG_IGN:  # inherited ignore: kept, nothing to restore
                old_int = None
            else:
                signal.signal(signal.SIGINT, on_signal)
            self._old = (old_term, old_int)
        return self

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old[0])
            if self._old[1] is not None:
                signal.signal(signal.SIGINT, self._old[1])
        return False


#: statuses of a result that did not finish: it never replaces a finished one (see :func:`save_atomic`)
UNFINISHED = ("running", "cancelled", "failed")


def save_atomic(save, out, cancelled: bool = False):
    """Write results with ``save(tmpdir)`` into a fresh folder beside ``out``, then move it into place.

    An interrupted write never leaves a half-written ``out``.  A cancelled (or failed) run never replaces a finished
    result, of any command (:func:`_finished`): it goes to ``out.cancelled``, or ``out.cancelled.1``, ...  A folder that
    is not a flutterlab result (:func:`replaceable`) is never replaced: the result goes to ``out.1``, ``out.2``, ...
    When an earlier result is replaced, the entries of its folder that flutterlab did not write (not in
    :data:`RESULT_FILES`, and not written anew) are carried over.  Returns the folder written.
    """
    import os
    import shutil
    import tempfile
    from pathlib import Path

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        save(tmp)
        os.chmod(tmp, 0o777 & ~_umask())

        def may_write(t):
            return replaceable(t) and not (cancelled and _finished(t))

        base = out
        if not may_write(out) and cancelled and replaceable(out):
            base = out.with_name(out.name + ".cancelled")
        target, k = base, 1
        while not may_write(target):  # never a finished result, never a folder of other files
            target = base.with_name(f"{base.name}.{k}")
            k += 1
        if not target.exists():
            os.replace(tmp, target)
            return target
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=out.parent))
        os.rmdir(old)
        os.replace(target, old)
        try:
            os.replace(tmp, target)
        except OSError:
            os.replace(old, target)  # the earlier result back where it was; the new one kept beside it
            kept = target.with_name(f"{target.name}.new")
            if not kept.exists():
                os.replace(tmp, kept)
            raise
        for entry in old.iterdir():  # the user's own entries stay with the result
            if entry.name not in RESULT_FILES and not (target / entry.name).exists():
                os.replace(entry, target / entry.name)
        shutil.rmtree(old, ignore_errors=True)
        return target
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _umask() -> int:
    import os

    m = os.umask(0)
    os.umask(m)
    return m
