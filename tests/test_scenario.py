"""The typed, immutable Scenario: parsed and validated once, read by attribute or by key."""

from __future__ import annotations

import copy
import pickle

import pytest

from workbench.analysis import gnss_errors as ge
from workbench.models import errormodels
from workbench.scenario import (Scenario, Section, as_scenario, default_scenario, flatten,
                                load_scenario, shipped_scenarios)


def _plain(v):
    if isinstance(v, Section):
        return v.to_dict()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _get(obj, dotted: str, attr: bool):
    for k in dotted.split("."):
        obj = getattr(obj, k) if attr else obj[k]
    return obj


@pytest.fixture(scope="module")
def sc() -> Scenario:
    return load_scenario()


# ------------------------------------------------------------------ immutability
@pytest.mark.parametrize("assign", [
    lambda s: setattr(s.level1, "T", 2.0),
    lambda s: setattr(s, "level1", {}),
    lambda s: s["level1"].__setitem__("T", 2.0),
    lambda s: s.__setitem__("level1", {}),
    lambda s: s.imu.gyro.__delitem__("noise_density_dps_rthz"),
    lambda s: delattr(s.gnss, "rate_hz"),
])
def test_assigning_raises(sc, assign):
    with pytest.raises((TypeError, AttributeError), match="immutable.*overlay"):
        assign(sc)
    assert sc == load_scenario()


def test_nested_values_are_read_only(sc):
    assert isinstance(sc.level1, Section) and isinstance(sc.imu.gyro, Section)
    assert sc.gnss.outages_s == () and isinstance(sc.flight.segments, tuple)
    assert isinstance(sc.flight.segments[0], Section)
    assert isinstance(sc.flight.turbulence.band_hz, tuple)
    with pytest.raises(AttributeError):
        sc.flight.segments.append({})
    with pytest.raises(TypeError):
        sc.flight.segments[0]["label"] = "x"


def test_to_dict_is_a_deep_mutable_copy(sc):
    d = sc.to_dict()
    assert type(d) is dict and type(d["level1"]) is dict
    assert type(d["gnss"]["outages_s"]) is list and type(d["flight"]["segments"][0]) is dict
    d["level1"]["T"] = 99.0
    d["flight"]["segments"][0]["label"] = "changed"
    assert sc.level1.T == 1.0 and sc.flight.segments[0].label == "ground"
    assert as_scenario(d).level1.T == 99.0


# ------------------------------------------------------------------ access
def test_mapping_and_attribute_access_agree_for_every_flattened_key(sc):
    flat = flatten(sc)
    assert len(flat) > 50
    for key, v in flat.items():
        a, m = _get(sc, key, True), _get(sc, key, False)
        assert a is m, key
        assert _plain(a) == v, key
    assert sc.level1.T == sc["level1"]["T"] == 1.0
    assert sc.imu.gyro.noise_density_dps_rthz == 0.005 and sc.gnss.rate_hz == 5.0
    assert sc.get("level1") is sc.level1 and "imu" in sc and set(sc) == set(sc.to_dict())


def test_unknown_attribute_names_the_table_and_suggests(sc):
    with pytest.raises(AttributeError, match=r"'imu\.gyro' has no key 'noise_densty.*"
                                             r"did you mean 'noise_density_dps_rthz'"):
        _ = sc.imu.gyro.noise_densty_dps_rthz


# ------------------------------------------------------------------ overlay
def test_overlay_equals_loading_the_same_change(sc, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[level1]\nT = 2\n[imu.gyro]\nnoise_density_dps_rthz = 0.01\n"
                 "[gnss]\noutages_s = [[100.0, 130.0]]\n")
    changed = sc.overlay({"level1": {"T": 2}, "imu": {"gyro": {"noise_density_dps_rthz": 0.01}},
                          "gnss": {"outages_s": [[100.0, 130.0]]}})
    assert changed == load_scenario(p)
    assert hash(changed) == hash(load_scenario(p))
    assert isinstance(changed.level1.T, float) and changed.level1.T == 2.0
    assert changed.gnss.outages_s == ((100.0, 130.0),)
    assert sc.level1.T == 1.0 and changed != sc                   # the original unchanged


def test_overlay_unknown_key_raises_with_the_suggestion(sc):
    with pytest.raises(ValueError, match=r"unknown scenario key 'imu\.gyro\.noise_densty_dps_rthz'"
                                         r"; did you mean 'imu\.gyro\.noise_density_dps_rthz'"):
        sc.overlay({"imu": {"gyro": {"noise_densty_dps_rthz": 0.01}}})


@pytest.mark.parametrize("changes, match", [
    ({"level1": {"T": "1"}}, "must be of type float"),
    ({"level1": 1.0}, "must be a table"),
    ({"gnss": {"rate_hz": 0.0}}, "must be positive"),
    ({"gnss": {"position_sigma_m": float("nan")}}, "must be finite"),
    ({"imu": {"gyro": {"turn_on_bias_dps": -1.0}}}, "must be non-negative"),
])
def test_overlay_validates_as_load_scenario(sc, tmp_path, changes, match):
    with pytest.raises(ValueError, match=match):
        sc.overlay(changes)


# ------------------------------------------------------------------ construction
def test_construction_from_a_full_dict_validates(sc):
    assert Scenario(sc.to_dict()) == sc and as_scenario(sc.to_dict()) == sc
    bad = sc.to_dict()
    bad["imu"]["gyro"]["noise_densty_dps_rthz"] = 1.0
    with pytest.raises(ValueError, match="did you mean 'imu.gyro.noise_density_dps_rthz'"):
        Scenario(bad)
    bad = sc.to_dict()
    bad["montecarlo"]["runs"] = 0
    with pytest.raises(ValueError, match="'montecarlo.runs' must be positive, got 0"):
        Scenario(bad)
    bad = sc.to_dict()
    del bad["gnss"]["latency_s"]
    with pytest.raises(ValueError, match="'gnss.latency_s' is missing"):
        Scenario(bad)


@pytest.mark.parametrize("bad", [3, 1.0, [1, 2], object()])
def test_as_scenario_rejects_what_is_not_a_scenario(bad):
    with pytest.raises(ValueError, match="scenario"):
        as_scenario(bad)


def test_as_scenario_takes_every_form(sc):
    assert as_scenario(sc) is sc
    assert as_scenario(None) == sc == default_scenario()
    assert as_scenario("white_gnss") == load_scenario("white_gnss")
    assert as_scenario("white_gnss").gnss.position_sigma_m == 2.5


# ------------------------------------------------------------------ TOML
@pytest.mark.parametrize("name", shipped_scenarios())
def test_to_toml_round_trips_the_shipped_scenarios(name, tmp_path):
    s = load_scenario(name)
    p = tmp_path / f"{name}.toml"
    p.write_text(s.to_toml())
    back = load_scenario(p)
    assert back == s and flatten(back) == flatten(s)


def test_to_toml_round_trips_awkward_values(sc, tmp_path):
    s = sc.overlay({"provenance": {"recording": 'C:\\logs\\"a"\tb\u00e9\U0001f600\x7f\n',
                                   "segment_s": [1.5, 2e-300]},
                    "gnss": {"outages_s": [[1.0, 2.0], [3.0, 1e20]]}})
    p = tmp_path / "s.toml"
    p.write_text(s.to_toml(), encoding="utf-8")
    assert load_scenario(p) == s


# ------------------------------------------------------------------ equality, copies
def test_equal_and_hashed_by_content(sc):
    other = load_scenario()
    assert other is not sc and other == sc and hash(other) == hash(sc)
    assert len({sc, other, load_scenario("white_gnss")}) == 2
    assert sc != sc.to_dict()                 # a Scenario is not a plain dict


def test_pickle_and_copy_keep_the_content(sc):
    assert pickle.loads(pickle.dumps(sc)) == sc
    assert copy.deepcopy(sc) is sc and copy.copy(sc.level1) is sc.level1


# ------------------------------------------------------------------ derived values
@pytest.fixture
def calls(monkeypatch):
    """How often the noise model and the GNSS errors are computed (counted from here)."""
    counts = {"noise": 0, "gnss": 0}

    def counting(key, fn):
        def wrapped(x):
            counts[key] += 1
            return fn(x)
        return wrapped

    monkeypatch.setattr(errormodels, "compute_noise_model",
                        counting("noise", errormodels.compute_noise_model))
    monkeypatch.setattr(ge, "compute_gnss_errors", counting("gnss", ge.compute_gnss_errors))
    return counts


REAL_NOISE_MODEL, REAL_GNSS_ERRORS = errormodels.compute_noise_model, ge.compute_gnss_errors


def test_noise_model_and_gnss_errors_are_computed_once(sc, calls):
    s = load_scenario()
    assert errormodels.noise_model(s) is errormodels.noise_model(s)
    assert ge.gnss_errors(s) is ge.gnss_errors(s)
    assert calls == {"noise": 1, "gnss": 1}
    assert errormodels.noise_model(s) == REAL_NOISE_MODEL(sc)         # same numbers
    assert ge.gnss_errors(s) == REAL_GNSS_ERRORS(sc)
    assert errormodels.noise_model(s.overlay({"level1": {"T": 2.0}})) is not \
        errormodels.noise_model(s)                                    # per scenario object


def test_compare_computes_each_derived_value_once(calls):
    from workbench.analysis.compare import compare_estimators

    compare_estimators(load_scenario())
    assert calls == {"noise": 1, "gnss": 1}


def test_free_functions_take_a_full_dict(sc):
    assert errormodels.noise_model(sc.to_dict()) == errormodels.noise_model(sc)
    assert ge.gnss_errors(sc.to_dict()) == ge.gnss_errors(sc)


def test_a_derived_value_that_fails_is_not_cached(sc):
    s = sc.overlay({"imu": {"gyro": {"noise_density_dps_rthz": 0.0}}})   # valid, but not for kf2
    for _ in range(2):
        with pytest.raises(ValueError, match="noise_density_dps_rthz"):
            errormodels.noise_model(s)
