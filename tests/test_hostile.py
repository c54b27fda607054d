"""Hostile input (issue #9): each probe of the issue, its exit status and its one-line message.

Every probe ends within seconds (limits are checked before any work starts), with exit 2 for bad
input or 1 for a failed computation (README), a single line on stderr and no traceback.  The
faults during a run (signals, dead workers, Dask) are in ``test_hostile_faults.py``; the page
(escaping, websocket origins, signed sessions) in ``test_hostile_browser.py``.
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from flutterlab import limits
from flutterlab.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = (ROOT / "assets" / "example_model.toml").read_text()
DATA = ROOT / "tests" / "data"


def one_line_error(capsys, code_expected, rc, *needles):
    """The command's stderr is one line (plus progress lines) naming the problem; no traceback."""
    err = capsys.readouterr().err
    assert rc == code_expected, err
    assert "Traceback" not in err
    last = [ln for ln in err.strip().splitlines() if ln.startswith("flutterlab ")]
    assert len(last) == 1, err
    for n in needles:
        assert n in last[0], last[0]
    return last[0]


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def obs_csv(tmp_path):
    return write(tmp_path, "obs.csv", "V,amplitude,stability\n15.7,0.0059,unstable\n16.2,0.0100,unstable\n"
                                      "17.8,0.0232,stable\n16.0,0.0269,stable\n")


def identify_argv(data, out, *extra):
    return ["identify", "rig-cfg1-lee", "--data", str(data), "--dof", "h", "--params", "Ka2,Ka3",
            "--prior", "Ka2=600:900", "--prior", "Ka3=3500:6500", "--method", "sdb", "--scheduler", "serial",
            "--out", str(out), "--setting", "max_train=12", "--setting", "n_increment=6", *map(str, extra)]


# ------------------------------------------------------------------ bounded cost
@pytest.mark.parametrize("power", ["1000000", "1000000000"])
def test_huge_polynomial_power_is_refused_at_once(tmp_path, capsys, power):
    """A 714-byte file with x^(10^6) pinned a core; x^(10^9) asked for 22 GiB."""
    p = write(tmp_path, "m.toml", EXAMPLE.replace("powers = [2, 3]", f"powers = [2, {power}]"))
    rc = main(["continue", str(p), "-H", "5", "--out", str(tmp_path / "o")])
    one_line_error(capsys, 2, rc, "polynomial_degree = 25", "--limit", power)
    assert not (tmp_path / "o").exists()


def test_polynomial_power_limit_can_be_raised(tmp_path, capsys):
    p = write(tmp_path, "m.toml", EXAMPLE.replace("powers = [2, 3]", "powers = [2, 30]"))
    rc = main(["flutter", str(p), "--v-max", "40"])
    one_line_error(capsys, 2, rc, "polynomial_degree")
    assert main(["flutter", str(p), "--v-max", "40", "--limit", "polynomial_degree=30"]) == 0
    assert main(["flutter", str(p), "--v-max", "40", "--allow-large"]) == 0
    assert "flutter" in capsys.readouterr().out
    assert limits.active() == limits.CLI  # a command's limits end with it


def test_dof_limit_names_the_limit_and_how_to_raise_it(capsys):
    rc = main(["flutter", "rig-cfg1-lee", "--limit", "dofs=1"])
    one_line_error(capsys, 2, rc, "number of DoFs = 3", "dofs = 1", "--limit dofs=VALUE")


def test_check_system_limits_dofs_and_hbm_size():
    class Big:
        name, n_dof, nonlinearities, polynomial_degree = "big", 401, (), 3

    with pytest.raises(limits.LimitError, match="dofs = 400"):
        limits.check_system(Big())
    Big.n_dof = 200
    limits.check_system(Big(), harmonics=20)  # 200 DoFs are legitimate (a reduced model)
    with pytest.raises(limits.LimitError, match="hbm_unknowns"):
        limits.check_system(Big(), harmonics=40)  # (2H+1) N = 16200 unknowns: a 2 GB Newton matrix
    with pytest.raises(limits.LimitError, match="the app's limits are fixed"):
        limits.check_system(Big(), harmonics=12, limits=limits.APP, how=limits.APP_HOW)
    with limits.override(hbm_unknowns=20000):
        limits.check_system(Big(), harmonics=40)
    assert limits.active() == limits.CLI


@pytest.mark.parametrize("argv,needles", [
    (["continue", "rig-cfg1-lee", "-H", "500", "--out", "o"], ["harmonics H = 500", "harmonics = 100"]),
    (["continue", "rig-cfg1-lee", "-H", "5", "--n-time", "100000", "--out", "o"], ["time_samples"]),
    (["continue", "rig-cfg1-lee", "-H", "5", "--v-max", "1e12", "--out", "o"], ["speed = 2000 m/s"]),
    (["continue", "rig-cfg1-lee", "-H", "5", "--max-points", "10000000", "--out", "o"], ["continuation_points"]),
    (["flutter", "rig-cfg1-lee", "--v-max", "1e12"], ["v_max = 1e+12 m/s", "speed"]),
    (["flutter", "rig-cfg1-lee", "--v-max", "100", "--limit", "speed_steps=1000"], ["speed_steps = 1000"]),
    (["convergence", "rig-cfg1-lee", "--harmonics", "1,2,300"], ["harmonics H = 300"]),
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--t-end", "1e9"], ["simulation_samples", "--t-end 1e+09 s"]),
    (["simulate", "rig-cfg1-lee", "--speed", "1e12"], ["--speed = 1e+12 m/s"]),
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--dt", "1e-9"], ["--dt 1e-09 s: output samples", "simulation_samples"]),
    # a huge initial state makes the cubic spring's frequency (and so the default output step) absurd: 12.9 PiB asked
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--initial", "1e10"], ["Jacobian at X0", "simulation_samples"]),
    (["plot", "o", "--width", "100000000"], ["--width must be 400-8000 px"]),
    (["pseudo", "rig-cfg1-lee", "--out", "p.csv", "--k", "1000000"], ["observations"]),
])
def test_size_limits_before_any_work(argv, needles, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(argv)
    one_line_error(capsys, 2, rc, *needles)
    assert not (tmp_path / "o").exists()


def test_observation_at_a_huge_speed_is_refused(tmp_path, capsys, obs_csv):
    """One observation at V = 1e12 m/s asked for 437 TiB (the linear scan up to 3 V)."""
    bad = write(tmp_path, "bad.csv", obs_csv.read_text() + "1e12,0.01,stable\n")
    rc = main(identify_argv(bad, tmp_path / "id"))
    one_line_error(capsys, 2, rc, "largest speed V = 1e+12 m/s", "speed = 2000 m/s")
    assert not (tmp_path / "id").exists()


def test_too_many_observations_are_refused(tmp_path, capsys):
    rows = "".join(f"{10 + i * 1e-4},0.01,stable\n" for i in range(10001))
    bad = write(tmp_path, "many.csv", "V,amplitude,stability\n" + rows)
    rc = main(identify_argv(bad, tmp_path / "id"))
    one_line_error(capsys, 2, rc, "observations = 10001")


def test_limit_option_is_checked(capsys):
    one_line_error(capsys, 2, main(["models", "--limit", "nonsense=3"]), "unknown limit 'nonsense'")
    one_line_error(capsys, 2, main(["models", "--limit", "dofs=-1"]), "must be positive")


def test_limits_are_documented():
    doc = limits.__doc__
    for name, lim in limits.LIMITS.items():
        assert name in doc and lim.why and lim.app <= lim.cli


# --------------------------------------------------------------- no result lost
def test_out_is_checked_before_any_computation(tmp_path, capsys, obs_csv):
    f = write(tmp_path, "afile", "keep me")
    rc = main(identify_argv(obs_csv, f))
    one_line_error(capsys, 2, rc, "is a file, expected a folder")
    rc = main(identify_argv(obs_csv, f / "sub"))
    one_line_error(capsys, 2, rc, "is a file, so the folder cannot be created under it")
    rc = main(["continue", "rig-cfg1-lee", "-H", "3", "--out", str(f)])
    one_line_error(capsys, 2, rc, "is a file")
    rc = main(["simulate", "rig-cfg1-lee", "--speed", "16", "--t-end", "1", "--out", str(tmp_path)])
    one_line_error(capsys, 2, rc, "is a folder")
    assert f.read_text() == "keep me"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root may write into read-only folders")
def test_out_in_a_read_only_folder(tmp_path, capsys, obs_csv):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc = main(identify_argv(obs_csv, ro / "id"))
        one_line_error(capsys, 2, rc, "is not writable")
    finally:
        ro.chmod(0o700)


def test_check_out_dir_refuses_read_only_folders(tmp_path, monkeypatch):
    """The access check itself (root passes ``os.access``; simulate a user who cannot write)."""
    from flutterlab.errors import ParameterError
    from flutterlab.identify import cli as icli

    monkeypatch.setattr(icli.os if hasattr(icli, "os") else os, "access", lambda p, m: False)
    with pytest.raises(ParameterError, match="not writable"):
        icli.check_out_dir(tmp_path / "new")


def test_save_atomic_never_leaves_a_half_written_folder(tmp_path):
    from flutterlab.identify.cli import save_atomic

    out = tmp_path / "res"
    save_atomic(lambda d: (d / "summary.json").write_text(json.dumps({"status": "completed"})), out)
    good = (out / "summary.json").read_text()

    def broken(d):
        (d / "summary.json").write_text("{")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError):
        save_atomic(broken, out)
    assert (out / "summary.json").read_text() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # no temporary folder left
    # a cancelled run does not replace a completed one
    got = save_atomic(lambda d: (d / "summary.json").write_text('{"status": "cancelled"}'), out, cancelled=True)
    assert got.name == "res.cancelled" and (out / "summary.json").read_text() == good


def test_out_folder_with_other_files_is_refused_not_deleted(tmp_path, capsys, monkeypatch, obs_csv):
    """A result replaces its --out folder whole: a folder of the user's own files is refused before any work
    (it used to be deleted), the current folder too; an earlier result is replaced."""
    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "mine"
    (mine / "sub").mkdir(parents=True)
    (mine / "notes.txt").write_text("important")
    for argv in (["continue", "rig-cfg1-lee", "-H", "3", "--max-points", "5", "--out", str(mine)],
                 identify_argv(obs_csv, mine)):
        one_line_error(capsys, 2, main(argv), "is a folder with other files (notes.txt, sub)", "new or empty folder")
    assert (mine / "notes.txt").read_text() == "important" and (mine / "sub").is_dir()
    one_line_error(capsys, 2, main(["continue", "rig-cfg1-lee", "-H", "3", "--out", "."]), "is the current folder")
    one_line_error(capsys, 2, main(["continue", "rig-cfg1-lee", "-H", "3", "--out", ""]), "empty folder name")
    if Path("/proc/self").is_dir():  # os.access says writable as root; creating a folder there fails
        one_line_error(capsys, 2, main(["continue", "rig-cfg1-lee", "-H", "3", "--out", "/proc/flutterlab-x"]),
                       "cannot create a folder in /proc")
    res = tmp_path / "res"
    for _ in range(2):  # a result is replaced by the next one; what the user put into it stays
        assert main(["continue", "rig-cfg1-lee", "-H", "3", "--max-points", "5", "--out", str(res)]) == 0
        (res / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert sorted(p.name for p in res.iterdir()) == ["branch.csv", "branch.npz", "notes.txt", "summary.json"]


def test_restart_from_another_model_is_refused_and_other_parameters_are_said(tmp_path, capsys):
    src = tmp_path / "b"
    assert main(["continue", "rig-cfg1-lee", "-H", "3", "--set", "Ka3=5000", "--v-max", "19", "--out", str(src)]) == 0
    capsys.readouterr()
    rc = main(["continue", "rig-cfg2", "-H", "3", "--restart", str(src), "--label", "LP1", "--out", str(tmp_path / "o")])
    one_line_error(capsys, 2, rc, "the saved branch is of model 'rig-cfg1-lee', not 'rig-cfg2'")
    rc = main(["continue", "rig-cfg1-lee", "-H", "3", "--restart", str(src), "--label", "LP1", "--max-points", "5",
               "--out", str(tmp_path / "o")])
    assert rc == 0
    assert "restarted from LP1 of a branch at Ka3 = 5000 (here Ka3 = 5007.38)" in capsys.readouterr().out


@pytest.mark.parametrize("damage", ["truncated", "garbage", "pickle"])
def test_damaged_branch_files_are_messages(damage, tmp_path, capsys):
    """A damaged branch.npz is bad input (exit 2) named as such, not a failed computation (BadZipFile, exit 1)."""
    src = tmp_path / "b"
    assert main(["continue", "rig-cfg1-lee", "-H", "3", "--max-points", "5", "--out", str(src)]) == 0
    capsys.readouterr()
    f = src / "branch.npz"
    if damage == "truncated":
        f.write_bytes(f.read_bytes()[:200])
    elif damage == "garbage":
        f.write_bytes(os.urandom(2000))
    else:
        np = pytest.importorskip("numpy")
        np.savez(f, V=np.array([object()], dtype=object))
    for argv in (["plot", str(src)], ["continue", "rig-cfg1-lee", "-H", "3", "--restart", str(src), "--label", "HB1",
                                      "--out", str(tmp_path / "o")]):
        one_line_error(capsys, 2, main(argv), "branch.npz is damaged or not a flutterlab branch file")


def test_save_atomic_keeps_every_finished_result_and_the_users_entries(tmp_path):
    """A cancelled run never replaces a finished result of any command (a ranking.json alone, a flutter summary
    without status, out.1); replacing an earlier result carries over what flutterlab did not write."""
    from flutterlab.outputs import save_atomic

    def cancelled(d):
        (d / "summary.json").write_text('{"status": "cancelled"}')

    sel = tmp_path / "sel"
    sel.mkdir()
    (sel / "ranking.json").write_text("{}")
    assert save_atomic(cancelled, sel, cancelled=True).name == "sel.cancelled" and (sel / "ranking.json").exists()
    fl = tmp_path / "fl"
    fl.mkdir()
    (fl / "summary.json").write_text('{"model": "rig"}')  # flutter: no status
    assert save_atomic(cancelled, fl, cancelled=True).name == "fl.cancelled"
    u = tmp_path / "u"
    u.mkdir()
    (u / "notes.txt").write_text("mine")
    done = save_atomic(lambda d: (d / "summary.json").write_text('{"status": "completed"}'), u)
    assert done.name == "u.1"
    assert save_atomic(cancelled, u, cancelled=True).name == "u.2"  # u.1 (finished) kept
    assert '"completed"' in (tmp_path / "u.1" / "summary.json").read_text()
    res = tmp_path / "res"
    res.mkdir()
    (res / "summary.json").write_text('{"status": "completed"}')
    (res / "figure.png").write_text("old figure")
    (res / "notes.txt").write_text("mine")
    (res / "onset").mkdir()
    (res / "runs.sqlite").write_text("store")
    save_atomic(lambda d: (d / "summary.json").write_text('{"status": "completed", "new": 1}'), res)
    assert sorted(p.name for p in res.iterdir()) == ["notes.txt", "onset", "runs.sqlite", "summary.json"]
    assert '"new"' in (res / "summary.json").read_text()  # flutterlab's own files replaced, stale figure gone
    hidden = tmp_path / "h"
    hidden.mkdir()
    (hidden / ".gitkeep").write_text("")
    assert save_atomic(lambda d: (d / "summary.json").write_text("{}"), hidden) == hidden
    assert (hidden / ".gitkeep").exists()


def test_save_atomic_never_replaces_a_folder_that_is_not_a_result(tmp_path):
    """Files that appear in --out during the run (after check_out_dir) are kept: the result goes beside them."""
    from flutterlab.outputs import save_atomic

    out = tmp_path / "res"
    out.mkdir()
    (out / "notes.txt").write_text("important")
    got = save_atomic(lambda d: (d / "summary.json").write_text('{"status": "completed"}'), out)
    assert got.name == "res.1" and (out / "notes.txt").read_text() == "important"


@pytest.mark.parametrize("setting,needles", [
    ("n_samples=100000000", ["setting n_samples = 100000000", "posterior_samples"]),
    ("n_band_samples=1e9", ["setting n_band_samples", "posterior_samples"]),
    ("max_train=1e7", ["setting max_train", "training_runs"]),
    ("max_points=1e9", ["setting max_points", "continuation_points"]),
    ("n_samples=abc", ["--setting n_samples: expected an integer, got 'abc'"]),
    ("n_samples=2.5", ["--setting n_samples: expected an integer"]),
    ("accuracy=nan", ["setting 'accuracy' must be a finite number > 0"]),
    ("stability_floor=2", ["setting 'stability_floor' must be a finite number >= 0 and <= 1"]),
    ("mirror=maybe", ["--setting mirror: expected true or false"]),
    ("amplitude_range=0.05:0.01", ["setting 'amplitude_range' must be LOW:HIGH"]),
    ("sampler_options=x", ["--setting sampler_options: is a mapping"]),
    ("n_increment=none", ["--setting n_increment: needs a value"]),
])
def test_identification_settings_are_typed_and_bounded_before_any_work(setting, needles, tmp_path, capsys, obs_csv):
    """--setting values: their type, range and cost (a population of 1e8 filled the machine's 24 GB) are checked
    before any run."""
    rc = main(identify_argv(obs_csv, tmp_path / "id") + ["--setting", setting])
    one_line_error(capsys, 2, rc, *needles)
    assert not (tmp_path / "id").exists()


def test_identification_settings_in_the_library():
    from flutterlab.errors import ParameterError
    from flutterlab.identify.settings import IdentificationSettings

    IdentificationSettings.from_kwargs(n_samples=1000, nu=float("inf"), accuracy=0.01, mirror=False)
    st = IdentificationSettings.from_kwargs(max_points=150.0, calibrate_std=1, amplitude_range=np.array([0.01, 0.05]),
                                            max_runs=10 ** 7)  # library spellings that worked before; a cap
    assert st.max_points == 150 and st.calibrate_std is True and st.amplitude_range == (0.01, 0.05)
    with pytest.raises(ParameterError, match="n_samples"):
        IdentificationSettings.from_kwargs(n_samples=1e12)  # a float is no integer
    with pytest.raises(limits.LimitError, match="posterior_samples"):
        IdentificationSettings.from_kwargs(n_samples=10 ** 8)
    with limits.override(posterior_samples=1e9):
        IdentificationSettings.from_kwargs(n_samples=10 ** 8)


# ------------------------------------------------------- tracebacks -> messages
@pytest.mark.parametrize("probe", ["data-dir", "store-dir", "store-not-sqlite", "bogus-scheduler"])
def test_identify_path_and_scheduler_probes(probe, tmp_path, capsys, obs_csv):
    extra, data, needles = [], obs_csv, []
    if probe == "data-dir":
        data, needles = tmp_path, ["--data", "is a folder"]
    elif probe == "store-dir":
        (tmp_path / "st").mkdir()
        extra, needles = ["--store", tmp_path / "st"], ["--store", "is a folder"]
    elif probe == "store-not-sqlite":
        extra, needles = ["--store", write(tmp_path, "st.sqlite", "not a database " * 100)], ["not a flutterlab run store"]
    else:
        argv = identify_argv(obs_csv, tmp_path / "id")
        argv[argv.index("serial")] = "bogus"
        one_line_error(capsys, 2, main(argv), "'bogus'", "tcp://host:port")
        return
    rc = main(identify_argv(data, tmp_path / "id", *extra))
    one_line_error(capsys, 2, rc, *needles)


@pytest.mark.parametrize("argv,needles", [
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--x0", "a,b"], ["--x0 expects comma-separated numbers"]),
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--x0", "1,2"], ["--x0 needs 6 values"]),
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--dof", "zeta"], ["--dof 'zeta'", "h, alpha"]),
    (["convergence", "rig-cfg1-lee", "--harmonics", "a,b"], ["--harmonics expects comma-separated integers"]),
    (["convergence", "rig-cfg1-lee", "--harmonics", "3", "--dof", "zeta"], ["--dof 'zeta'"]),
    (["convergence", "rig-cfg1-lee", "--harmonics", "3", "--speeds", "x"], ["--speeds"]),
    (["convergence", "rig-cfg1-lee", "--harmonics", "5,5"], ["--harmonics: [5] given more than once"]),
    # a negative speed printed an onset and "no onset in range" at once, and a divergence at -0 m/s twice
    (["flutter", "rig-cfg1-lee", "--v-min", "-10"], ["v_min = -10 m/s: a free-stream speed is >= 0"]),
    (["simulate", "rig-cfg1-lee", "--speed", "-16"], ["--speed -16 m/s: a free-stream speed is >= 0"]),
    (["serve", "--port", "70000"], ["--port must be a TCP port in 0-65535"]),
    # inputs that were silently ignored
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--x0", "0,0,0,0,0.1,0", "--initial", "0.3"],
     ["--initial and --dof do not apply"]),
    (["simulate", "rig-cfg1-lee", "--speed", "16", "--out", ""], ["--out: empty file name"]),
    (["datasets", "--source", ""], ["--source: empty dataset name"]),
    (["continue", "rig-cfg1-lee", "-H", "3", "--step", "10", "--out", "o"], ["--step 10 is above --max-step 0.05"]),
    (["onset", "nowhere", "--n-design", "50", "--max-design", "10", "--out", "o"], ["--n-design (50) must be <="]),
    (["pseudo", "rig-cfg1-lee", "--seed", "-1", "--out", "p.csv"], ["--seed must be >= 0"]),
    (["pseudo", "rig-cfg1-lee", "--k", "1", "--out", "p.csv"], ["--k must be an integer >= 2"]),  # was after the work
    (["pseudo", "rig-cfg1-lee", "--noise", "10", "--out", "p.csv"], ["--noise must be a fraction in [0, 0.5)"]),
    # each order is a whole continuation: 3000 of them ran for ever
    (["convergence", "rig-cfg1-lee", "--harmonics", ",".join(map(str, range(1, 40)))], ["at most 12 harmonic orders"]),
    (["convergence", "rig-cfg1-lee", "--harmonics", "3", "--v-max", "18.5", "--speeds", "50"],
     ["--speeds 50 m/s: outside the branch's speed range"]),
    (["onset", "nowhere", "--harmonics", "0", "--out", "o"], ["--harmonics must be >= 1"]),
    (["onset", "nowhere", "--harmonics", "500", "--out", "o"], ["--harmonics = 500", "harmonics = 100"]),
    (["onset", "nowhere", "--seed", "-1", "--out", "o"], ["--seed must be >= 0"]),
])
def test_malformed_options_are_messages(argv, needles, capsys):
    one_line_error(capsys, 2, main(argv), *needles)


def test_deeply_nested_model_file(tmp_path, capsys):
    """A 5000-deep nested list: the parser's RecursionError (or #16's depth check) is a message."""
    p = write(tmp_path, "deep.toml", EXAMPLE.replace("powers = [2, 3]", "powers = " + "[" * 5000 + "]" * 5000))
    rc = main(["flutter", str(p)])
    line = one_line_error(capsys, 2, rc)
    assert "nest" in line.lower() or "deep" in line.lower()


def test_debug_shows_the_traceback(tmp_path):
    p = write(tmp_path, "m.toml", EXAMPLE.replace("powers = [2, 3]", "powers = [2, 1000000]"))
    from flutterlab.errors import FlutterlabError

    with pytest.raises(FlutterlabError, match="polynomial_degree"):
        main(["flutter", str(p), "--debug"])


def test_unexpected_error_is_one_line_with_exit_1(monkeypatch, capsys):
    import flutterlab.cli as cli

    def boom(args):
        raise RuntimeError("something broke\ninside")

    monkeypatch.setattr(cli, "cmd_models", boom)
    rc = main(["models"])
    line = one_line_error(capsys, 1, rc, "RuntimeError: something broke inside", "--debug")
    assert "\n" not in line


def test_memory_error_is_exit_1(monkeypatch, capsys):
    import flutterlab.cli as cli

    monkeypatch.setattr(cli, "cmd_models", lambda a: (_ for _ in ()).throw(MemoryError()))
    one_line_error(capsys, 1, main(["models"]), "out of memory")


# ------------------------------------------------------------------ quiet defects
def test_diverging_simulation_exits_1_with_its_status(tmp_path, capsys):
    """A softening cubic above the fold: the response leaves the bound; simulate said 0 and printed amplitudes."""
    out = tmp_path / "th.csv"
    rc = main(["simulate", "rig-cfg1-lee", "--speed", "19", "--set", "Ka3=-50000", "--set", "Ka2=0",
               "--t-end", "60", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "diverged" in err and "not those of an LCO" in err and "Traceback" not in err
    import json

    assert json.loads(out.with_suffix(".json").read_text())["status"] == "diverged"  # plain CSV: status in the sidecar


def test_linear_model_is_reported_as_such(tmp_path, capsys):
    rc = main(["continue", "rig-cfg1-lee", "-H", "5", "--set", "Ka2=0", "--set", "Ka3=0", "--out", str(tmp_path / "o")])
    one_line_error(capsys, 2, rc, "no nonlinearity", "vertical line at the flutter speed", "V = 17.957")
    assert not (tmp_path / "o").exists()


def test_freeplay_without_gap_is_reported_as_linear(tmp_path, capsys):
    """delta = 0 makes the freeplay force the linear spring Knl x: it printed ~400 folds at V = -5.9 m/s, exit 0."""
    rc = main(["continue", "aerofoil-r1-freeplay", "-H", "5", "--set", "delta=0", "--out", str(tmp_path / "o")])
    one_line_error(capsys, 2, rc, "freeplay gap delta = 0", "linear spring Knl x", "no LCO to continue")
    assert not (tmp_path / "o").exists()
    from flutterlab import get_model
    from flutterlab.continuation import Continuation
    from flutterlab.errors import ParameterError

    with pytest.raises(ParameterError, match="freeplay without gap"):
        Continuation(get_model("aerofoil-r1-freeplay", delta=0.0), 5)


def test_linear_model_in_the_library():
    from flutterlab import get_model
    from flutterlab.continuation import Continuation
    from flutterlab.errors import ParameterError
    from flutterlab.models.nonlinearity import Polynomial, is_linear

    with pytest.raises(ParameterError, match="no nonlinearity"):
        Continuation(get_model("rig-cfg1-lee").with_parameters(Ka2=0.0, Ka3=0.0), 5)
    assert is_linear([Polynomial("alpha", (1,), (3.0,))])
    assert not is_linear([Polynomial("alpha", (1, 3), (3.0, 1e-9))])


@pytest.mark.parametrize("case", ["negative-mass", "duplicate-names", "boolean-entry", "string-entry"])
def test_model_file_content_checks(case, tmp_path, capsys):
    if case == "duplicate-names":
        text = EXAMPLE.replace('names = ["Ka2", "Ka3"]', 'names = ["Ka2", "Ka2"]')
        needle = "Ka2"
    elif case == "negative-mass":
        text = ('name = "neg"\ndofs = ["h", "alpha"]\n[second_order]\nM = [[-1.0, 0.0], [0.0, -1.0]]\n'
                "D = [[0.1, 0.0], [0.0, 0.1]]\nK = [[10.0, 0.0], [0.0, 20.0]]\nA = [[[0.0, 0.0], [0.0, 0.0]]]\n"
                "B = [[[0.0, 0.0], [0.0, 0.0]]]\nC = [[[0.0, 0.0], [0.0, 0.0]]]\n"
                '[[nonlinearity]]\ndof = "alpha"\nkind = "polynomial"\npowers = [3]\ncoefficients = [1.0]\n')
        needle = "M"
    elif case == "boolean-entry":
        text = EXAMPLE.replace("q_n = [2.262276247336621,", "q_n = [true,")
        needle = "q_n"
    else:
        text = EXAMPLE.replace("q_n = [2.262276247336621,", 'q_n = ["x",')
        needle = "q_n"
    rc = main(["flutter", str(write(tmp_path, "m.toml", text))])
    one_line_error(capsys, 2, rc, needle)


# ------------------------------------------------------------ store and run keys
def test_app_store_is_in_the_user_cache_folder_and_private(tmp_path, monkeypatch):
    import stat

    from flutterlab.execution import RunStore, default_store_path

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    p = default_store_path()
    assert p.parent == tmp_path / "cache" / "flutterlab"
    assert stat.S_IMODE(p.parent.stat().st_mode) == 0o700
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    RunStore(p).put("k", {"x": 1.0})
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert not str(p).startswith("/tmp/flutterlab-app")


def test_app_identify_pane_uses_the_cache_store(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("FLUTTERLAB_APP_STORE", raising=False)
    from flutterlab.ui.identify import IdentifyViewer

    pane = IdentifyViewer(threaded=False)
    try:
        assert pane.store_path == tmp_path / "cache" / "flutterlab" / "app-runs.sqlite"
    finally:
        pane.close()


def test_run_keys_include_the_engine_version():
    from flutterlab.execution import engine_version, run_key
    from flutterlab.execution.store import RESULTS_REVISION

    import flutterlab

    k = run_key("m", "fp", {"Ka3": 1.0})
    assert k == run_key("m", "fp", {"Ka3": 1.0}, engine=engine_version())
    assert k != run_key("m", "fp", {"Ka3": 1.0}, engine="0.0.1+r0")
    assert engine_version() == f"{flutterlab.__version__}+r{RESULTS_REVISION}"


# ------------------------------------------------------------------ app actions
def test_app_records_upload_deeply_nested_is_a_message():
    from flutterlab.ui.identify import IdentifyViewer

    pane = IdentifyViewer(threaded=False, store_path=None)
    try:
        assert pane.load_records(b'{"records": ' + b"[" * 100000 + b"]" * 100000 + b"}", "deep.json") is False
        assert "deep.json" in pane.error and "nested too deeply" in pane.error
        assert pane.load_records(b'{"records": [{"index": "x"}]}', "bad.json") is False
        assert "bad.json" in pane.error
    finally:
        pane.close()


def test_app_model_upload_limits_and_nesting():
    from flutterlab.ui.picker import ModelPicker

    mp = ModelPicker()
    assert not mp.load_bytes(EXAMPLE.replace("powers = [2, 3]", "powers = [2, 20]").encode(), "p20.toml")
    assert "polynomial_degree = 15" in mp.error and "the app's limits are fixed" in mp.error
    assert not mp.load_bytes(EXAMPLE.replace("powers = [2, 3]", "powers = " + "[" * 5000 + "]" * 5000).encode(),
                             "deep.toml")
    assert "deep.toml" in mp.error and "Traceback" not in mp.error
    assert mp.load_bytes(EXAMPLE.encode(), "ok.toml") and mp.error == ""


def test_app_explorer_refuses_over_the_limit_before_work():
    from flutterlab.ui.explorer import Explorer

    ex = Explorer(threaded=False, run=False, auto_run=False)
    try:
        ex.param.harmonics.bounds = (1, 1000)  # a page could send any number
        ex.harmonics = 80
        assert ex.run() is None
        assert "harmonics = 60" in ex.error and "not run" in ex.status
    finally:
        ex.close()


def test_app_observation_upload_limits(tmp_path):
    from flutterlab.ui.identify import IdentifyViewer

    pane = IdentifyViewer(threaded=False, store_path=tmp_path / "s.sqlite")
    try:
        csv = b"V,amplitude,stability\n15.7,0.0059,unstable\n1e12,0.01,stable\n"
        pane.load_bytes(csv, "huge.csv")
        assert "speed" in pane.error and "1e+12" in pane.error
    finally:
        pane.close()


def test_identify_params_are_the_models_and_take_its_default_prior(tmp_path, capsys, obs_csv):
    """--params Foo named no parameter ("no prior range for parameter(s) ['Foo']"); without --prior the help promises
    the model's default box (thesis Table 5.1 for the rig), which the app already used."""
    from flutterlab.identify.cli import _with_default_priors

    argv = identify_argv(obs_csv, tmp_path / "id")
    argv[argv.index("Ka2,Ka3")] = "Foo"
    one_line_error(capsys, 2, main(argv), "--params Foo: not a parameter of model 'rig-cfg1-lee'", "Ka2, Ka3")
    assert _with_default_priors("rig-cfg1", ["Ka2", "Ka3"], {"Ka2": (1.0, 2.0)}) == {"Ka2": (1.0, 2.0),
                                                                                   "Ka3": (-10000.0, 10000.0)}


# ------------------------------------------------------------------ app: the review of 2026-12-24
def test_app_boundaries_refuse_over_the_limits_before_work_and_stop():
    """The Boundaries pane checked no limit: V max = 49000 m/s scanned 1e6 speeds (41 s, 0.9 GB on the server), and
    H = 40 on a 50-mode model ran a fold curve the Explore pane refuses.  It now checks the app's limits first and
    has a Stop."""
    from flutterlab.ui.boundaries import BoundariesViewer
    from flutterlab.ui.explorer import Explorer

    ex = Explorer(threaded=False, run=False, auto_run=False)
    bv = BoundariesViewer(ex, threaded=False)
    try:
        bv.v_max = 49000.0
        assert bv.run() is None and "speed" in bv.error and "2000" in bv.error
        bv.v_max = 60.0
        bv.param.harmonics.bounds = (1, 1000)  # a page could send any number
        bv.harmonics = 80
        assert bv.run() is None and "harmonics = 60" in bv.error
        bv.harmonics = 3
        bv.stop()  # nothing running: harmless
        assert bv.run() is True and bv.error == "", bv.error  # inline: the curves are computed now
        assert bv.hopf is not None and len(bv.hopf) > 1
    finally:
        bv.close()
        ex.close()


def test_app_model_with_thousands_of_nonlinear_parameters_is_refused_before_the_sliders():
    """2500 one-term nonlinearities in a 254 kB file (under the size limit) took the server's event loop for a minute
    building sliders; the count is now a limit checked at load."""
    from flutterlab.ui.picker import ModelPicker

    blocks = "".join(f'\n[[nonlinearity]]\ndof = "alpha"\nkind = "polynomial"\npowers = [3]\ncoefficients = [1.0]\n'
                     f'names = ["K{i}"]\n' for i in range(60))
    base = EXAMPLE.split("[[nonlinearity]]")[0]
    mp = ModelPicker()
    assert not mp.load_bytes((base + blocks).encode(), "many.toml")
    assert "nonlinear_parameters = 50" in mp.error and "the app's limits are fixed" in mp.error


def test_app_alerts_and_model_info_show_names_as_text():
    """A file name ``[click me](https://evil.example/phish)![t](https://evil.example/track.png).toml`` rendered a real
    link and an image the browser fetched from evil.example; bare URLs were auto-linked; a parameter name ``<b>K&2</b>``
    was escaped twice in the model info line.  Every alert and the info line now show such text once escaped and
    without links (Panel's own Markdown renderer is the check)."""
    import panel as pn

    from flutterlab.ui import _escape as esc
    from flutterlab.ui.picker import ModelPicker

    def rendered(md):
        pane = pn.pane.Markdown(md)
        return pane._transform_object(pane.object)["object"]

    name = "[click me](https://evil.example/phish)![t](https://evil.example/track.png) me@evil.com www.evil.org.toml"
    out = rendered(esc.markdown_text(name))
    assert "href" not in out and "src=" not in out and "&lt;a " not in out and "&lt;img" not in out
    # protocol-relative links, IPs, localhost and other scripts' domains (the review of the first fix)
    for shape in ("http://1.2.3.4/x", "http://localhost:8080/admin", "//localhost/x", "evil.рф", "a.b.c/d"):
        assert "href" not in rendered(esc.markdown_text(shape)), shape
    assert "1.5 m/s" in rendered(esc.markdown_text("1.5 m/s"))  # numbers keep their dots
    mp = ModelPicker()
    mp.load_bytes(b"not = [toml", name)
    assert mp.error and "href" not in rendered(esc.markdown_text(mp.error))
    text = EXAMPLE.replace('names = ["Ka2", "Ka3"]', 'names = ["<b>K&2</b>", "Ka3"]')
    assert mp.load_bytes(text.encode(), "ok.toml"), mp.error
    info = rendered(mp.info)
    assert "&amp;lt;b&amp;gt;K&amp;amp;2&amp;lt;/b&amp;gt;" in info  # shown as <b>K&2</b>: one level of escaping
    assert "&amp;amp;lt;" not in info and "&lt;b&gt;K" not in info


def test_app_records_with_inconsistent_shapes_keep_the_open_results(tmp_path):
    """A records.json whose names disagree with its arrays replaced the open iterations with a broken view and no
    message (IndexError inside); it is now refused before anything shown changes."""
    from flutterlab.ui.identify import IdentifyViewer

    good = (DATA / "tr9_pseudo1_records.json").read_bytes()
    doc = json.loads(good)
    for r in doc["records"]:
        r["names"] = ["a"]
    pane = IdentifyViewer(threaded=False, store_path=tmp_path / "s.sqlite")
    try:
        assert pane.load_records(good, "good.json"), pane.error
        before = len(pane.iterations.records)
        assert pane.load_records(json.dumps(doc).encode(), "bad.json") is False
        assert "bad.json" in pane.error and "parameter" in pane.error
        assert len(pane.iterations.records) == before and pane.iterations.records[0].names != ("a",)
    finally:
        pane.close()


def test_app_observation_upload_with_a_hostile_name_and_a_dataset_mapping_error(tmp_path):
    """A 300-character (or NUL-holding) file name made the upload fail silently (OSError in the server log); a
    wrong column mapping on a shipped dataset showed the server's install path."""
    from flutterlab.ui.identify import IdentifyViewer

    csv = b"V,amplitude,stability\n15.7,0.0059,unstable\n16.2,0.0112,stable\n"
    pane = IdentifyViewer(threaded=False, store_path=tmp_path / "s.sqlite")
    try:
        for name in ("A" * 300 + ".csv", "a\x00b.csv"):
            assert pane.load_bytes(csv, name), pane.error
            assert pane.observations is not None and len(pane.observations) == 2
        pane.data_source = next(s for s in pane.param.data_source.objects if s not in ("upload",) and "rig" in str(s))
        pane.columns = "V=nonexistent"
        assert pane.load_observations() is False
        assert "nonexistent" in pane.error and "/" + "src/flutterlab" not in pane.error and "site-packages" not in pane.error
        assert "dataset" in pane.error
    finally:
        pane.close()


def test_model_file_with_a_byte_order_mark_loads():
    """Some Windows editors start a UTF-8 file with a byte-order mark: it was 'not valid TOML ... line 1, column 1'."""
    from flutterlab.models.modelfile import loads_model

    assert loads_model("\ufeff" + EXAMPLE).name == loads_model(EXAMPLE).name


def test_time_integration_can_be_cancelled():
    """The app's 'check by time integration' ran to its end after Stop (500 periods on tr9: 46 s)."""
    import threading

    from flutterlab import get_model
    from flutterlab.errors import ConvergenceError
    from flutterlab.timedomain import simulate

    rig = get_model("rig-cfg1-lee")
    X0 = np.zeros(rig.n_state)
    X0[rig.n_dof + rig.dofs.index("alpha")] = 0.05
    stop = threading.Event()
    stop.set()
    with pytest.raises(ConvergenceError, match="cancelled before it started"):
        simulate(rig, 16.0, X0, 1e4, cancel=stop)
    calls = {"n": 0}

    def after_some_steps():  # Stop pressed while the integrator runs
        calls["n"] += 1
        return calls["n"] > 200

    with pytest.raises(ConvergenceError, match="cancelled at t = "):
        simulate(rig, 16.0, X0, 1e4, dt_out=0.05, cancel=after_some_steps)
    th = simulate(rig, 16.0, X0, 1.0, cancel=threading.Event())  # not set: runs to its end
    assert th.t[-1] == pytest.approx(1.0)


def test_app_number_inputs_say_why_a_typed_value_is_refused():
    """Harmonics H = 999, Max points = 99999999 or a NaN typed into a field bound to a parameter with bounds were
    kept in the field and never applied, with no word.  The app's number inputs now answer with a message and go
    back to the value in use; a valid value goes through."""
    import param

    from flutterlab.ui.controls import checked_input

    class Owner(param.Parameterized):
        harmonics = param.Integer(default=5, bounds=(1, 60))
        v_max = param.Number(default=22.0)
        error = param.String(default="")

    o = Owner()
    said = []
    h = checked_input(o, "harmonics", "Harmonics H", 95, said.append, integer=True)
    v = checked_input(o, "v_max", "V max", 90, said.append)
    h.value = 999
    assert o.harmonics == 5 and h.value == 5 and "Harmonics H = 999" in said[-1] and "1 to 60" in said[-1]
    v.value = float("nan")
    assert o.v_max == 22.0 and v.value == 22.0 and "V max = nan" in said[-1]
    n = len(said)
    h.value = 8
    v.value = 30.0
    assert (o.harmonics, o.v_max) == (8, 30.0) and len(said) == n
    o.harmonics = 12  # the parameter set by the app shows in the field
    assert h.value == 12
