"""The command-line contract (issue #2): flutter, continue, simulate and their errors."""

import json

import pytest

from flutterlab.cli import main


def test_flutter_json(capsys):
    assert main(["flutter", "rig-cfg1-lee", "--v-min", "5", "--v-max", "40", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"flutter", "divergence"}
    assert out["flutter"][0]["V"] == pytest.approx(17.957, abs=1e-3)
    assert "omega" in out["flutter"][0]


def test_continue_writes_branch_and_summary(tmp_path, capsys):
    rc = main(["continue", "rig-cfg1-lee", "--harmonics", "5", "--stability", "hill", "--v-max", "20",
               "--max-points", "200", "--set", "Ka3=5007.38", "--out", str(tmp_path)])
    assert rc == 0
    header = (tmp_path / "branch.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["s", "V", "omega", "stable", "mu_max"]
    assert {"a1_alpha", "amp_alpha", "max_alpha", "min_alpha", "a1_h"} <= set(header)
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert summ["status"] == "v_max reached" and summ["harmonics"] == 5
    assert summ["folds"][0]["V"] == pytest.approx(14.685, abs=2e-3)
    assert "fold" in capsys.readouterr().out


def test_continue_from_the_second_onset(tmp_path, capsys):
    """``--hopf-index 1`` starts at the second flutter onset in the range: the TR9 whirl mode above beta_0.

    The onsets are the zero crossings of the eigenvalues' real parts of Q(V) (``flutter --json``, checked
    against an eigen-sweep in test_linear.py); the start point lies at 1e-3 of the amplitude scale from its
    Hopf point, so its speed and frequency agree with the onset's to 1e-3 relative.
    """
    assert main(["flutter", "tr9", "--v-min", "150", "--v-max", "350", "--json"]) == 0
    onsets = json.loads(capsys.readouterr().out)["flutter"]
    assert len(onsets) == 2 and onsets[1]["V"] - onsets[0]["V"] > 10.0
    rc = main(["continue", "tr9", "-H", "2", "--hopf-index", "1", "--v-min", "150", "--v-max", "350",
               "--max-points", "4", "--stability", "none", "--out", str(tmp_path / "b")])
    assert rc == 0
    summ = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summ["hopf"][0]["V"] == pytest.approx(onsets[1]["V"], rel=1e-6)
    first = (tmp_path / "b" / "branch.csv").read_text().splitlines()[1].split(",")
    assert float(first[1]) == pytest.approx(onsets[1]["V"], rel=1e-3)
    assert float(first[2]) == pytest.approx(onsets[1]["omega"], rel=1e-3)
    capsys.readouterr()
    # a third onset does not exist there: exit 2 naming the two it has; -1 is not an onset index
    for k, msg in (("2", "it has 2 there"), ("-1", "--hopf-index must be >= 0")):
        assert main(["continue", "tr9", "-H", "2", "--hopf-index", k, "--v-min", "150", "--v-max", "350",
                     "--out", str(tmp_path / f"x{k}")]) == 2
        assert msg in capsys.readouterr().err
        assert not (tmp_path / f"x{k}").exists()


def test_simulate(tmp_path, capsys):
    out = tmp_path / "th.csv"
    assert main(["simulate", "rig-cfg1-lee", "--speed", "16", "--t-end", "5", "--out", str(out)]) == 0
    assert out.exists() and "alpha" in capsys.readouterr().out


@pytest.mark.parametrize("argv,msg", [
    (["flutter", "no-such-model"], "unknown model"),
    (["continue", "rig-cfg1-lee", "-H", "3", "--set", "Ka3", "--out", "x"], "NAME=VALUE"),
    (["continue", "rig-cfg1-lee", "-H", "3", "--set", "Kz=1", "--out", "x"], "unknown parameter"),
    (["continue", "rig-cfg1-lee", "-H", "3", "--v-max", "12", "--out", "x"], "no flutter"),
    (["continue", "rig-cfg1-lee", "-H", "0", "--out", "x"], "harmonics"),
    (["simulate", "rig-cfg1-lee", "--speed", "nan"], "finite"),
])
def test_bad_input_exits_2_with_message(argv, msg, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert msg in capsys.readouterr().err


def test_convergence_json(capsys):
    assert main(["convergence", "rig-cfg1-lee", "--harmonics", "2,5,8", "--speeds", "16", "--v-max", "18.5", "--json"]) == 0
    t = json.loads(capsys.readouterr().out)["table"]
    assert t["H"] == [2, 5, 8]
    assert abs(t["fold_V"][-1] - 14.6854) < 1e-3 and abs(t["fold_dV"][0]) > abs(t["fold_dV"][1])


def test_continue_from_a_model_file(tmp_path):
    """A user's TOML model file (second-order form written from a preset) goes through the CLI."""
    from flutterlab import get_model
    from flutterlab.models import dumps_model

    path = tmp_path / "rig.toml"
    path.write_text(dumps_model(get_model("rig-cfg1-lee-2dof")))
    out = tmp_path / "out"
    assert main(["continue", str(path), "-H", "5", "--v-max", "25", "--out", str(out)]) == 0
    summ = json.loads((out / "summary.json").read_text())
    assert summ["n_points"] > 10 and summ["hopf"][0]["V"] > 0


def test_malformed_model_file_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("name = 'x'\ndofs = ['h']\n[first_order]\nQ = [[[0, 1]]]\nq_n = [1, 0]\n")
    assert main(["flutter", str(path)]) == 2
    assert "Q" in capsys.readouterr().err


# ------------------------------------------------------------------------------ pseudo (issue #5)
def _pseudo_files(tmp_path, name="obs"):
    return tmp_path / f"{name}.csv", tmp_path / f"{name}.json"


def test_pseudo_writes_observations_that_identify_reads_back(tmp_path, capsys):
    import numpy as np

    from flutterlab import get_model
    from flutterlab.identify import pseudo_data, read_observations

    csv, side = _pseudo_files(tmp_path)
    argv = ["pseudo", "rig-cfg1-lee", "--out", str(csv), "--k", "6", "--seed", "3", "--noise", "0.05"]
    assert main(argv) == 0
    assert "wrote" in capsys.readouterr().out
    obs = read_observations(csv, dof="h")
    doc = json.loads(side.read_text())
    # the CSV round-trips exactly, and holds what the library function gives for the same arguments
    np.testing.assert_array_equal(obs.V, doc["observations"]["V"])
    np.testing.assert_array_equal(obs.amplitude, doc["observations"]["amplitude"])
    assert obs.stable.tolist() == doc["observations"]["stable"]
    ref = pseudo_data(get_model("rig-cfg1-lee"), k=6, noise=0.05, rng=3, dof="h", harmonics=5)
    np.testing.assert_array_equal(obs.V, ref.V)
    np.testing.assert_array_equal(obs.amplitude, ref.amplitude)
    np.testing.assert_array_equal(obs.stable, ref.stable)
    assert len(obs) == 6 and 0 < obs.n_stable < 6
    # sidecar: truth, settings, noise-free values (5 % noise: within 25 % of them)
    assert doc["truth"] == get_model("rig-cfg1-lee").nonlinear_parameters
    assert doc["dof"] == "h" and doc["settings"]["seed"] == 3 and doc["settings"]["noise"] == 0.05
    assert np.all(np.abs(obs.V / np.array(doc["noise_free"]["V_true"]) - 1) < 0.25)
    assert np.all(np.abs(obs.amplitude / np.array(doc["noise_free"]["amplitude_true"]) - 1) < 0.25)
    # seeded: the same seed gives the same file, another seed another one
    again, _ = _pseudo_files(tmp_path, "again")
    assert main(argv[:3] + [str(again)] + argv[4:]) == 0
    assert again.read_text() == csv.read_text()
    other, _ = _pseudo_files(tmp_path, "other")
    assert main(["pseudo", "rig-cfg1-lee", "--out", str(other), "--k", "6", "--seed", "4"]) == 0
    assert other.read_text() != csv.read_text()
    # identify --data reads the file (a tiny SDB on one local worker)
    out = tmp_path / "id"
    ident = ["identify", "rig-cfg1-lee", "--data", str(csv), "--dof", "h", "--params", "Ka2,Ka3",
             "--prior", "Ka2=600:900", "--prior", "Ka3=3500:6500", "--method", "sdb", "--sigma", "0.5",
             "--seed", "4", "--workers", "1", "--store", str(tmp_path / "runs.sqlite"), "--out", str(out)]
    for k, v in dict(n_increment=6, n_validation=4, max_train=12, min_train=6, n_samples=200,
                     n_band_samples=100).items():
        ident += ["--setting", f"{k}={v}"]
    capsys.readouterr()
    assert main(ident) in (0, 3)  # 3: finished but not converged (this tiny budget), issue #14
    s = json.loads((out / "summary.json").read_text())
    assert s["n_observations"] == 6 and s["runs_made"] > 0 and s["dof"] == "h"
    # --workers is checked
    assert main(ident + ["--workers", "0"]) == 2
    assert "--workers must be a positive integer" in capsys.readouterr().err
    assert main(ident + ["--scheduler", "serial"]) == 2
    assert "--workers" in capsys.readouterr().err


@pytest.mark.parametrize("extra,msg", [
    (["rig-cfg1-lee", "--dataset", "1"], "--dataset applies to the tr9 model only"),
    (["tr9", "--dataset", "3"], "--dataset must be 1"),
    (["tr9", "--set", "Ka3=1"], "Kb2 and Kb3 only"),
    (["tr9", "--dof", "h"], "--dof 'h'"),
    (["tr9", "--dataset", "2", "--dof", "beta_1C"], "dataset 2 observes 'tip_deflection'"),
    (["rig-cfg1-lee", "--noise", "-0.1"], "--noise"),
    (["rig-cfg1-lee", "--k", "0"], "--k"),
    (["rig-cfg1-lee", "--k", "1"], "--k must be an integer >= 2"),
    (["rig-cfg1-lee", "--harmonics", "0"], "--harmonics"),
    (["rig-cfg1-lee", "--dof", "zz"], "no DoF 'zz'"),
    (["rig-cfg1-lee", "--set", "Kz=1"], "unknown parameter"),
    (["rig-cfg1-lee", "--set", "Ka3"], "NAME=VALUE"),
    (["no-such-model"], "unknown model"),
])
def test_pseudo_bad_input_exits_2_and_writes_nothing(extra, msg, tmp_path, capsys):
    csv, side = _pseudo_files(tmp_path)
    assert main(["pseudo", *extra, "--out", str(csv)]) == 2
    assert msg in capsys.readouterr().err
    assert not csv.exists() and not side.exists()


def test_pseudo_refuses_a_json_output_path(tmp_path, capsys):
    assert main(["pseudo", "rig-cfg1-lee", "--out", str(tmp_path / "obs.json")]) == 2
    assert "CSV" in capsys.readouterr().err


@pytest.mark.slow
def test_pseudo_tr9_dataset_2_tip_deflection(tmp_path):
    """TR9 dataset 2 (wing-tip deflection) at H = 5, 4 points: the CLI gives tr9_pseudo_data's points."""
    import numpy as np

    from flutterlab.identify import read_observations
    from flutterlab.identify import tr9_pseudo_data

    csv, side = _pseudo_files(tmp_path)
    assert main(["pseudo", "tr9", "--dof", "tip_deflection", "--k", "4", "--harmonics", "5", "--seed", "2",
                 "--out", str(csv)]) == 0
    doc = json.loads(side.read_text())
    assert doc["truth"] == {"Kb2": -20.04, "Kb3": 379.0}
    assert doc["dof"] == "tip_deflection" and doc["settings"]["dataset"] == 2 and doc["settings"]["harmonics"] == 5
    obs = read_observations(csv, dof="tip_deflection")
    ref = tr9_pseudo_data(2, rng=2, k=4, harmonics=5)
    np.testing.assert_array_equal(obs.V, ref.V)
    np.testing.assert_array_equal(obs.amplitude, ref.amplitude)
    np.testing.assert_array_equal(obs.stable, ref.stable)
    np.testing.assert_allclose(doc["noise_free"]["V_true"], ref.V_true)
    s = np.array(doc["noise_free"]["s"])
    assert np.all((s > 0) & (s < 1)) and np.all(np.diff(s) > 0)
    assert np.all((obs.V > 150) & (obs.V < 400))
