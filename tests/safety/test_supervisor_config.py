"""The safety configuration: schema, defaults file, one-line errors naming key and file."""
import re
from pathlib import Path

import pytest

from .synth import BUS, profile
from hdfra_rt.errors import ConfigError
from hdfra_rt.safety.config import DEFAULT_SAFETY_FILE, SAFETY_SCHEMA, load_safety_config
from hdfra_rt.safety.supervisor import CTRL_BITS, Supervisor


def test_defaults_file_matches_schema_defaults():
    cfg = load_safety_config()
    assert dict(cfg.values) == SAFETY_SCHEMA.defaults()


@pytest.mark.parametrize("text, key", [
    ("[timeouts]\nencoder_s = 'fast'\n", "timeouts.encoder_s"),
    ("[timeouts]\nencoder_s = -1.0\n", "timeouts.encoder_s"),
    ("[timeouts]\nencoderr_s = 0.02\n", "timeouts.encoderr_s"),
    ("[limits]\nposition_min_rad = [0, 0]\n", "limits.position_min_rad"),
    ("[limits]\nposition_min_rad = [2.0, -1, -1]\n", "limits.position_min_rad"),
    ("[timeouts]\nencoder_lossy_s = 0.02\n", "timeouts.encoder_lossy_s"),
    ("[e2e]\nmax_errors = 1.5\n", "e2e.max_errors"),
    ("[timeouts\n", "(syntax)"),
])
def test_bad_files_name_key_and_file(tmp_path, text, key):
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_safety_config(f)
    msg = str(ei.value)
    assert "\n" not in msg and str(f) in msg and key in msg


def test_overrides_go_through_the_schema():
    cfg = load_safety_config(overrides={"safety.timeouts.encoder_s": 0.03})
    assert cfg["timeouts.encoder_s"] == 0.03
    with pytest.raises(ConfigError, match=r"--set: timeouts.encoder_s"):
        load_safety_config(overrides={"timeouts.encoder_s": "x"})


def test_timeout_not_above_period_refused(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[timeouts]\nencoder_s = 0.01\n")
    with pytest.raises(ConfigError, match="timeouts.encoder_s.*period"):
        Supervisor(str(f), profile=profile())


def test_ctrl_bits_match_the_controllers_pxd():
    text = (Path(__file__).parents[2] / "hdfra_rt/core/controllers.pxd").read_text()
    for name, value in CTRL_BITS.items():
        assert re.search(rf"{name}\s*=\s*{value}\b", text), name


def test_periods_come_from_the_schedule():
    p = Supervisor(profile=profile()).params()
    assert p["period_s"][:3] == [pytest.approx(0.01)] * 3
    assert p["period_s"][3] == pytest.approx(0.002)
    assert p["period_s"][7] == pytest.approx(0.02)
    p5 = Supervisor(profile=profile(), substeps=5, major_period_s=0.01, config=load_safety_config(
        overrides={"timeouts.pressure_s": 0.02, "timeouts.pressure_lossy_s": 0.02,
                   "timeouts.strain_s": 0.02, "timeouts.strain_lossy_s": 0.02})).params()
    assert p5["period_s"][3] == pytest.approx(0.004)
