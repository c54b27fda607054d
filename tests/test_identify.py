"""Tests of the identification engine: observations, pseudo data, SDB/IDB/PIDB, resume, records, CLI.

Budgets are small (tens of HBM runs at H = 5); the Bristol benchmark lives in bench/bench_identify.py.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.datasets import dataset_path
from flutterlab.errors import DataFileError, ParameterError
from flutterlab.execution import LocalExecutor, RunStore, SerialExecutor
from flutterlab.identify import (
    IdentificationResult,
    Identification,
    IterationRecord,
    Observations,
    branch_features,
    pseudo_data,
    read_observations,
    select_models,
    sigma_sensitivity,
)

DATA = dataset_path("bristol-cfg1")  # shipped package data (flutterlab.datasets)
BRISTOL = {"V": "wind_speed_m_s", "amplitude": "heave_amp_m"}
TRUTH = {"Ka2": 750.67, "Ka3": 5007.38}  # rig-cfg1-lee
TINY = dict(n_increment=8, n_validation=8, max_train=16, accuracy=0.01, n_samples=400, n_band_samples=300)

needs_data = pytest.mark.skipif(not DATA.exists(), reason="Bristol data file not available")


# ------------------------------------------------------------------------------------------ observations
@needs_data
def test_bristol_file_reads_with_the_issue_mapping():
    o1 = read_observations(DATA, dof="h", columns=BRISTOL, where={"config": "1", "in_8_11_subset": "1"})
    o2 = read_observations(DATA, dof="h", columns=["V=wind_speed_m_s", "amplitude=heave_amp_m"],
                           where=["config=2", "in_8_11_subset=1"])
    assert len(o1) == 8 and len(o2) == 11
    assert (o1.n_stable, o1.n_unstable) == (4, 4)
    assert (o2.n_stable, o2.n_unstable) == (4, 7)
    assert 15.8 not in o1.V.tolist()  # the dropped cfg 1 point
    np.testing.assert_allclose(o1.V[:4], [14.9, 15.7, 16.5, 17.2])
    np.testing.assert_allclose(o1.amplitude[-1], 0.0447739)
    assert o1.dof == "h" and "config=1" in o1.source
    # freq_Hz found under its alias; blank for stable points
    assert o1.frequency_hz is not None
    assert np.all(np.isnan(o1.frequency_hz[o1.stable])) and np.all(np.isfinite(o1.frequency_hz[~o1.stable]))
    # without the subset filter cfg 1 has the extra point
    assert len(read_observations(DATA, columns=BRISTOL, where={"config": "1"})) == 9


def test_observation_csv_round_trip(tmp_path):
    o = Observations(V=[15.0, 16.0, 17.5], amplitude=[0.01, 0.02, 0.03], stable=[False, True, True],
                     frequency_hz=[2.4, np.nan, np.nan], dof="h", source="test")
    p = tmp_path / "obs.csv"
    o.to_csv(p)
    assert p.read_text().splitlines()[0] == "V,amplitude,stability,frequency_Hz"
    back = read_observations(p, dof="h")
    np.testing.assert_array_equal(back.V, o.V)
    np.testing.assert_array_equal(back.amplitude, o.amplitude)
    np.testing.assert_array_equal(back.stable, o.stable)
    np.testing.assert_array_equal(np.isnan(back.frequency_hz), np.isnan(o.frequency_hz))


@pytest.mark.parametrize("body, where, message", [
    ("V,amplitude\n15,0.01\n", None, "line 1: missing column 'stability'"),
    ("V,amplitude,stability\n15,0.01,stable\n16,abc,unstable\n", None, "line 3: 'amplitude'"),
    ("V,amplitude,stability\n15,0.01,stable\n16,inf,unstable\n", None, "line 3: 'amplitude' (column 'amplitude') is not finite"),
    ("V,amplitude,stability\n15,0.01,stable\n\n16,0.02,wobbly\n", None, "line 4: stability"),
    ("V,amplitude,stability\n15,0.01\n", None, "line 2: 2 fields, expected 3"),
    ("V,amplitude,stability\n-15,0.01,stable\n", None, "line 2: 'V' (column 'V') must be > 0"),
    ("V,amplitude,stability,config\n15,0.01,stable,1\n", {"config": "2"}, "no observation rows matching config=2"),
    ("V,amplitude,stability\n15,0.01,stable\n", {"config": "2"}, "filter column 'config' is not in the header"),
    ("", None, "line 1: the file is empty"),
])
def test_malformed_observation_files_name_the_line(tmp_path, body, where, message):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(DataFileError) as exc:
        read_observations(p, dof="h", where=where)
    assert message in str(exc.value)
    assert str(p) in str(exc.value)


def test_unknown_column_mapping_is_rejected(tmp_path):
    p = tmp_path / "o.csv"
    p.write_text("speed,a,stability\n15,0.01,stable\n")
    with pytest.raises(DataFileError, match="column 'wind'"):
        read_observations(p, columns={"V": "wind", "amplitude": "a"})
    with pytest.raises(ParameterError, match="unknown observation column"):
        read_observations(p, columns={"Velocity": "speed"})
    o = read_observations(p, columns={"V": "speed", "amplitude": "a"})
    assert len(o) == 1 and o.frequency_hz is None


# ------------------------------------------------------------------------------------------ pseudo data
def test_pseudo_data_lies_on_the_branch_and_is_seeded():
    rig = get_model("rig-cfg1-lee")
    clean = pseudo_data(rig, k=6, noise=0.0, rng=3, dof="h", harmonics=5)
    assert len(clean) == 6 and clean.n_unstable == 3 and clean.n_stable == 3
    np.testing.assert_allclose(clean.V, clean.meta["V_true"])
    # the unstable points sit below the stable ones in amplitude (subcritical branch)
    assert clean.amplitude[~clean.stable].max() < clean.amplitude[clean.stable].min()
    a = pseudo_data(rig, k=6, noise=0.05, rng=3, dof="h", harmonics=5)
    b = pseudo_data(rig, k=6, noise=0.05, rng=3, dof="h", harmonics=5)
    np.testing.assert_array_equal(a.V, b.V)
    np.testing.assert_array_equal(a.amplitude, b.amplitude)
    rel = np.abs(a.V / clean.V - 1)
    assert 0 < rel.max() < 0.25
    c = pseudo_data(rig, k=6, noise=0.05, rng=4, dof="h", harmonics=5)
    assert not np.array_equal(a.V, c.V)


def test_pseudo_data_labels_come_only_from_points_with_multipliers(monkeypatch):
    """A point whose stability was not computed is no label (``Branch.stable`` reads it as False).

    Every other point of the branch loses its multipliers; the labels must still be those of the clean run:
    unstable below the fold amplitude, stable above it (the rig's subcritical branch, 3 + 3 points).
    """
    from flutterlab.continuation import Continuation

    rig = get_model("rig-cfg1-lee")
    clean = pseudo_data(rig, k=6, noise=0.0, rng=3, dof="h", harmonics=5)
    run = Continuation.run

    def holey(self):
        br = run(self)
        for pt in br.points[1::2]:
            pt.floquet = None
        return br

    monkeypatch.setattr(Continuation, "run", holey)
    got = pseudo_data(rig, k=6, noise=0.0, rng=3, dof="h", harmonics=5)
    np.testing.assert_array_equal(got.stable, clean.stable)
    assert got.n_unstable == 3 and got.n_stable == 3


def test_branch_features_censor_and_first_passage():
    grid = np.linspace(0.001, 0.05, 6)
    res = {"V": np.array([18.0, 17.0, 16.0, 17.0]), "amp": np.array([0.0, 0.01, 0.02, 0.03]),
           "mu_max": np.array([1.0, 1.1, 0.9, 0.8]), "status": "v_max reached"}
    V, lm = branch_features(res, grid, v_cap=20.0)
    assert np.all(np.isfinite(V)) and np.all(V[grid > 0.03] >= 20.0)  # censored beyond the branch
    np.testing.assert_allclose(V[1], np.interp(grid[1], res["amp"], res["V"]))
    assert lm[-1] == pytest.approx(math.log(0.8))
    res["status"] = "failed"
    V2, _ = branch_features(res, grid, v_cap=20.0)
    assert np.isnan(V2[-1])  # failed runs are not censored
    # amplitude turning back: read on the first passage
    res2 = {"V": np.array([18.0, 16.0, 15.0, 14.0, 15.0]), "amp": np.array([0.0, 0.02, 0.015, 0.01, 0.04]),
            "mu_max": np.ones(5), "status": "amplitude reached"}
    V3, _ = branch_features(res2, np.array([0.01, 0.03]), v_cap=20.0)
    np.testing.assert_allclose(V3, [17.0, 15.5])


# ------------------------------------------------------------------------------------------ identification
@pytest.fixture(scope="module")
def pseudo_obs():
    return pseudo_data(get_model("rig-cfg1-lee"), k=8, noise=0.02, rng=1, dof="h", harmonics=5)


@pytest.fixture(scope="module")
def pidb_result(pseudo_obs, tmp_path_factory):
    """PIDB on pseudo data of rig-cfg1-lee (known Ka2, Ka3), default settings, wide prior."""
    store = tmp_path_factory.mktemp("pidb") / "runs.sqlite"
    ex = LocalExecutor(max_workers=2)
    seen = []
    try:
        ident = Identification("rig-cfg1-lee", "h", ("Ka2", "Ka3"), {"Ka2": (300.0, 1200.0), "Ka3": (1000.0, 9000.0)},
                               pseudo_obs, method="pidb", sigma=0.5, seed=2, store=store, executor=ex,
                               progress=lambda f, m: seen.append((f, m)))
        recs = list(ident.iterate())
    finally:
        ex.close()
    return ident, recs, seen, store


def test_pidb_on_pseudo_data_brackets_the_truth(pidb_result):
    ident, recs, seen, _ = pidb_result
    res = ident.result
    assert res.status == "completed"
    assert recs[-1].last and not any(r.last for r in recs[:-1])
    last = recs[-1]
    for j, name in enumerate(("Ka2", "Ka3")):
        assert last.ci95_low[j] < TRUTH[name] < last.ci95_high[j], (name, last.ci95_low[j], last.ci95_high[j])
    # the intervals are informative: narrower than half the prior box
    assert np.all(last.ci95_high - last.ci95_low < 0.5 * (np.array([900.0, 8000.0])))
    # PIDB: sigma_p^n is the surrogate std (at least sigma_p) until its 95 % bound falls below sigma_p
    for r in recs[:-1]:
        assert r.sigma_p == pytest.approx(max(r.surrogate_std, 0.5)) and r.surrogate_std_upper >= 0.5
    assert last.sigma_p == 0.5
    assert res.hbm_runs <= 300 and res.runs_made == res.hbm_runs
    # boxes shrink, runs are held from one iteration to the next
    if len(recs) > 1:
        assert np.all(recs[1].prior_upper - recs[1].prior_lower < recs[0].prior_upper - recs[0].prior_lower)
        assert recs[1].runs_held > 0
    assert any("HBM runs" in m for _, m in seen) and any("TMCMC" in m for _, m in seen)
    assert all(0.0 <= f <= 1.0 for f, _ in seen)


def test_records_carry_what_the_viewer_needs(pidb_result, pseudo_obs, tmp_path):
    ident, recs, _, _ = pidb_result
    g = ident.grid.size
    for r in recs:
        assert isinstance(r, IterationRecord)
        n, d = r.theta_train.shape
        assert d == 2 and r.is_new.shape == (n,) and r.is_new.dtype == bool
        assert int((~r.is_new).sum()) == r.runs_held
        assert r.theta_validation.shape[1] == 2
        assert np.all(r.theta_train >= r.prior_lower - 1e-9) and np.all(r.theta_train <= r.prior_upper + 1e-9)
        assert r.posterior.samples.shape[1] == 2 and r.mean.shape == r.std.shape == r.cov.shape == (2,)
        np.testing.assert_allclose(r.cov, r.std / np.abs(r.mean))
        assert set(r.bands) == {"amplitude", "mean", "aleatory_lo", "aleatory_hi", "polymorphic_lo",
                                "polymorphic_hi", "stability_probability"}
        b = r.bands
        assert all(np.shape(v) == (g,) for v in b.values())
        assert np.all(b["polymorphic_lo"] <= b["aleatory_lo"] + 1e-9) and np.all(b["aleatory_hi"] <= b["polymorphic_hi"] + 1e-9)
        assert np.all(b["aleatory_lo"] <= b["mean"] + 1e-9) and np.all(b["mean"] <= b["aleatory_hi"] + 1e-9)
        assert np.all((b["stability_probability"] >= 0) & (b["stability_probability"] <= 1))
        assert r.in_band.shape == (len(pseudo_obs),) and 0 <= r.fraction_in_band <= 1
        assert 0 < r.rrms < 1 and r.surrogate_std > 0 and r.wall_time_s > 0 and r.log_evidence is not None
        json.dumps(r.to_dict())
        row = r.to_row()
        for col in ("iteration", "runs_new", "runs_held", "accuracy", "surrogate_std", "sigma_p", "Ka2_mean",
                    "Ka2_cov", "Ka3_mean", "Ka3_cov"):
            assert col in row
    last = recs[-1]
    # the stability probability follows the data: unstable at the smallest amplitude, stable at the largest
    p = last.surrogate.probability_stable(last.mean[None], pseudo_obs.amplitude)[0]
    assert p[np.argmin(pseudo_obs.amplitude)] < 0.2 and p[np.argmax(pseudo_obs.amplitude)] > 0.8
    # save / load
    res = ident.result
    out = res.save(tmp_path / "out", full=True)
    for f in ("posterior.csv", "iterations.csv", "bands.csv", "summary.json"):
        assert (out / f).exists()
    s = json.loads((out / "summary.json").read_text())
    for key in ("method", "parameters", "log_evidence", "runs_made", "runs_reused", "iterations",
                "fraction_in_band", "wall_time_s"):
        assert key in s
    assert s["method"] == "pidb" and s["iterations"] == len(recs)
    assert set(s["parameters"]["Ka2"]) >= {"mean", "std", "cov", "ci95"} and len(s["parameters"]["Ka2"]["ci95"]) == 2
    lines = (out / "iterations.csv").read_text().splitlines()
    assert len(lines) == 1 + len(recs)
    assert (out / "bands.csv").read_text().splitlines()[0].startswith("amplitude,mean,aleatory_lo")
    back = IdentificationResult.load(out)
    assert len(back.records) == len(recs)
    np.testing.assert_allclose(back.records[-1].mean, last.mean)
    np.testing.assert_allclose(back.records[-1].bands["polymorphic_hi"], last.bands["polymorphic_hi"])


def test_sigma_sensitivity_widens_with_sigma(pidb_result):
    _, recs, _, _ = pidb_result
    sens = sigma_sensitivity(recs[-1], [0.3, 1.0, 3.0], n_samples=400, seed=1)
    w = sens.upper - sens.lower
    assert w.shape == (3, 2)
    assert np.all(w[0] < w[-1])
    assert np.all(sens.lower <= sens.mean) and np.all(sens.mean <= sens.upper)
    assert sens.to_rows()[0]["sigma_p"] == 0.3


def test_resume_from_store_recomputes_nothing_and_executors_agree(pseudo_obs, tmp_path):
    args = ("rig-cfg1-lee", "h", ("Ka2", "Ka3"), {"Ka2": (600.0, 900.0), "Ka3": (3500.0, 6500.0)}, pseudo_obs)
    store = tmp_path / "runs.sqlite"
    ex = LocalExecutor(max_workers=2)
    try:
        first = Identification(*args, method="idb", sigma=0.5, seed=5, store=store, executor=ex, n_iterations=2,
                               **TINY).run()
    finally:
        ex.close()
    # (a tiny budget: may end "not converged", issue #14)
    assert first.status in ("completed", "not converged") and first.runs_made > 0 and first.runs_reused == 0
    n_stored = RunStore(store).count()
    assert n_stored == first.hbm_runs
    again = Identification(*args, method="idb", sigma=0.5, seed=5, store=store, executor=SerialExecutor(),
                           n_iterations=2, **TINY).run()
    assert again.runs_made == 0 and again.runs_reused == first.hbm_runs
    assert RunStore(store).count() == n_stored
    assert len(again.records) == len(first.records) == 2
    assert [r.sigma_p for r in first.records] == [1.0, 0.5]  # IDB: (L + 1 - n) sigma_p
    for a, b in zip(first.records, again.records):
        np.testing.assert_array_equal(a.theta_train, b.theta_train)
        np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12)
        np.testing.assert_allclose(a.bands["mean"], b.bands["mean"], rtol=1e-12)


def test_cancel_keeps_finished_runs_and_records(pseudo_obs, tmp_path):
    store = tmp_path / "runs.sqlite"
    args = ("rig-cfg1-lee", "h", ("Ka2", "Ka3"), {"Ka2": (600.0, 900.0), "Ka3": (3500.0, 6500.0)}, pseudo_obs)
    holder = {"armed": True}

    def prog(frac, msg):
        if holder["armed"] and msg.startswith("iteration 2: HBM runs") and frac > 0:
            holder["armed"] = False
            holder["ident"].cancel()

    ident = Identification(*args, method="idb", sigma=0.5, seed=5, store=store, executor=SerialExecutor(),
                           progress=prog, n_iterations=3, **TINY)
    holder["ident"] = ident
    recs = list(ident.iterate())
    res = ident.result
    assert res.status == "cancelled" and len(recs) == 1 and len(res.records) == 1
    stored = RunStore(store).count()
    assert stored > recs[0].runs_new  # part of iteration 2 is stored
    # iterating again resumes: nothing stored is computed again
    resumed = ident.run()
    # (this tiny budget does not converge: "not converged" since issue #14)
    assert resumed.status in ("completed", "not converged") and len(resumed.records) == 3
    assert resumed.runs_reused >= stored and resumed.runs_made == resumed.hbm_runs - resumed.runs_reused
    np.testing.assert_array_equal(resumed.records[0].mean, recs[0].mean)


def test_bad_arguments_are_named(pseudo_obs):
    base = dict(model="rig-cfg1-lee", dof="h", params=("Ka2", "Ka3"), observations=pseudo_obs)
    with pytest.raises(ParameterError, match="no prior range"):
        Identification(prior={"Ka2": (0, 1)}, **base)
    with pytest.raises(ParameterError, match="method"):
        Identification(prior={"Ka2": (0, 1), "Ka3": (0, 1)}, method="xdb", **base)
    with pytest.raises(ParameterError, match="unknown identification setting"):
        Identification(prior={"Ka2": (0, 1), "Ka3": (0, 1)}, n_incremnet=3, **base)
    with pytest.raises(ParameterError, match="Kb9"):
        Identification(model="rig-cfg1-lee", dof="h", params=("Kb9",), prior={"Kb9": (0, 1)}, observations=pseudo_obs)
    with pytest.raises(ParameterError, match="lower < upper"):
        Identification(prior={"Ka2": (1, 0), "Ka3": (0, 1)}, **base)


# ------------------------------------------------------------------------------------------ selection, CLI
def test_select_models_ranks_candidates(pseudo_obs, tmp_path):
    sel = select_models("rig-cfg1-lee", pseudo_obs, dof="h", candidates=["ka2ka3", "ka3ka5"], sigma=0.5, seed=3,
                        executor=SerialExecutor(), store=tmp_path / "s.sqlite",
                        priors={"ka2ka3": {"Ka2": (500.0, 1000.0), "Ka3": (3000.0, 7000.0)}}, **TINY)
    names = [e["candidate"] for e in sel.entries]
    assert sorted(names) == ["ka2ka3", "ka3ka5"]
    lz = [e["log_evidence"] for e in sel.entries]
    assert lz == sorted(lz, reverse=True) and all(math.isfinite(v) for v in lz)
    # the data come from the quadratic-cubic model: it must win on evidence
    assert sel.by_evidence[0] == "ka2ka3"
    assert sel.entries[0]["log_bayes_factor_to_next"] > 1.0  # a clear winner: no note that the data cannot order them
    assert not any("cannot tell" in n for n in sel.notes)
    assert all(e["quality"] > 0 for e in sel.entries)
    out = sel.save(tmp_path / "sel")
    assert (out / "ranking.csv").read_text().splitlines()[0].startswith("rank_evidence,rank_quality,candidate")
    doc = json.loads((out / "ranking.json").read_text())
    assert doc["by_evidence"][0] == "ka2ka3" and (out / "ka3ka5" / "summary.json").exists()


def test_cli_identify_writes_the_four_files(pseudo_obs, tmp_path, capsys):
    from flutterlab.cli import main

    data = tmp_path / "obs.csv"
    pseudo_obs.to_csv(data)
    out = tmp_path / "out"
    argv = ["identify", "rig-cfg1-lee", "--data", str(data), "--dof", "h", "--params", "Ka2,Ka3",
            "--prior", "Ka2=600:900", "--prior", "Ka3=3500:6500", "--method", "sdb", "--sigma", "0.5",
            "--seed", "4", "--scheduler", "serial", "--store", str(tmp_path / "cli.sqlite"), "--out", str(out)]
    for k, v in TINY.items():
        argv += ["--setting", f"{k}={v}"]
    rc = main(argv)
    assert rc in (0, 3)  # 3: not converged (a tiny budget), issue #14
    s = json.loads((out / "summary.json").read_text())
    assert s["method"] == "sdb" and s["iterations"] == 1 and s["runs_made"] > 0
    assert {p.name for p in out.iterdir()} == {"posterior.csv", "posterior.nc", "iterations.csv", "bands.csv",
                                               "summary.json", "observations.csv"}
    err = capsys.readouterr().err
    assert "iteration 1" in err and "HBM runs" in err
    # a rerun that finishes "not converged" (a data width of 0.02 m/s, below any surrogate's std here) replaces an
    # earlier finished result: it went to out.cancelled as if it had been interrupted; the runs come from the store
    narrow = [("0.02" if a == "0.5" else a) for a in argv]
    assert main(narrow) == 3
    first = json.loads((out / "summary.json").read_text())
    assert first["status"] == "not converged" and first["runs_made"] == 0
    assert main(narrow) == 3
    again = json.loads((out / "summary.json").read_text())
    assert again["status"] == "not converged" and again["created"] >= first["created"]
    assert not (tmp_path / "out.cancelled").exists()
    capsys.readouterr()
    # bad input: exit status 2 with the line named
    bad = tmp_path / "bad.csv"
    bad.write_text("V,amplitude,stability\n15,x,stable\n")
    argv[argv.index("--data") + 1] = str(bad)
    assert main(argv) == 2
    assert "line 2" in capsys.readouterr().err
    argv[argv.index("--data") + 1] = str(data)
    assert main(argv + ["--setting", "n_incremnet=3"]) == 2
    assert "unknown setting 'n_incremnet'" in capsys.readouterr().err


def test_dask_executor_gives_the_same_identification(pseudo_obs, tmp_path):
    distributed = pytest.importorskip("distributed")
    from flutterlab.execution import get_executor

    args = ("rig-cfg1-lee", "h", ("Ka2", "Ka3"), {"Ka2": (600.0, 900.0), "Ka3": (3500.0, 6500.0)}, pseudo_obs)
    kw = dict(method="sdb", sigma=0.5, seed=11, **TINY)
    local = Identification(*args, executor=SerialExecutor(), **kw).run()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        dask = Identification(*args, executor=get_executor(client), store=tmp_path / "d.sqlite", **kw).run()
    assert dask.runs_made == local.runs_made > 0
    a, b = local.records[-1], dask.records[-1]
    np.testing.assert_array_equal(a.theta_train, b.theta_train)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12, err_msg=f"local {a.mean}, dask {b.mean}")
    np.testing.assert_allclose(a.ci95_high, b.ci95_high, rtol=1e-12)
    assert a.log_evidence == pytest.approx(b.log_evidence, rel=1e-12)


def test_a_box_that_truncates_the_posterior_is_not_reported_as_converged(tmp_path, capsys):
    """PIDB on the README's test budget with ``max_extensions=0`` (rig-cfg1 pseudo data, seed 5): its first iteration
    narrows the box to Ka2 [902, 1173], Ka3 [7182, 1e4], which excludes the truth (751.6, 5006.7); the second
    validates its surrogate inside that box and the posterior sits pressed into the box's low corner.  That must not
    read 'completed' (it did, exit 0, with 95 % intervals 4 posterior sd from an exact grid posterior's mean): the
    pressed edges are checked with max_extensions = 0 too, the status is 'not converged' (exit 3) and a warning names
    them.  Whatever the scheme does, a 'completed' result must hold the truth in its 95 % intervals here.  (Which low
    edge the posterior presses hardest depends on the data's draw: Ka2 with the pseudo data before 2026-12-25, Ka3 since
    pseudo_data leaves the refined fold's label out.)"""
    from flutterlab.cli import main

    data = tmp_path / "ps5.csv"
    assert main(["pseudo", "rig-cfg1", "--seed", "5", "--out", str(data)]) == 0
    out = tmp_path / "small5"
    rc = main(["identify", "rig-cfg1", "--data", str(data), "--dof", "h", "--params", "Ka2,Ka3", "--prior", "Ka2=0:1500",
               "--prior", "Ka3=0:10000", "--method", "pidb", "--sigma", "0.8061", "--seed", "5", "--scheduler", "serial",
               "--out", str(out), "--setting", "n_increment=4,n_validation=3,max_train=8,min_train=4,n_iterations=2,"
               "max_iterations=2,max_extensions=0,n_samples=200,n_band_samples=100"])
    summ = json.loads((out / "summary.json").read_text())
    truth = json.loads(data.with_suffix(".json").read_text())["truth"]
    held = all(p["ci95"][0] <= abs(truth[n]) <= p["ci95"][1] for n, p in summ["parameters"].items())
    assert summ["status"] != "completed" or held
    assert rc == 3 and summ["status"] == "not converged"
    assert any(w.startswith("BOX TRUNCATES THE POSTERIOR") and ("Ka2 low" in w or "Ka3 low" in w)
               for w in summ["warnings"])
    assert "BOX TRUNCATES" in capsys.readouterr().out


def test_select_says_when_the_evidence_cannot_order_two_candidates(pseudo_obs, tmp_path):
    """ka2ka3 and ka2neg are mirror images under the exact symmetry Ka2 -> -Ka2 (x -> -x maps every LCO onto the
    negated one): their evidences are equal up to sampling error, so the ranking between them is the order of
    --candidates.  The result must say that the data do not order them (log Bayes factor below 1 or within twice its
    error); a clear winner does not get that note (test_select_models_ranks_candidates)."""
    box = {"Ka2": (500.0, 1000.0), "Ka3": (3000.0, 7000.0)}
    sel = select_models("rig-cfg1-lee", pseudo_obs, dof="h", candidates=["ka2neg", "ka2ka3"], sigma=0.5, seed=3,
                        executor=SerialExecutor(), store=tmp_path / "s.sqlite",
                        priors={"ka2ka3": box, "ka2neg": {"Ka2": (-1000.0, -500.0), "Ka3": (3000.0, 7000.0)}}, **TINY)
    a, b = sel.entries
    lbf = a["log_evidence"] - b["log_evidence"]
    assert a["log_bayes_factor_to_next"] == pytest.approx(lbf)
    assert abs(lbf) < 1.0, lbf  # mirror images: the same evidence to sampling error
    assert any("cannot tell" in n for n in sel.notes) and "cannot tell" in a["note"]
    rows = sel.rows()
    assert "log_bayes_factor_to_next" in rows[0]


def test_a_parameter_the_data_barely_inform_is_said_so(tmp_path):
    """The two smallest-amplitude observations of the rig-cfg1 pseudo data (seed 1) cannot pin Ka3: its posterior is
    the prior U(0, 1e4) to within a few per cent (sd 2809 against 2887, measured), while |Ka2| is informed (sd 0.39
    of its prior's).  A completed result must say that Ka3's interval is the prior's, and nothing of the kind about
    Ka2."""
    from flutterlab.cli import main

    data = tmp_path / "ps1.csv"
    assert main(["pseudo", "rig-cfg1", "--seed", "1", "--out", str(data)]) == 0
    two = tmp_path / "two.csv"
    two.write_text("\n".join(data.read_text().splitlines()[:3]) + "\n")
    out = tmp_path / "two"
    rc = main(["identify", "rig-cfg1", "--data", str(two), "--dof", "h", "--params", "Ka2,Ka3", "--prior", "Ka2=0:1500",
               "--prior", "Ka3=0:10000", "--method", "pidb", "--sigma", "0.8122", "--seed", "1", "--scheduler", "serial",
               "--out", str(out)])
    summ = json.loads((out / "summary.json").read_text())
    assert rc in (0, 3)
    sd = summ["parameters"]["Ka3"]["std"]
    assert sd > 0.7 * 1e4 / math.sqrt(12)  # the premise: Ka3's posterior is nearly the prior's
    said = [w for w in summ["warnings"] if w.startswith("the data barely inform")]
    assert len(said) == 1 and "Ka3" in said[0] and "Ka2" not in said[0]
