"""Controller configuration is validated once, at load: every problem is one ConfigError
that names the file (or --set), the dotted key, the offending value and the bound.

(The same errors through the CLI, `hdfra-rt run --config FILE`, are tested with the CLI.)
"""
import re

import pytest

from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE, load_controller_config
from hdfra_rt.core.controllers import make_controller
from hdfra_rt.core.pyref_controllers import make_py_controller
from hdfra_rt.errors import ConfigError, UserError


def write(tmp_path, text, name="ctrl.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(path, overrides=None) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, overrides)
    err = info.value
    assert isinstance(err, UserError)          # the CLI prints it as one line, exit 2
    assert str(err) == f"{err.source}: {err.key}: {err.problem}"
    assert "\n" not in str(err)
    return err


def test_the_packaged_file_loads_and_builds_every_controller():
    cfg = load_controller_config()
    assert cfg.source == str(DEFAULT_CONTROLLER_FILE)
    for name in ("cc", "adrc", "pid"):
        make_controller(name, cfg)
        make_py_controller(name, cfg)


# ---------------------------------------------------------------- AFTSM exponents
@pytest.mark.parametrize("p,q", [(71, 35), (35, 35), (33, 35), (-37, 35)])
def test_p_over_q_must_lie_in_1_2(tmp_path, p, q):
    path = write(tmp_path, f"[srs]\np = {p}\nq = {q}\na = 151\nb = 35\n")
    err = load_error(path)
    assert err.source == str(path)
    assert err.key == "srs.p"
    if p > 0:
        assert f"p/q = {p}/{q}" in err.problem
        assert "violates bound 1 < p/q < 2" in err.problem
    else:
        assert "violates bound >= 1" in err.problem     # the field's own bound comes first
    assert str(path) in str(err)


def test_a_over_b_must_exceed_p_over_q(tmp_path):
    path = write(tmp_path, "[srs]\na = 35\nb = 37\n")
    err = load_error(path)
    assert (err.source, err.key) == (str(path), "srs.a")
    assert re.search(r"a/b = 0\.9459 violates bound a/b > p/q = 1\.057", err.problem), err.problem


@pytest.mark.parametrize("key,value", [("a", 52), ("b", 36), ("p", 38), ("q", 36)])
def test_exponents_must_be_odd_integers(tmp_path, key, value):
    path = write(tmp_path, f"[srs]\n{key} = {value}\n")
    err = load_error(path)
    assert (err.source, err.key) == (str(path), f"srs.{key}")
    assert err.problem == f"value {value} must be an odd integer"


def test_exponent_must_be_an_integer(tmp_path):
    path = write(tmp_path, "[srs]\na = 51.5\n")
    err = load_error(path)
    assert err.key == "srs.a"
    assert "expected an integer, got 51.5" in err.problem


def test_integral_float_exponent_is_accepted(tmp_path):
    cfg = load_controller_config(write(tmp_path, "[srs]\na = 51.0\n"))
    assert cfg["srs.a"] == 51 and isinstance(cfg["srs.a"], int)


# ---------------------------------------------------------------- field bounds and types
@pytest.mark.parametrize("section,key,value,bound", [
    ("srs", "alpha0", "1.0", "> 0 and < 1"),
    ("srs", "alpha0", "0.0", "> 0 and < 1"),
    ("srs", "k1", "-0.5", ">= 0 and <= 100000"),
    ("srs", "beta_s", "0.0", "> 0 and <= 10000"),
    ("limits", "valve_current_max_a", "200.0", "> 0 and <= 100"),
    ("limits", "torque_capacity_fraction", "0.01", ">= 0.05 and <= 1"),
    ("schedule", "substeps", "0", ">= 1 and <= 100"),
    ("fhs", "velocity_feedforward_weight", "1.5", ">= 0 and <= 1"),
])
def test_out_of_bounds_names_key_value_and_bound(tmp_path, section, key, value, bound):
    path = write(tmp_path, f"[{section}]\n{key} = {value}\n")
    err = load_error(path)
    assert (err.source, err.key) == (str(path), f"{section}.{key}")
    assert err.problem == f"value {float(value) if '.' in value else int(value)!r} violates bound {bound}"


@pytest.mark.parametrize("text,key,problem", [
    ("[srs]\nk1 = \"fast\"\n", "srs.k1", "expected a number"),
    ("[srs]\nk1 = true\n", "srs.k1", "expected a number"),
    ("[sfs]\nenabled = 1\n", "sfs.enabled", "expected true or false, got 1"),
    ("[td]\nr_rad_s2 = [1.0, 2.0]\n", "td.r_rad_s2", "expected a list of 3 numbers"),
    ("[td]\nr_rad_s2 = 3.0\n", "td.r_rad_s2", "expected a list of 3 numbers"),
    ("[td]\nr_rad_s2 = [1.0, 0.0, 2.0]\n", "td.r_rad_s2", "every value must be > 0"),
    ("[fhs]\nlambda1 = [1.0, \"x\", 2.0]\n", "fhs.lambda1", "expected a number"),
    ("[schedule]\nsubsteps = 2.5\n", "schedule.substeps", "expected an integer"),
])
def test_wrong_type_names_key_and_value(tmp_path, text, key, problem):
    path = write(tmp_path, text)
    err = load_error(path)
    assert (err.source, err.key) == (str(path), key)
    assert problem in err.problem


def test_unknown_key_is_an_error_with_a_suggestion(tmp_path):
    path = write(tmp_path, "[srs]\nalhpa = 1.0\n")
    err = load_error(path)
    assert (err.source, err.key) == (str(path), "srs.alhpa")
    assert err.problem == "unknown key (did you mean srs.alpha?)"


def test_unknown_section_is_an_error(tmp_path):
    err = load_error(write(tmp_path, "[sliding]\nalpha = 1.0\n"))
    assert err.key == "sliding.alpha"
    assert err.problem.startswith("unknown key")


def test_overrides_are_validated_and_named_set(tmp_path):
    err = load_error(None, {"controller.srs.p": 71})
    assert (err.source, err.key) == ("--set", "srs.p")
    assert "violates bound 1 < p/q < 2" in err.problem
    err = load_error(None, {"srs.nope": 1})
    assert (err.source, err.key) == ("--set", "srs.nope")
    cfg = load_controller_config(None, {"controller.srs.k1": 0.25})
    assert cfg["srs.k1"] == 0.25


def test_malformed_and_missing_files(tmp_path):
    err = load_error(write(tmp_path, "[srs\nalpha = 1\n"))
    assert err.key == "(syntax)" and "malformed TOML" in err.problem
    missing = tmp_path / "nope.toml"
    err = load_error(missing)
    assert (err.source, err.key, err.problem) == (str(missing), "(file)", "file not found")


def test_a_per_joint_bound_names_the_offending_element(tmp_path):
    path = write(tmp_path, "[beso]\ngamma_max = [0.5, 11.0, 0.0]\n")
    err = load_error(path)
    assert (err.source, err.key) == (str(path), "beso.gamma_max")
    assert err.problem == "value 11.0 violates bound >= 0 and <= 10"


def test_a_per_joint_value_needs_all_three_joints(tmp_path):
    err = load_error(write(tmp_path, "[beso]\ngamma_max = 0.5\n"))
    assert err.key == "beso.gamma_max" and "list of 3 numbers" in err.problem
