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
