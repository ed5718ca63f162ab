"""Fuzzing the configuration loaders: random TOML-ish text and random values for the
schemas' keys give either a valid configuration or one ConfigError naming the file (or
--set) and the key -- never another exception, never a multi-line message."""
import math
import string

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hdfra_rt.config.controller import CONTROLLER_SCHEMA, load_controller_config
from hdfra_rt.errors import ConfigError
from hdfra_rt.safety.config import SAFETY_SCHEMA, load_safety_config

plant_params = pytest.importorskip("hil.plant.params")

FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

LOADERS = {
    "controller": (load_controller_config, CONTROLLER_SCHEMA),
    "plant": (plant_params.load_plant_params, plant_params.PLANT_SCHEMA),
    "safety": (load_safety_config, SAFETY_SCHEMA),
}

text_chars = st.characters(blacklist_categories=("Cs",))
toml_fragments = st.sampled_from(["[", "]", "=", "\"", "'", "\n", "[[", "]]", " ", ".", ",", "{", "}",
                                  "#", "true", "1e309", "nan", "inf", "-", "0x", "\\u"])
scalars = st.one_of(
    st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(string.ascii_letters, max_size=8),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4), st.dictionaries(
    st.text(string.ascii_lowercase, min_size=1, max_size=5), scalars, max_size=2))


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"


def check_only_config_error(load, path):
    try:
        load(path)
    except ConfigError as exc:
        msg = str(exc)
        assert str(path) in msg and exc.key, msg
        assert "\n" not in msg.strip() or "(syntax)" in msg, msg
        return "error"
    return "ok"


@pytest.mark.parametrize("which", sorted(LOADERS))
@FUZZ
@given(text=st.lists(st.one_of(toml_fragments, st.text(text_chars, max_size=6)), max_size=30).map("".join))
def test_random_text(tmp_path_factory, which, text):
    load, _ = LOADERS[which]
    path = tmp_path_factory.mktemp("fz") / "c.toml"
    path.write_text(text, encoding="utf-8")
    check_only_config_error(load, path)


@pytest.mark.parametrize("which", sorted(LOADERS))
@FUZZ
@given(data=st.data())
def test_random_values_for_schema_keys(tmp_path_factory, which, data):
    load, schema = LOADERS[which]
    keys = [f.key for f in schema.fields]
    picked = data.draw(st.lists(st.sampled_from(keys + ["bogus.key", "x"]), min_size=1, max_size=4, unique=True))
    lines = []
    for key in picked:
        lines.append(f"{key} = {toml_value(data.draw(values))}")
    path = tmp_path_factory.mktemp("fz") / "c.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    try:
        load(path)
    except ConfigError as exc:
        # the key is named (a dotted key of the file, a rule's key, or the syntax marker)
        assert str(path) in str(exc)
        assert exc.key in picked or exc.key in keys or exc.key == "(syntax)" or \
            any(exc.key.startswith(k + ".") or k.startswith(exc.key) for k in picked), str(exc)


@pytest.mark.parametrize("which", sorted(LOADERS))
@FUZZ
@given(data=st.data())
def test_random_overrides(which, data):
    load, schema = LOADERS[which]
    keys = [f.key for f in schema.fields]
    key = data.draw(st.sampled_from(keys))
    value = data.draw(values)
    try:
        load(None, {key: value})
    except ConfigError as exc:
        assert "\n" not in str(exc)
        assert exc.source in ("--set",) or exc.source.endswith(".toml")


@pytest.mark.parametrize("which", sorted(LOADERS))
def test_non_utf8_file_is_a_config_error(tmp_path, which):
    load, _ = LOADERS[which]
    path = tmp_path / "c.toml"
    path.write_bytes(b"\xff\xfe[limits]\n")
    check_only_config_error(load, path)
