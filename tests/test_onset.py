"""Probabilistic LCO onset after identification (issue #12, identify/onset.py).

Truths: P(subcritical) against the exact Bautin point (l1 is linear in Ka3 at fixed Ka2, so the
Hopf is subcritical exactly for Ka3 < Ka3_B = 10420.2137 on the rig, found by the Hopf curve);
the surrogate's onset speed against direct harmonic-balance continuations at draws outside the
design (within 3 of its own standard deviations plus 2e-3 relative, the validation accuracy).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from flutterlab import get_model
from flutterlab.boundaries import hopf_curve
from flutterlab.cli import main
from flutterlab.identify.onset import lco_onset_speed, onset_distribution

H = 3


@pytest.fixture(scope="module")
def rig():
    return get_model("rig-cfg1-lee")


def test_p_subcritical_is_exact_across_the_bautin_point(rig):
    bt = [sp for sp in hopf_curve(rig, "Ka3", 9000.0, 12000.0, v_max=40.0).special_points if sp["kind"] == "bautin"][0]
    rng = np.random.default_rng(3)
    samples = rng.uniform(9000.0, 12000.0, (500, 1))
    od = onset_distribution(rig, ("Ka3",), samples, harmonics=H, n_draws=400, n_design=6, max_design=10,
                            v_max=40.0, rng=7)
    # the draws are a resample of the samples; l1 > 0 exactly where Ka3 < Ka3_B
    from flutterlab.inference.posterior import Posterior

    draws = Posterior(samples, None, names=("Ka3",)).resample(400, np.random.default_rng(7))
    np.testing.assert_array_equal(od.l1 > 0, draws[:, 0] < bt["Ka3"])
    assert od.p_subcritical == pytest.approx(float(np.mean(draws[:, 0] < bt["Ka3"])), abs=1e-12)
    assert 0.3 < od.p_subcritical < 0.7
    # the Hopf point is on its branch: no onset above the flutter speed (a surrogate across the Bautin point
    # overshot it for 23 % of the draws of a rig identification), and the CDF is 1 from V_F on
    # each draw's onset is N(onset_mean, onset_std) censored at its flutter speed:
    # P(onset < v) = Phi((v - m) / s) below V_F and 1 from V_F on
    from scipy.stats import norm

    assert np.all(od.onset_draws <= od.flutter_speed)
    vf = float(od.flutter_speed.max())
    for v in (vf - 0.3, vf - 0.01, vf + 1e-9):
        expect = np.mean(np.where(v >= od.flutter_speed, 1.0, norm.cdf(v, od.onset_mean, np.maximum(od.onset_std, 1e-300))))
        assert od.probability_below(v) == pytest.approx(expect, abs=1e-12)
    assert od.probability_below(vf + 1e-9) == 1.0
    assert np.all(od.cdf_onset[od.V >= vf] == 1.0)


def test_onset_surrogate_against_direct_continuation(rig):
    rng = np.random.default_rng(0)
    samples = np.column_stack([rng.normal(750.67, 20.0, 1000), rng.normal(5007.38, 250.0, 1000)])
    od = onset_distribution(rig, ("Ka2", "Ka3"), samples, harmonics=H, n_draws=500, n_design=8, max_design=24,
                            v_max=40.0, rng=1)
    assert od.status in ("completed", "max design")
    assert od.p_subcritical == 1.0
    assert np.all(np.diff(od.cdf_onset) >= -1e-12) and od.cdf_onset[0] < 0.01 and od.cdf_onset[-1] > 0.99
    assert np.all(od.cdf_onset_lower <= od.cdf_onset + 0.02) and np.all(od.cdf_onset <= od.cdf_onset_upper + 0.02)
    from flutterlab.inference.posterior import Posterior

    draws = Posterior(samples, None, names=("Ka2", "Ka3")).resample(500, np.random.default_rng(1))
    check = np.random.default_rng(11).choice(500, 4, replace=False)
    for i in check:
        von, vf, status = lco_onset_speed(rig.with_parameters(Ka2=draws[i, 0], Ka3=draws[i, 1]), H, 0.0, 40.0)
        assert abs(od.onset_mean[i] - von) < 3 * od.onset_std[i] + 2e-3 * von
        assert vf == pytest.approx(od.flutter_speed[i], rel=1e-9)
    s = od.summary()
    assert set(s["onset_speed"]) == {"mean", "std", "ci95"} and set(s["flutter_speed"]) == {"mean", "std", "ci95"}
    assert s["onset_speed"]["mean"] < s["flutter_speed"]["mean"]  # subcritical: LCOs below the flutter speed


def test_cli_onset_from_identification_folder(tmp_path, capsys):
    ident = tmp_path / "ident"
    ident.mkdir()
    rng = np.random.default_rng(2)
    with (ident / "posterior.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["Ka2", "Ka3", "weight"])
        for a, b in zip(rng.normal(750.0, 15.0, 200), rng.normal(5000.0, 200.0, 200)):
            w.writerow([a, b, 1 / 200])
    (ident / "summary.json").write_text(json.dumps({"method": "pidb", "model": "rig-cfg1-lee", "status": "completed",
                                                    "parameters": {"Ka2": {}, "Ka3": {}},
                                                    "settings": {"harmonics": H, "v_max": 40.0}}))
    out = tmp_path / "onset"
    assert main(["onset", str(ident), "--n-draws", "300", "--n-design", "6", "--max-design", "12", "--out", str(out)]) == 0
    header = (out / "onset.csv").read_text().splitlines()[0]
    assert header == "V,cdf_onset,cdf_onset_lower,cdf_onset_upper,cdf_flutter"
    s = json.loads((out / "summary.json").read_text())
    assert {"onset_speed", "flutter_speed", "p_subcritical"} <= set(s)
    assert s["p_subcritical"] == 1.0
    assert main(["onset", str(tmp_path / "missing"), "--out", str(out)]) == 2


def test_posterior_on_few_points_is_computed_exactly_at_each(rig):
    """Weights on 3 of 49 draws (a degenerate importance-sampling posterior): the resampled draws hold 3 distinct
    values, so harmonic balance runs at each of them (a Kriging fit on the repeated design points hung); the onset
    of each draw is that of a direct continuation, and a note says the posterior rests on few points."""
    rng = np.random.default_rng(5)
    samples = np.column_stack([rng.normal(750.67, 20.0, 49), rng.normal(5007.38, 250.0, 49)])
    w = np.full(49, 1e-12)
    w[[3, 17, 30]] = [5.0, 2.0, 1.0]
    od = onset_distribution(rig, ("Ka2", "Ka3"), samples, w, harmonics=H, n_draws=300, max_design=24, v_max=40.0,
                            rng=2)
    assert od.status == "completed" and "every one of the 3 distinct posterior draws" in od.message
    assert any("only 3 distinct parameter values" in n for n in od.notes)
    for j in (3, 17, 30):
        von, _, _ = lco_onset_speed(rig.with_parameters(Ka2=samples[j, 0], Ka3=samples[j, 1]), H, 0.0, 40.0)
        assert np.any(np.abs(od.onset_mean - von) < 1e-9 * von)  # the same continuation, to rounding
    assert np.all(od.onset_std == 0.0)


def test_a_failed_onset_run_is_left_out_and_widens_the_band(rig, monkeypatch):
    """A branch that fails before its lowest speed only bounds the onset from above (its min(V) so far): that value
    must not enter the distribution as an onset (it biases P(LCO below V) low).  The draws of the failed run are left
    out of cdf_onset and counted in the band anywhere from below the range (upper CDF) to the speed the branch
    reached (lower CDF), and a note says so.  Three distinct draws with zero surrogate std, so the CDFs are exact
    counts: Ka2 = 700 and 750 give their direct-continuation onsets, Ka2 = 800 'fails' at V_F - 0.01."""
    import flutterlab.identify.onset as onset_mod

    real = onset_mod.lco_onset_speed

    def failing(system, *a, **k):
        von, vf, status = real(system, *a, **k)
        if system.parameters["Ka2"] > 799:
            return vf - 0.01, vf, "failed"
        return von, vf, status

    monkeypatch.setattr(onset_mod, "lco_onset_speed", failing)
    samples = np.array([[750.0, 5000.0], [800.0, 5000.0], [700.0, 5000.0]])
    od = onset_mod.onset_distribution(rig, ("Ka2", "Ka3"), samples, harmonics=H, n_draws=30, v_max=40.0, rng=1)
    vf = float(od.flutter_speed[0])
    bad = ~np.isfinite(od.onset_mean)
    n_bad, N = int(bad.sum()), od.onset_mean.size
    assert 0 < n_bad < N and od.failed_runs == 1
    assert not np.any(np.abs(od.onset_mean[~bad] - (vf - 0.01)) < 1e-6)  # the bound is not used as an onset
    assert any("have no onset speed" in n for n in od.notes)
    good = od.onset_mean[~bad]
    assert good.max() < vf - 0.5  # the rig's onsets at Ka2 = 700, 750 lie well below its flutter speed

    def at(curve, V):
        return float(curve[np.searchsorted(od.V, V)])

    V_mid = 0.5 * (good.max() + vf - 0.01)  # above every good onset, below the failed branch's last speed
    assert at(od.cdf_onset, V_mid) == pytest.approx(1.0)  # over the draws with an onset
    assert at(od.cdf_onset_lower, V_mid) == pytest.approx(1 - n_bad / N)
    assert at(od.cdf_onset_lower, vf - 0.005) == pytest.approx(1.0)
    assert at(od.cdf_onset_upper, od.V[0] + 1e-9) == pytest.approx(n_bad / N)


def test_onset_distribution_can_be_cancelled(rig):
    """The app's Boundaries Stop ended the curves but not the onset distribution (up to 40 HBM runs)."""
    import threading

    from flutterlab.errors import ConvergenceError

    stop = threading.Event()
    stop.set()
    samples = np.column_stack([np.linspace(700.0, 800.0, 5), np.full(5, 5000.0)])
    with pytest.raises(ConvergenceError, match="cancelled"):
        onset_distribution(rig, ("Ka2", "Ka3"), samples, harmonics=H, n_draws=20, v_max=40.0, rng=1, cancel=stop)
