"""Tests of the run store and the executors (local processes, Dask, serial)."""

from __future__ import annotations

import os
import pickle
import sqlite3
import threading

import numpy as np
import pytest

from flutterlab.errors import ParameterError
from flutterlab.execution import (
    SCHEDULER_ENV,
    DaskExecutor,
    LocalExecutor,
    RunStore,
    SerialExecutor,
    canonical_json,
    get_executor,
    run_key,
)


# ---------------------------------------------------------------- task functions (top level: picklable)
def square_run(item):
    """A fake high-fidelity run; logs each call to a file so calls can be counted across processes."""
    if item.get("log"):
        with open(item["log"], "a") as fh:
            fh.write(f"{item['x']}\n")
    x = float(item["x"])
    return {
        "V": np.array([x, x**2, np.nan]),
        "mu": np.array([complex(x, 1.0), complex(1.0, -x)]),
        "n": 3,
    }


def die_once_run(item):
    """Kills its worker process the first time item x == 1 runs (marker file), then succeeds."""
    if item["x"] == item["kill"] and not os.path.exists(item["marker"]):
        with open(item["marker"], "w"):
            pass
        os._exit(1)
    return {"y": np.array([10.0 * item["x"]])}


def die_once_each_run(item):
    """Every item with kill=True kills its worker the first time it runs."""
    marker = os.path.join(item["dir"], f"died-{item['x']}")
    if item["kill"] and not os.path.exists(marker):
        with open(marker, "w"):
            pass
        os._exit(1)
    return {"y": item["x"] + 0.5}


def store_writer_run(item):
    """Writes to a shared store from inside a worker process."""
    store = RunStore(item["path"])
    for i in range(item["n"]):
        store.put(f"{item['x']}-{i}", {"i": np.arange(i)})
    return {"pid": os.getpid()}


def always_die_run(item):
    if item["x"] == 0:
        os._exit(3)
    return {"y": item["x"]}


def failing_run(item):
    if item["x"] == 2:
        raise ValueError("continuation did not start for x=2")
    return {"y": item["x"]}


def _calls(log):
    if not os.path.exists(log):
        return []
    with open(log) as fh:
        return [float(s) for s in fh.read().split()]


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))


# ---------------------------------------------------------------- store
def test_keys_are_canonical():
    k1 = run_key("aerofoil", "abc123", {"ka2": 0.1 + 0.2, "ka3": [1, 2.0]}, {"harmonics": 5, "tol": 1e-8})
    k2 = run_key("aerofoil", "abc123", {"ka3": (1, 2), "ka2": 0.3}, {"tol": 1e-8, "harmonics": 5})
    assert k1 == k2 and len(k1) == 64
    assert k1 != run_key("aerofoil", "abc124", {"ka2": 0.3, "ka3": [1, 2]}, {"harmonics": 5, "tol": 1e-8})
    assert k1 != run_key("aerofoil", "abc123", {"ka2": 0.3000001, "ka3": [1, 2]}, {"harmonics": 5, "tol": 1e-8})
    assert k1 != run_key("aerofoil", "abc123", {"ka2": 0.3, "ka3": [1, 2]}, {"harmonics": 7, "tol": 1e-8})
    assert canonical_json({"b": np.float64(1.5), "a": np.arange(2)}) == '{"a":[0,1],"b":1.5}'
    with pytest.raises(ParameterError):
        run_key("m", None, {"x": object()})


def test_store_round_trip(tmp_path):
    store = RunStore(tmp_path / "runs.db")
    result = {
        "V": np.array([[1.0, np.nan], [np.inf, -2.5]]),
        "mu": np.array([0.5 + 1j, -1.0 - 0.25j]),
        "stable": np.array([True, False]),
        "n": np.int64(7),
        "x": np.float32(0.25),
        "z": 2 - 1j,
        "status": "ok",
        "nested": {"a": [1, 2.5, float("nan")], "b": None},
    }
    store.put("k1", result)
    rec = store.get("k1")
    assert rec.ok and rec.status == "ok" and rec.message == ""
    got = rec.result
    for name in ("V", "mu", "stable"):
        assert isinstance(got[name], np.ndarray)
        assert got[name].dtype == result[name].dtype and got[name].shape == result[name].shape
        np.testing.assert_array_equal(got[name], result[name])
    assert got["n"] == 7 and got["x"] == 0.25 and got["z"] == 2 - 1j and got["status"] == "ok"
    assert got["nested"]["a"][:2] == [1, 2.5] and np.isnan(got["nested"]["a"][2]) and got["nested"]["b"] is None
    store.put("k2", None, status="failed", message="Newton diverged")
    rec2 = store.get("k2")
    assert rec2.status == "failed" and rec2.message == "Newton diverged" and rec2.result is None
    assert store.get("missing") is None and "k1" in store and "missing" not in store
    assert store.keys() == ["k1", "k2"] and store.count() == 2 and len(store) == 2
    assert store.count("failed") == 1 and store.keys("ok") == ["k1"]
    store.put("k2", {"y": 1.0})  # replace
    assert store.get("k2").ok and store.count() == 2
    with pytest.raises(ParameterError):
        store.put("k3", {}, status="weird")
    with sqlite3.connect(tmp_path / "runs.db") as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_store_persists_across_reopen_and_pickle(tmp_path):
    path = tmp_path / "sub" / "runs.db"
    store = RunStore(path)
    store.put("a", {"v": np.arange(3.0)})
    store.close()
    again = RunStore(path)
    np.testing.assert_array_equal(again.get("a").result["v"], [0.0, 1.0, 2.0])
    clone = pickle.loads(pickle.dumps(again))
    assert clone.count() == 1 and clone.path == again.path


def test_store_concurrent_threads(tmp_path):
    store = RunStore(tmp_path / "runs.db")

    def writer(t):
        for i in range(20):
            store.put(f"{t}-{i}", {"i": i})

    threads = [threading.Thread(target=writer, args=(t,)) for t in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert store.count() == 80


# ---------------------------------------------------------------- executors
def test_get_executor_choice(monkeypatch):
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    ex = get_executor()
    assert isinstance(ex, LocalExecutor) and ex.max_workers == max(1, (os.cpu_count() or 2) - 1)
    assert isinstance(get_executor("serial"), SerialExecutor)
    assert isinstance(get_executor("local", max_workers=3), LocalExecutor)
    d = get_executor("tcp://127.0.0.1:8786")
    assert isinstance(d, DaskExecutor) and d.address == "tcp://127.0.0.1:8786"  # not connected yet
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://10.0.0.1:8786")
    assert isinstance(get_executor(), DaskExecutor)
    assert get_executor(ex) is ex
    with pytest.raises(ParameterError):
        LocalExecutor(max_workers=0)


def test_no_recompute_on_repeat(tmp_path):
    store = RunStore(tmp_path / "runs.db")
    log = str(tmp_path / "calls.log")
    items = [{"x": float(i), "log": log} for i in range(5)]
    key_fn = lambda it: run_key("square", "v1", {"x": it["x"]})  # noqa: E731
    seen = []
    with LocalExecutor(max_workers=2) as ex:
        first = ex.map_runs(square_run, items, store=store, key_fn=key_fn, progress=lambda f, m: seen.append((round(f * len(items)), int(m.split('/')[1]))))
        assert first.counts == (5, 0, 0) and store.count() == 5
        assert sorted(_calls(log)) == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert seen[-1] == (5, 5)
        more = items + [{"x": 5.0, "log": log}, {"x": 5.0, "log": log}]  # one new run, given twice
        second = ex.map_runs(square_run, more, store=store, key_fn=key_fn)
    assert second.counts == (1, 6, 0)
    assert second.statuses == ["reused"] * 5 + ["made", "reused"]
    assert store.count() == 6
    assert sorted(_calls(log)) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # nothing ran twice
    for a, b in zip(first.results, second.results[:5]):
        _assert_same(a, b)
    _assert_same(second.results[5], second.results[6])
    # a fresh store object on the same file still knows every run
    third = SerialExecutor().map_runs(square_run, more, store=RunStore(tmp_path / "runs.db"), key_fn=key_fn)
    assert third.counts == (0, 7, 0)


def test_failures_are_recorded_not_retried(tmp_path):
    store = RunStore(tmp_path / "runs.db")
    items = [{"x": i} for i in range(4)]
    out = SerialExecutor().map_runs(failing_run, items, store=store)
    assert out.counts == (3, 0, 1)
    assert out.results[2] is None and "x=2" in out.messages[2] and out.statuses[2] == "failed"
    assert store.count("failed") == 1 and "ValueError" in store.get(out.keys[2]).message
    again = SerialExecutor().map_runs(failing_run, items, store=store, rerun_failed=False)
    assert again.counts == (0, 3, 1) and again.statuses[2] == "failed"


def test_local_executor_survives_a_dying_worker(tmp_path):
    store = RunStore(tmp_path / "runs.db")
    marker = str(tmp_path / "died")
    items = [{"x": i, "kill": 1, "marker": marker} for i in range(6)]
    with LocalExecutor(max_workers=2) as ex:
        out = ex.map_runs(die_once_run, items, store=store, retries=2)
    assert os.path.exists(marker)  # the worker really died once
    assert out.counts == (6, 0, 0) and out.retried >= 1
    assert [r["y"][0] for r in out.results] == [10.0 * i for i in range(6)]
    assert store.count("ok") == 6 and store.count("failed") == 0


def test_local_executor_several_deaths_in_one_batch(tmp_path):
    items = [{"x": i, "kill": i in (1, 2, 5), "dir": str(tmp_path)} for i in range(8)]
    with LocalExecutor(max_workers=2) as ex:
        out = ex.map_runs(die_once_each_run, items, retries=3)
    assert out.counts == (8, 0, 0)
    assert [r["y"] for r in out.results] == [i + 0.5 for i in range(8)]
    assert sorted(os.listdir(tmp_path)) == ["died-1", "died-2", "died-5"]


def test_store_shared_by_worker_processes(tmp_path):
    path = str(tmp_path / "runs.db")
    RunStore(path)
    items = [{"x": x, "n": 25, "path": path} for x in range(4)]
    with LocalExecutor(max_workers=2) as ex:
        out = ex.map_runs(store_writer_run, items)
    assert out.counts == (4, 0, 0)
    store = RunStore(path)
    assert store.count() == 100
    np.testing.assert_array_equal(store.get("3-24").result["i"], np.arange(24))


def test_local_executor_gives_up_after_retries(tmp_path):
    items = [{"x": i} for i in range(3)]
    with LocalExecutor(max_workers=1) as ex:
        out = ex.map_runs(always_die_run, items, retries=1)
    assert out.statuses[0] == "failed" and "worker died 2 times" in out.messages[0]
    assert out.results[1:] == [{"y": 1}, {"y": 2}]


def test_cancel_returns_partial_results(tmp_path):
    stop = threading.Event()
    done = []

    def progress(fraction, message):  # the package's one signature: message "done/total"
        d = int(message.split("/")[0])
        done.append(d)
        if d >= 2:
            stop.set()

    out = SerialExecutor().map_runs(square_run, [{"x": float(i)} for i in range(6)], progress=progress, cancel=stop)
    assert out.cancelled and out.made == 2
    assert out.statuses[:2] == ["made", "made"] and set(out.statuses[2:]) == {"cancelled"}


@pytest.mark.slow
def test_dask_local_cluster_matches_local_executor(tmp_path):
    distributed = pytest.importorskip("distributed")
    items = [{"x": float(i)} for i in range(6)]
    with LocalExecutor(max_workers=2) as ex:
        ref = ex.map_runs(square_run, items)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        dex = get_executor(client)
        assert isinstance(dex, DaskExecutor)
        store = RunStore(tmp_path / "runs.db")
        got = dex.map_runs(square_run, items, store=store)
        assert got.counts == (6, 0, 0)
        for a, b in zip(ref.results, got.results):
            _assert_same(a, b)
        assert dex.map_runs(square_run, items, store=store).counts == (0, 6, 0)
        # a worker dies mid-run: Dask reschedules, nothing is lost
        marker = str(tmp_path / "died")
        out = dex.map_runs(die_once_run, [{"x": i, "kill": 2, "marker": marker} for i in range(5)], store=store)
        assert os.path.exists(marker)
        assert out.counts == (5, 0, 0)
        assert [r["y"][0] for r in out.results] == [10.0 * i for i in range(5)]
        dex.close()  # does not close a client it did not create
        assert client.status == "running"
