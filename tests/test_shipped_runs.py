"""Runs shipped with the package (flutterlab.identify.shipped_runs) and the app's default TR9
identification reusing them (issue #14: "runs shipped with the package and reused through the store")."""

import gzip
import json

import numpy as np
import pytest

from flutterlab.errors import FlutterlabError
from flutterlab.execution import RunStore, decode_result, encode_result, engine_version, run_key
from flutterlab.identify.shipped_runs import SHIPPED_RUNS_FILE, export_runs, seed_store, shipped_runs_info


def _store_with_runs(path, n=3):
    st = RunStore(path)
    keys = []
    for i in range(n):
        k = run_key("rig-cfg1", {"f": 1}, {"Ka2": float(i), "Ka3": 2.0 * i}, {"H": 5})
        st.put(k, {"V": np.linspace(0, 1, 4) * i, "ok": True, "n": i})
        keys.append(k)
    st.put(run_key("rig-cfg1", {"f": 1}, {"Ka2": -1.0}, {"H": 5}), None, status="failed", message="diverged")
    return st, keys


def test_export_and_seed_keep_keys_and_results_exactly(tmp_path):
    src, keys = _store_with_runs(tmp_path / "a.sqlite")
    out = tmp_path / "runs.json.gz"
    assert export_runs(src, out, keys=keys[:2], description="two runs") == 2  # only the chosen records
    info = shipped_runs_info(out)
    assert (info.n_runs, info.engine, info.usable, info.description) == (2, engine_version(), True, "two runs")
    dst = RunStore(tmp_path / "b.sqlite")
    # a run the store already holds is kept as it is, not overwritten
    dst.put(keys[0], {"mine": 1})
    assert seed_store(dst, out) == 1 and seed_store(dst, out) == 0
    assert dst.get_result(keys[0]) == {"mine": 1}
    a, b = src.get_result(keys[1]), dst.get_result(keys[1])
    np.testing.assert_array_equal(a["V"], b["V"])
    assert a["n"] == b["n"] == 1 and keys[2] not in dst
    # the stored text is copied byte for byte
    assert src._conn().execute("SELECT result FROM runs WHERE key=?", (keys[1],)).fetchone() == \
        dst._conn().execute("SELECT result FROM runs WHERE key=?", (keys[1],)).fetchone()
    # seeding by path works too, and failed runs travel with their status
    assert export_runs(src, out) == 4
    assert seed_store(str(tmp_path / "c.sqlite"), out) == 4
    c = RunStore(tmp_path / "c.sqlite")
    assert c.count("failed") == 1 and c.count("ok") == 3


def test_runs_of_another_engine_version_are_never_served(tmp_path):
    src, keys = _store_with_runs(tmp_path / "a.sqlite")
    out = tmp_path / "runs.json.gz"
    export_runs(src, out)
    with gzip.open(out, "rt") as f:
        doc = json.load(f)
    doc["engine"] = "0.0.0+r0"
    with gzip.open(out, "wt") as f:
        json.dump(doc, f)
    assert not shipped_runs_info(out).usable
    dst = RunStore(tmp_path / "b.sqlite")
    assert seed_store(dst, out) == 0 and dst.count() == 0


# mtime=0 and ids: the gzip header carries a time stamp, and test ids must be the same in every
# pytest-xdist worker (each collects the suite itself).
@pytest.mark.parametrize("content", [b"not gzip", gzip.compress(b"{\"format\": \"other\"}", mtime=0),
                                     gzip.compress(b"{\"format\": \"flutterlab-shipped-runs\", \"runs\": [{\"key\": 1}]}",
                                                   mtime=0)],
                         ids=["not-gzip", "other-format", "bad-run"])
def test_malformed_shipped_file_is_a_clear_error(tmp_path, content):
    p = tmp_path / "bad.json.gz"
    p.write_bytes(content)
    with pytest.raises(FlutterlabError, match="shipped runs"):
        seed_store(RunStore(tmp_path / "s.sqlite"), p)


def test_the_package_ships_current_runs_small():
    assert SHIPPED_RUNS_FILE.exists()
    assert SHIPPED_RUNS_FILE.stat().st_size < 5 * 1024 * 1024
    info = shipped_runs_info()
    # a failure here means the engine changed: regenerate with bench/make_shipped_runs.py
    assert info.usable, f"shipped runs computed by {info.engine}, engine is {engine_version()}"
    assert info.n_runs > 50 and "TR9" in info.description
    with gzip.open(SHIPPED_RUNS_FILE, "rt") as f:
        rec = next(r for r in json.load(f)["runs"] if r["status"] == "ok")
    assert decode_result(rec["result"]) is not None and encode_result(decode_result(rec["result"]))


def test_cli_shipped_runs_option_seeds_the_store(tmp_path, capsys):
    import argparse

    from flutterlab.errors import ParameterError
    from flutterlab.identify.cli import _store

    with pytest.raises(ParameterError, match="--shipped-runs needs --store"):
        _store(argparse.Namespace(store=None, shipped_runs=True))
    st = _store(argparse.Namespace(store=str(tmp_path / "s.sqlite"), shipped_runs=True))
    n = shipped_runs_info().n_runs
    assert st.count() == n and f"shipped runs: {n} of {n} copied" in capsys.readouterr().err
    assert _store(argparse.Namespace(store=str(tmp_path / "t.sqlite"), shipped_runs=False)).count() == 0


@pytest.mark.slow
def test_app_default_tr9_identification_converges_on_the_shipped_runs(tmp_path):
    """The Identify pane's defaults on tr9 (pseudo data 1, PIDB, default budget, H = 8) with its run
    store seeded from the shipped runs: completed (converged), the 95 % intervals contain the truth of
    thesis Table 6.2, and every HBM run comes from the store (none computed)."""
    from flutterlab.ui.identify import IdentifyViewer

    iv = IdentifyViewer(threaded=False, store_path=tmp_path / "app.sqlite")
    iv.model = "tr9"
    assert iv.error == "" and iv.budget == "default" and iv.method == "pidb" and iv.harmonics == 8
    iv.run()
    assert iv.error == "", iv.error
    res = iv.result
    summ = res.summary()
    assert summ["status"] == "completed", (summ["status"], iv.status)
    assert res.runs_made == 0 and res.runs_reused > 50, (res.runs_made, res.runs_reused)
    truth = iv.observations.meta["truth"]
    assert truth == {"Kb2": -31.32, "Kb3": 590.6}
    for name, t in truth.items():
        lo, hi = summ["parameters"][name]["ci95"]
        assert lo < t < hi, (name, lo, hi, t)
