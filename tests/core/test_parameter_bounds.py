"""Every numeric parameter of the controller, the plant and the safety supervisor has an
upper bound that makes physical sense (hdfra_rt/config/ceilings.py): 1e30 is refused at
load, naming the key, and so is an observer bandwidth its sample rate cannot realise."""
import math

import pytest

from hdfra_rt.config.ceilings import GAINS, PHYSICAL
from hdfra_rt.config.controller import CONTROLLER_SCHEMA, load_controller_config
from hdfra_rt.errors import ConfigError
from hdfra_rt.safety.config import SAFETY_SCHEMA
from hil.plant.params import PLANT_SCHEMA, load_plant_params

SCHEMAS = [CONTROLLER_SCHEMA, PLANT_SCHEMA, SAFETY_SCHEMA]
NUMERIC = ("float", "int", "floats", "ints")


@pytest.mark.parametrize("schema", SCHEMAS, ids=lambda s: s.name)
def test_every_numeric_field_has_a_finite_upper_bound_above_its_default(schema):
    for f in schema.fields:
        if f.kind not in NUMERIC:
            continue
        assert f.hi is not None and math.isfinite(f.hi), f.key
        defaults = f.default if isinstance(f.default, tuple) else (f.default,)
        assert all(d <= f.hi for d in defaults), f.key


def test_every_physical_ceiling_names_a_parameter():
    names = {f.key.rsplit(".", 1)[-1] for s in (CONTROLLER_SCHEMA, PLANT_SCHEMA) for f in s.fields}
    assert set(PHYSICAL) <= names
    assert set(GAINS) <= {f.key for f in CONTROLLER_SCHEMA.fields}


@pytest.mark.parametrize("key", ["beso.omega0_rad_s", "fhs.lambda3", "pid.kp_ma_rad", "nominal.link3_length_m",
                                 "nominal.bulk_modulus_pa", "srs.k_linear_1_s2"])
def test_a_controller_value_of_1e30_is_refused(key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ": value 1e\\+30 violates bound"):
        load_controller_config(None, {key: 1e30})


@pytest.mark.parametrize("key", ["arm.link3_bending_stiffness_nm2", "hydraulics.leakage_coefficient_m3_pa_s",
                                 "motor.displacement_m3_rad", "cylinder2.viscous_friction_ns_m"])
def test_a_plant_value_of_1e30_is_refused(key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_plant_params(None, {key: 1e30})


@pytest.mark.parametrize("overrides, key", [
    ({"beso.omega0_rad_s": 200.0}, "beso.omega0_rad_s"),          # x (1 + 0.6) = 320 > pi / 10 ms
    ({"adrc.omega0_rad_s": 320.0}, "adrc.omega0_rad_s"),
    ({"sfs.observer_omega_rad_s": 3200.0}, "sfs.observer_omega_rad_s"),   # pi / 1 ms = 3142
])
def test_an_observer_bandwidth_above_its_nyquist_rate_is_refused(overrides, key):
    with pytest.raises(ConfigError, match="Nyquist rate") as exc:
        load_controller_config(None, overrides)
    assert exc.value.key == key


def test_a_faster_schedule_allows_a_faster_observer():
    cfg = load_controller_config(None, {"schedule.major_period_s": 0.005, "beso.omega0_rad_s": 200.0})
    assert cfg["beso.omega0_rad_s"] == 200.0
