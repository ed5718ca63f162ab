"""Fuzzing the two inputs users type most: trajectory expressions and --set values.

Whatever the text, `hdfra-hil run` either refuses it with one `error:` line and exit 2,
or accepts it and reaches the simulation (stubbed here: the work itself is not what is
tested). Never a traceback, never another exit code, never a hang (a power tower like
9**9**9**9 is among the examples)."""
from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hil.harness
from hdfra_rt.config.controller import CONTROLLER_SCHEMA
from hil.plant.params import PLANT_SCHEMA

from .conftest import error_lines, run_cli


class ReachedTheWork(BaseException):
    """Raised by the stubbed simulation: every check before the work passed."""


def _stop(*_args, **_kwargs):
    raise ReachedTheWork


def _outcome(argv, capsys) -> str:
    try:
        rc, _out, err = run_cli("hdfra-hil", argv, capsys)
    except ReachedTheWork:
        capsys.readouterr()
        return "accepted"
    assert "Traceback" not in err, err
    assert rc == 2, err
    lines = error_lines(err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return "refused"


NAMES = ["t", "pi", "e", "sin", "cos", "tan", "exp", "sqrt", "tanh", "arctan", "sinh", "cosh", "x", "__import__",
         "open", "abs", "lambda"]
numbers = st.one_of(st.integers(-10**30, 10**30).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["0", "1", "0.5", "9", "1e999", "1e-999", "0x10", "1_000", "nan", "inf"]))
atoms = st.one_of(numbers, st.sampled_from(NAMES), st.text(max_size=6))


def _combine(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**", "//", "%", "@", ",", " if 1 else "]),
                  children).map(lambda x: f"({x[0]}{x[1]}{x[2]})"),
        st.tuples(st.sampled_from(["-", "+", "not ", "~"]), children).map(lambda x: x[0] + x[1]),
        st.tuples(st.sampled_from(NAMES), st.lists(children, max_size=3)).map(lambda x: f"{x[0]}({','.join(x[1])})"),
        st.tuples(children, st.sampled_from([".real", "[0]", "()", ""])).map("".join),
    )


expressions = st.recursive(atoms, _combine, max_leaves=12)


@pytest.fixture
def stub_simulation(monkeypatch):
    monkeypatch.setattr(hil.harness, "run_direct", _stop)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(joints=st.lists(expressions, min_size=1, max_size=4))
def test_any_trajectory_expression_is_refused_in_one_line_or_accepted(joints, capsys, stub_simulation):
    _outcome(["run", "--duration", "1.05", "--trajectory", ";".join(joints)], capsys)


def test_the_fuzzer_reaches_both_outcomes(capsys, stub_simulation):
    """A test that always refuses proves nothing: a valid trajectory reaches the work."""
    assert _outcome(["run", "--duration", "1.05", "--trajectory", "0.5*sin(t);0;0"], capsys) == "accepted"
    assert _outcome(["run", "--duration", "1.05", "--trajectory", "9**9**9**9;0;0"], capsys) == "refused"


KEYS = ([f"controller.{f.key}" for f in CONTROLLER_SCHEMA.fields] + [f"plant.{f.key}" for f in PLANT_SCHEMA.fields]
        + ["plant.bulk_modulus", "payload_mass", "nokey", "controller.", "", "a.b.c"])
values = st.one_of(
    numbers, st.booleans().map(lambda b: str(b).lower()), st.text(max_size=12),
    st.lists(numbers, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
    st.sampled_from(["[1, 'a']", "{a = 1}", "\"str\"", "[[1]]", "1979-05-27", "[nan, nan, nan]", "-0.0"]))


@pytest.fixture
def stub_case(monkeypatch):
    import hil.commands.run

    monkeypatch.setattr(hil.commands.run, "run_case", _stop)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(KEYS), value=values)
def test_any_set_value_is_refused_in_one_line_or_accepted(key, value, capsys, stub_case):
    _outcome(["run", "--set", f"{key}={value}"], capsys)


def test_set_reaches_both_outcomes(capsys, stub_case):
    assert _outcome(["run", "--set", "controller.srs.k1=1.2"], capsys) == "accepted"
    assert _outcome(["run", "--set", "controller.srs.k1=1e30"], capsys) == "refused"
