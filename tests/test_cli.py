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
