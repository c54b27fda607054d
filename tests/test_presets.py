"""The engine's identification defaults (identify/presets.py), the one NAME=VALUE parser and the
datasets' column maps: what the app and the CLI ask for (issue #11, item 4)."""

import pytest

from flutterlab import datasets
from flutterlab.defaults import HARMONICS
from flutterlab.errors import ParameterError
from flutterlab.identify.presets import default_prior, default_values, identification_defaults, uses_arclength
from flutterlab.namevalue import parse_numbers, parse_pairs


def test_tr9_defaults_are_the_thesis_settings():
    d = identification_defaults("tr9")
    assert (d.sigma, d.harmonics, d.arclength) == (12.4, 8, True)
    assert d.settings() == {"hopf_index": 1, "v_min": 150.0, "v_max": 350.0}
    assert d.speed_range() == (150.0, 350.0)
    assert d.pseudo_data == {1: "beta_1C", 2: "tip_deflection"} and d.datasets == ()
    assert d.prior("Kb2", -31.32) == (-40.0, -15.0) and d.candidates == ("kb2kb3", "kb3")
    assert identification_defaults("models/tr9.toml").arclength


def test_other_models_get_the_generic_defaults():
    d = identification_defaults("rig-cfg1-lee")
    assert d.sigma is None and d.harmonics == HARMONICS and d.settings() == {} and not d.arclength
    assert d.datasets == ("bristol-cfg1", "bristol-cfg2")
    assert default_prior("Ka3", 6000.0) == (-10000.0, 10000.0) and default_prior("Kx", 2.0) == (-6.0, 6.0)
    assert default_prior("Kx", 0.0) == (-1.0, 1.0)
    assert uses_arclength("rig-cfg1", "arclength") and not uses_arclength("rig-cfg1", "auto")
    assert default_values("sigma") == {0.6, 0.85, 12.4} and default_values("harmonics") == {5, 8}


def test_one_name_value_parser():
    assert parse_pairs(["V=a, amplitude = b", "V=c"], "--columns") == {"V": "c", "amplitude": "b"}
    assert parse_pairs("config=1;in_8_11_subset=1", "where", ",;") == {"config": "1", "in_8_11_subset": "1"}
    assert parse_pairs(None, "x") == {} and parse_pairs({" a ": 1}, "x") == {"a": "1"}
    with pytest.raises(ParameterError, match="--where expects NAME=VALUE, got 'bad'"):
        parse_pairs(["config=1,bad"], "--where")
    assert parse_numbers(["Ka3=6000", "Ka2 = -1e3"]) == {"Ka3": 6000.0, "Ka2": -1000.0}
    with pytest.raises(ParameterError, match="not a number"):
        parse_numbers(["Ka3=x"])
    with pytest.raises(ParameterError, match="--set expects NAME=VALUE"):
        parse_numbers(["Ka3"])


def test_dataset_columns_and_models():
    assert datasets.columns("h") == {"V": "wind_speed_m_s", "amplitude": "heave_amp_m"}
    assert datasets.columns("alpha", "bristol-cfg2")["amplitude"] == "pitch_amp_rad"
    with pytest.raises(ParameterError):
        datasets.columns("w")
    assert datasets.file_dataset("config,wind_speed_m_s,stability") == "bristol-cfg1"
    assert datasets.file_dataset(["V", "amplitude", "stability"]) is None
    assert datasets.for_model("rig-cfg2-lee-2dof") == ["bristol-cfg2", "bristol-cfg2-all"]
    assert datasets.for_model("rig-cfg1", subset=False) == ["bristol-cfg1-all"] and datasets.for_model("tr9") == []
