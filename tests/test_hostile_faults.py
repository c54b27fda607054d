"""Faults during a run (issue #9): Ctrl-C and SIGTERM of ``identify``, a SIGKILLed worker, Dask faults.

Each test runs the real ``flutterlab`` command in a subprocess (tiny budgets) and checks that it
ends within seconds with a one-line message and the documented exit status, that no process it
started is left behind (worker, forkserver, resource tracker) and that no earlier result is lost.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")

ROOT = Path(__file__).resolve().parents[1]
BUDGET = dict(n_increment=6, n_validation=4, min_train=6, n_samples=200, n_band_samples=100)
#: a finished identification at this small budget: "completed" (exit 0) or, when its 4 comparison runs cannot
#: show the surrogate converged, "not converged" (exit 3, results written and flagged); these tests are about
#: faults, not convergence, and both are finished results that an interrupted run must not replace
FINISHED = {0: "completed", 3: "not converged"}


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    env.pop("FLUTTERLAB_SCHEDULER", None)
    return env


def _cli(*argv, **kw):
    return [sys.executable, "-m", "flutterlab.cli", *map(str, argv)]


def _default_sigint():
    """In the child before exec: SIGINT back to its default.  A shell without job control starts background
    commands with SIGINT ignored, the ignore is inherited through exec, and Python keeps an inherited ignore:
    a suite started as `pytest &` from a script would otherwise send its Ctrl-C to commands that ignore it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run(*argv, timeout=120):
    return subprocess.run(_cli(*argv), env=_env(), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def obs(tmp_path_factory):
    d = tmp_path_factory.mktemp("obs")
    csv = d / "obs.csv"
    r = _run("pseudo", "rig-cfg1-lee", "--out", csv, "--k", "6", "--seed", "3")
    assert r.returncode == 0, r.stderr
    return csv


def _identify(obs, out, store, *extra, max_train=12, accuracy=None, method="sdb"):
    argv = ["identify", "rig-cfg1-lee", "--data", obs, "--dof", "h", "--params", "Ka2,Ka3",
            "--prior", "Ka2=600:900", "--prior", "Ka3=3500:6500", "--method", method, "--sigma", "0.5",
            "--seed", "4", "--store", store, "--out", out, *extra]
    settings = dict(BUDGET, max_train=max_train)
    if accuracy is not None:
        settings["accuracy"] = accuracy
    for k, v in settings.items():
        argv += ["--setting", f"{k}={v}"]
    return argv


def _tree(proc):
    try:
        return [proc] + proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _wait_gone(procs, timeout=15.0):
    t_end = time.monotonic() + timeout
    alive = list(procs)
    while alive and time.monotonic() < t_end:
        alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.1)
    return alive


def _start_until_runs(argv, store, n_runs=2, timeout=90.0):
    """Start ``argv`` and return (Popen, psutil process) once ``store`` holds ``n_runs`` runs."""
    import sqlite3

    p = subprocess.Popen(_cli(*argv), env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_default_sigint)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if p.poll() is not None:
            out, err = p.communicate()
            pytest.fail(f"identify ended before it was interrupted: {p.returncode}\n{err[-2000:]}")
        try:
            with sqlite3.connect(str(store), timeout=1) as c:
                n = c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            if n >= n_runs:
                break
        except sqlite3.Error:
            pass
        time.sleep(0.1)
    else:
        p.kill()
        pytest.fail("no run was stored in time")
    return p, psutil.Process(p.pid)


@pytest.mark.slow  # about 30 s: three commands in subprocesses
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupted_identify_keeps_the_finished_result_and_resumes(obs, tmp_path, sig):
    out, store = tmp_path / "id", tmp_path / "runs.sqlite"
    # a complete earlier result in --out
    r = _run(*_identify(obs, out, tmp_path / "first.sqlite", "--scheduler", "serial"))
    assert r.returncode in FINISHED, r.stderr
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    assert json.loads(before["summary.json"])["status"] == FINISHED[r.returncode] and len(before["posterior.csv"]) > 10000
    # a long run into the same --out, on one local worker, interrupted once it has stored runs
    argv = _identify(obs, out, store, "--workers", "1", max_train=200, accuracy=1e-6, method="pidb")
    p, proc = _start_until_runs(argv, store)
    procs = _tree(proc)
    assert len(procs) >= 2  # the command and at least its worker
    if sig == signal.SIGINT:  # Ctrl-C at a terminal reaches the whole process group
        for q in procs:
            try:
                q.send_signal(sig)
            except psutil.NoSuchProcess:
                pass
    else:
        p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 1, stderr[-2000:]
    assert "Traceback" not in stderr
    assert "cancelled by" in stderr and ("SIGTERM" if sig == signal.SIGTERM else "Ctrl-C") in stderr
    assert not _wait_gone(procs), "processes left behind"
    # the finished result is intact; the partial one is beside it with status "cancelled"
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    part = out.with_name(out.name + ".cancelled")
    assert json.loads((part / "summary.json").read_text())["status"] == "cancelled"
    assert not [f for f in tmp_path.iterdir() if ".partial-" in f.name or ".old-" in f.name]
    # a rerun with the store resumes: the runs stored before are reused, not computed again
    import sqlite3

    with sqlite3.connect(str(store)) as c:
        n_stored = c.execute("SELECT COUNT(*) FROM runs WHERE status = 'ok'").fetchone()[0]
    assert n_stored >= 2
    out2 = tmp_path / "id2"
    r = _run(*_identify(obs, out2, store, "--scheduler", "serial"))
    assert r.returncode in FINISHED, r.stderr
    s = json.loads((out2 / "summary.json").read_text())
    assert s["status"] == FINISHED[r.returncode]
    assert s["runs_reused"] >= min(n_stored, 2), s


def test_cancelled_run_into_a_new_folder_writes_partial_results(obs, tmp_path):
    out, store = tmp_path / "id", tmp_path / "runs.sqlite"
    argv = _identify(obs, out, store, "--workers", "1", max_train=200, accuracy=1e-6, method="pidb")
    p, proc = _start_until_runs(argv, store)
    procs = _tree(proc)
    p.send_signal(signal.SIGTERM)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 1 and "Traceback" not in stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "cancelled"
    assert not _wait_gone(procs)


def test_sigkill_of_identify_leaves_no_process(obs, tmp_path):
    """SIGKILL cannot be handled: the workers notice their parent is gone and end themselves."""
    out, store = tmp_path / "id", tmp_path / "runs.sqlite"
    argv = _identify(obs, out, store, "--workers", "1", max_train=200, accuracy=1e-6, method="pidb")
    p, proc = _start_until_runs(argv, store)
    procs = _tree(proc)
    assert len(procs) >= 2
    p.kill()  # not reaped yet: the workers must notice a zombie parent too
    assert not _wait_gone(procs[1:], timeout=20), "worker or helper process left behind"
    p.communicate(timeout=30)


@pytest.mark.slow  # about 30 s: two or three commands in subprocesses
def test_sigkilled_worker_is_replaced_and_the_run_completes(obs, tmp_path):
    out, store = tmp_path / "id", tmp_path / "runs.sqlite"
    argv = _identify(obs, out, store, "--workers", "1", max_train=24)
    p, proc = _start_until_runs(argv, store, n_runs=1)
    # workers are forked by the forkserver (a child of the command): grandchildren of the command
    workers = [q for q in proc.children(recursive=True) if q.ppid() != proc.pid]
    assert workers, [q.cmdline() for q in proc.children(recursive=True)]
    for w in workers:
        try:
            w.kill()
        except psutil.NoSuchProcess:
            pass
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode in FINISHED, stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == FINISHED[p.returncode] and s["hbm_runs"] >= 12


def _scheduler():
    """A Dask scheduler in its own process: (Popen, address)."""
    pytest.importorskip("distributed")
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", "0",
                              "--no-dashboard", "--host", "127.0.0.1"], env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        line = sched.stdout.readline()
        if "Scheduler at:" in line:
            return sched, line.split("Scheduler at:")[1].strip()
        if not line and sched.poll() is not None:
            break
    sched.kill()
    pytest.fail("the Dask scheduler did not start")


def test_dask_without_workers_stops_after_the_timeout(obs, tmp_path):
    sched, addr = _scheduler()
    try:
        t0 = time.monotonic()
        r = _run(*_identify(obs, tmp_path / "id", tmp_path / "runs.sqlite", "--scheduler", addr,
                            "--worker-timeout", "3"), timeout=90)
        elapsed = time.monotonic() - t0
    finally:
        sched.kill()
        sched.wait(10)
    assert r.returncode == 1, r.stderr
    assert "no worker for 3 s" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()[-1]) < 400
    assert elapsed < 80


def test_dead_scheduler_address_is_a_message(obs, tmp_path):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there
    r = _run(*_identify(obs, tmp_path / "id", tmp_path / "runs.sqlite", "--scheduler", f"tcp://127.0.0.1:{port}",
                        "--connect-timeout", "2"), timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "cannot reach the Dask scheduler" in r.stderr


@pytest.mark.slow  # about 30 s: two or three commands in subprocesses
def test_lost_scheduler_is_a_message_and_keeps_finished_runs(obs, tmp_path):
    """The scheduler (and its worker) go away mid-run: a message, exit 1, the runs finished are stored."""
    pytest.importorskip("distributed")
    import sqlite3

    store = tmp_path / "runs.sqlite"
    sched, addr = _scheduler()
    try:
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nworkers", "1",
                                   "--nthreads", "1", "--no-dashboard"], env=_env(), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        try:
            argv = _identify(obs, tmp_path / "id", store, "--scheduler", addr, max_train=200, accuracy=1e-6,
                             method="pidb")
            p, _ = _start_until_runs(argv, store, n_runs=2)
            sched.kill()
            sched.wait(10)
            _, stderr = p.communicate(timeout=90)
        finally:
            worker.kill()
            worker.wait(10)
    finally:
        if sched.poll() is None:
            sched.kill()
    assert p.returncode == 1, stderr[-2000:]
    assert "Traceback" not in stderr and "Dask scheduler" in stderr
    with sqlite3.connect(str(store)) as c:
        assert c.execute("SELECT COUNT(*) FROM runs WHERE status = 'ok'").fetchone()[0] >= 2


def test_app_stop_and_closed_session_end_the_worker_processes(obs, tmp_path):
    """Stop in the Identify pane (and closing its session) really ends the HBM worker processes."""
    from flutterlab.ui.identify import IdentifyViewer

    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    for how in ("stop", "close"):
        pane = IdentifyViewer(threaded=True, store_path=tmp_path / f"{how}.sqlite", use_store=True)
        try:
            assert pane.load_bytes(obs.read_bytes(), "obs.csv"), pane.error
            pane.param.update(params=["Ka2", "Ka3"], prior={"Ka2": (600.0, 900.0), "Ka3": (3500.0, 6500.0)},
                              method="pidb", executor="processes",
                              settings=dict(BUDGET, max_train=200, accuracy=1e-6))
            assert pane.run() is not None, pane.error
            t_end = time.monotonic() + 60
            new = []
            while time.monotonic() < t_end and not new:  # the pool's workers (grandchildren via the forkserver)
                new = [p for p in me.children(recursive=True) if p.pid not in before and p.ppid() != me.pid]
                time.sleep(0.1)
            assert new, "no worker process started"
            time.sleep(1.0)
            if how == "stop":
                pane.stop()
            else:
                pane.close()
            assert not _wait_gone(new, timeout=15), f"{how}: worker processes still running"
            assert pane.wait(30)
        finally:
            pane.close()


def test_sigterm_of_continue_keeps_the_earlier_branch(tmp_path):
    out = tmp_path / "b"
    r = _run("continue", "rig-cfg1-lee", "-H", "3", "--stability", "none", "--v-max", "20", "--out", out)
    assert r.returncode == 0, r.stderr
    before = (out / "branch.csv").read_bytes()
    # a long run (time-domain stability at every point) into the same folder, stopped by SIGTERM
    p = subprocess.Popen(_cli("continue", "rig-cfg1-lee", "-H", "12", "--stability", "time", "--v-max", "40",
                              "--max-points", "5000", "--out", out, "--progress"),
                         env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = ""
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and " 3 points" not in seen:  # the progress line: points are coming
        c = p.stderr.read(1)
        if not c:
            break
        seen += c
    assert p.poll() is None, f"the continuation ended before it was interrupted: {seen[-500:]}"
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=60)
    stderr = seen + stderr
    assert p.returncode == 1 and "Traceback" not in stderr, stderr[-2000:]
    assert (out / "branch.csv").read_bytes() == before
    s = json.loads((out.with_name("b.cancelled") / "summary.json").read_text())
    assert s["status"] == "cancelled"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the dropped exception, on purpose
def test_an_interrupt_lost_in_a_finaliser_still_cancels():
    """A signal handler that runs inside a finaliser raises there, and Python drops that exception ("Exception
    ignored in ..."): the cause of a Ctrl-C that an identification once ignored.  ``stop_on_signals`` remembers
    the signal and calls its callbacks (the identification's cancel) before raising, so the work still stops."""
    import os
    import threading

    from flutterlab.outputs import stop_on_signals

    class SignalsDuringDel:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # bytecode for the interpreter to run the handler in, inside __del__
                pass

    cancelled = threading.Event()
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a command started from a terminal
    try:
        with stop_on_signals() as sig:
            sig.callbacks.append(cancelled.set)
            obj = SignalsDuringDel()
            del obj  # the KeyboardInterrupt raised inside __del__ is swallowed by Python
            for _ in range(1000):
                pass
        assert sig.received == "Ctrl-C" and cancelled.is_set()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is put back
        # an inherited ignore (a background job of a script) is respected: Ctrl-C at the terminal is not for it
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with stop_on_signals() as sig:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
