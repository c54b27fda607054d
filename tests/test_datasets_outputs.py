"""Shipped data (flutterlab.datasets), plain CSV outputs with provenance in their JSON, and the
progress convention (tqdm on a terminal, at most one line per 10 % of a stage off it)."""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import numpy as np
import pytest

import flutterlab
from flutterlab import datasets
from flutterlab.cli import main
from flutterlab.errors import ParameterError
from flutterlab.progress import Progress

SRC = Path(flutterlab.__file__).resolve().parent


def test_bristol_data_ships_with_its_licence_and_source():
    obs = datasets.bristol_cbc(config=1)
    # the thesis' 8 points of configuration 1 (SOURCE note: cfg 1 drops the unstable point at 15.8 m/s)
    assert len(obs) == 8 and obs.n_stable == 4 and 15.8 not in obs.V.tolist()
    assert obs.V.tolist() == [14.9, 15.7, 16.5, 17.2, 14.9, 15.6, 16.5, 17.3]
    assert obs.amplitude[0] == 0.0158303 and np.isnan(obs.frequency_hz[-1]) and obs.frequency_hz[0] == 2.45
    assert len(datasets.bristol_cbc(2)) == 11 and len(datasets.load("bristol-cfg1-all")) == 9
    assert datasets.bristol_cbc(1, dof="alpha").amplitude[0] == 0.037442
    with pytest.raises(ParameterError, match="no amplitudes of DoF 'alpha'"):
        datasets.bristol_cbc(2, dof="alpha")
    with pytest.raises(ParameterError, match="unknown dataset"):
        datasets.get_dataset("bristol-cfg3")
    assert "MIT License" in datasets.licence() and "K.H. Lee" in datasets.licence()
    assert "heave_amp_m" in datasets.source() and "System_ID_flutter" in datasets.source()
    assert SRC in datasets.dataset_path().resolve().parents


def test_light_reader_agrees_with_the_checked_one():
    for name in datasets.list_datasets():
        for dof in ("h", "alpha"):
            pts = datasets.points(name, dof)
            if dof not in datasets.get_dataset(name).dofs:
                assert pts is None
                continue
            obs = datasets.load(name, dof)
            assert pts["V"] == obs.V.tolist() and pts["amplitude"] == obs.amplitude.tolist()
            assert pts["stable"] == obs.stable.tolist()


def test_no_machine_path_in_the_package():
    bad = [str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if "/work/" in p.read_text(encoding="utf-8")]
    assert not bad, f"machine paths in {bad}"


def test_cli_data_accepts_a_dataset_name():
    from flutterlab.identify.cli import _observations

    ns = argparse.Namespace(data="bristol-cfg2", dof="h", columns=[], where=[])
    obs = _observations(ns)
    assert len(obs) == 11 and obs.source == "dataset bristol-cfg2"
    ns = argparse.Namespace(data="bristol-cfg1", dof="h", columns=[], where=["stability=stable"])
    assert len(_observations(ns)) == 4


def test_outputs_are_plain_csv_with_provenance(tmp_path):
    pd = pytest.importorskip("pandas")
    th = tmp_path / "th.csv"
    assert main(["simulate", "rig-cfg1-lee", "--speed", "16", "--t-end", "1.0", "--dt", "0.01", "--out", str(th)]) == 0
    df = pd.read_csv(th)
    assert list(df.columns) == ["t", "h_dot", "alpha_dot", "w_dot", "h", "alpha", "w"] and len(df) == 101
    assert np.allclose(np.diff(df["t"]), 0.01, rtol=0, atol=1e-12)  # a uniform step, the last sample at 1.0 s
    assert np.loadtxt(th, delimiter=",", skiprows=1).shape == (101, 7)
    side = json.loads(th.with_suffix(".json").read_text())
    assert side["V"] == 16.0 and side["dt"] == pytest.approx(0.01) and side["units"]["alpha"] == "rad"
    for doc in (side,):
        assert doc["flutterlab_version"] == flutterlab.__version__ and doc["command"].startswith("flutterlab simulate")
        assert doc["created"].endswith("+00:00")
    assert main(["convergence", "rig-cfg1-lee", "--harmonics", "1,3", "--speeds", "16", "--v-max", "18.5",
                 "--out", str(tmp_path / "conv")]) == 0
    cv = pd.read_csv(tmp_path / "conv" / "convergence.csv")
    assert list(cv.columns)[:4] == ["H", "fold_V_m_s", "fold_dV_m_s", "wall_time_s"]
    assert "amp_alpha_rad_at_16_m_s_lco1" in cv.columns and cv["H"].tolist() == [1, 3]
    summ = json.loads((tmp_path / "conv" / "summary.json").read_text())
    assert summ["columns"]["fold_V_m_s"] == "m/s" and summ["command"].startswith("flutterlab convergence")
    assert main(["continue", "rig-cfg1-lee", "-H", "2", "--v-max", "18.5", "--max-points", "20",
                 "--out", str(tmp_path / "b")]) == 0
    summ = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert {"flutterlab_version", "command", "created"} <= set(summ)
    assert pd.read_csv(tmp_path / "b" / "branch.csv").shape[0] == summ["n_points"]


def test_progress_off_a_terminal_at_most_one_line_per_ten_percent():
    buf = io.StringIO()
    prog = Progress("job", stream=buf, tty=False)
    for it in (1, 2):
        for batch in range(7):  # several batches of one stage restart from 0
            for i in range(51):
                prog(i / 50, f"iteration {it}: HBM runs {i}/50")
        for i in range(300):
            prog(i / 299, f"iteration {it}: TMCMC: stage {i}")
    lines = buf.getvalue().splitlines()
    assert len(lines) == prog.lines <= 2 * 2 * 11
    assert lines[1].startswith("job: 10 % (") and "left): iteration 1: HBM runs 5/50" in lines[1]


def test_progress_on_a_terminal_draws_a_tqdm_bar():
    buf = io.StringIO()
    with Progress("continuation", stream=buf, tty=True) as prog:
        for i in range(11):
            prog(i / 10, f"{i} points")
    text = buf.getvalue()
    assert "continuation: 100%|" in text and "%/s" in text and "10 points" in text


def test_continuation_reports_fraction_and_message():
    from flutterlab.continuation import Continuation

    seen = []
    Continuation(flutterlab.get_model("rig-cfg1-lee"), 2, "none", v_max=18.5, max_points=30,
                 progress=lambda f, m: seen.append((f, m))).run()
    fr = [f for f, _ in seen]
    assert all(0 <= f <= 1 for f in fr) and fr[-1] == 1.0 and "points" in seen[0][1]
