"""Bad plant parameter files fail with one line naming the key and the file."""
from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys

import pytest

from hdfra_rt.errors import ConfigError
from hil.plant.params import DEFAULT_PLANT_FILE, load_plant_params

ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_TEXT = DEFAULT_PLANT_FILE.read_text()


def _edit(text: str, key_line: str, new: str | None) -> str:
    """Replace (or delete, new=None) the line starting with `key_line` (first match)."""
    pat = re.compile(rf"^{re.escape(key_line)}\b.*$", re.M)
    assert pat.search(text), key_line
    return pat.sub("" if new is None else new, text, count=1)


CASES = {
    "missing": (lambda t: _edit(t, "bulk_modulus_pa", None), "hydraulics.bulk_modulus_pa", "missing"),
    "wrong_type": (lambda t: _edit(t, "bulk_modulus_pa", 'bulk_modulus_pa = "7e8"'),
                   "hydraulics.bulk_modulus_pa", "expected a number"),
    "negative_bulk": (lambda t: _edit(t, "bulk_modulus_pa", "bulk_modulus_pa = -7e8"),
                      "hydraulics.bulk_modulus_pa", "bound"),
    "supply_below_return": (lambda t: _edit(t, "supply_pressure_pa", "supply_pressure_pa = 0.2e6"),
                            "hydraulics.supply_pressure_pa", "exceed the return"),
    "unknown": (lambda t: t.replace("[hydraulics]\n", "[hydraulics]\nbulk_modulus = 7e8\n"),
                "hydraulics.bulk_modulus", "unknown key"),
    "malformed": (lambda t: _edit(t, "bulk_modulus_pa", "bulk_modulus_pa = = 7e8"), "(syntax)", "malformed TOML"),
    "nan": (lambda t: _edit(t, "link3_density_kg_m", "link3_density_kg_m = nan"),
            "arm.link3_density_kg_m", "not finite"),
    "zero_length": (lambda t: _edit(t, "link3_length_m", "link3_length_m = 0.0"), "arm.link3_length_m", "bound"),
    "bad_triangle": (lambda t: _edit(t, "max_length_m", "max_length_m = 1.5"), "cylinder2.max_length_m", "must equal"),
    "bool_for_float": (lambda t: _edit(t, "payload_mass_kg", "payload_mass_kg = true"),
                       "arm.payload_mass_kg", "expected a number"),
}


@pytest.fixture(params=sorted(CASES))
def bad_file(request, tmp_path):
    make, key, problem = CASES[request.param]
    path = tmp_path / f"{request.param}.toml"
    path.write_text(make(DEFAULT_TEXT))
    return path, key, problem


def test_default_file_loads_and_a_complete_copy_too(tmp_path):
    p = tmp_path / "copy.toml"
    p.write_text(DEFAULT_TEXT)
    a, b = load_plant_params(), load_plant_params(p)
    assert a.values == b.values


def test_bad_file_raises_one_line_naming_key_and_file(bad_file):
    path, key, problem = bad_file
    with pytest.raises(ConfigError) as info:
        load_plant_params(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg and key in msg and problem in msg
    assert msg.startswith(f"{path}: {key}: ")


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=re.escape(str(path))):
        load_plant_params(path)


@pytest.mark.parametrize("key,value,problem", [
    ("plant.bulk_modulus", -1.0, "hydraulics.bulk_modulus_pa: value"),
    ("plant.supply_pressure", 1e5, "supply pressure must exceed"),
    ("plant.no_such_key", 1.0, "unknown key"),
    ("integrator.step_s", 1.0, "integrator.step_s: value"),
])
def test_bad_override_names_set_and_key(key, value, problem):
    with pytest.raises(ConfigError) as info:
        load_plant_params(overrides={key: value})
    msg = str(info.value)
    assert msg.startswith("--set: ") and problem in msg and "\n" not in msg


def test_aliases():
    p = load_plant_params(overrides={"plant.payload_mass": 3.0, "bulk_modulus": 1e9, "plant.supply_pressure": 21e6})
    assert p["arm.payload_mass_kg"] == 3.0
    assert p["hydraulics.bulk_modulus_pa"] == 1e9
    assert p["hydraulics.supply_pressure_pa"] == 21e6


def test_cli_bad_file_exits_2_with_one_line(bad_file, capsys):
    from hil.cli import main

    path, key, _ = bad_file
    assert main(["model-info", "--plant", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("error: ") and str(path) in err[0] and key in err[0]


def test_cli_bad_set_exits_2(capsys):
    from hil.cli import main

    assert main(["model-info", "--set", "plant.bulk_modulus=-3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --set: hydraulics.bulk_modulus_pa")
    assert main(["model-info", "--set", "novalue"]) == 2
    assert capsys.readouterr().err.startswith("error: --set: novalue: expected KEY=VALUE")


def test_cli_subprocess_one_line(tmp_path):
    """`python -m hil model-info --plant bad.toml`: exit 2, exactly one stderr line."""
    path = tmp_path / "bad.toml"
    path.write_text(_edit(DEFAULT_TEXT, "bulk_modulus_pa", "bulk_modulus_pa = -7e8"))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "hil", "model-info", "--plant", str(path)],
                          capture_output=True, text=True, env=env, cwd=str(tmp_path), timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"error: {path}: hydraulics.bulk_modulus_pa: value -700000000.0 violates bound > 0 and <= 1e+10"]
    assert proc.stdout == ""
