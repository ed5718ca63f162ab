"""The campaign TOML files are validated like every TOML here: one ConfigError naming
the file and the key, before any case runs."""
import numpy as np
import pytest

from hdfra_rt.errors import ConfigError
from hil.campaigns.sampling import plan, unit_points
from hil.campaigns.spec import load_sweep_spec

from .conftest import TINY


def _spec(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_sweep_spec(str(p))


@pytest.mark.parametrize("edit,key,problem", [
    (("method = \"lhs\"", "method = \"sobol\""), "sampling.method", "not one of"),
    (("points = 3", "points = 3\nponts = 4"), "sampling.ponts", "unknown key (did you mean points?)"),
    (("low = 5.0e8", "low = -5.0e8"), "parameter[0].key", "refused by its owner"),
    (("key = \"plant.bulk_modulus\"", "key = \"plant.bulk_modulu\""), "parameter[0].key", "unknown plant key"),
    (("\"paper\", \"slow\"", "\"paper\", \"fast\""), "run.trajectories", "not defined"),
    (("values = [0.0, 0.03]", "values = [0.0, 1.5]"), "parameter[2].key", "refused by its owner"),
    (("distribution = \"loguniform\"", "distribution = \"gamma\""), "parameter[1].distribution", "not one of"),
    (("controllers = [\"cc\", \"pid\"]", "controllers = [\"cc\", \"lqr\"]"), "run.controllers", "not one of"),
    (("duration_s = 1.2", "duration_s = 0.5"), "run.duration_s", "below"),
])
def test_a_bad_spec_is_one_error_naming_the_key(tmp_path, edit, key, problem):
    with pytest.raises(ConfigError) as exc:
        _spec(tmp_path, TINY.replace(*edit, 1))
    assert exc.value.key == key and problem in exc.value.problem
    assert str(tmp_path / "s.toml") in str(exc.value)


def test_devices_parameters_need_the_direct_transport(tmp_path):
    with pytest.raises(ConfigError, match="need run.transport = direct"):
        _spec(tmp_path, TINY.replace("duration_s = 1.2", "duration_s = 1.2\ntransport = \"virtual\""))


def test_latin_hypercube_puts_one_point_in_each_bin_of_every_dimension():
    u = unit_points("lhs", 50, 4, 7)
    for d in range(4):
        assert sorted(np.floor(u[:, d] * 50).astype(int)) == list(range(50))


def test_the_plan_is_a_function_of_the_spec(tiny_spec):
    a, b = plan(tiny_spec), plan(tiny_spec)
    assert a == b
    assert [r["case"] for r in a] == list(range(6))
    assert [r["controller"] for r in a] == ["cc", "pid"] * 3
    # the controllers of a point meet the same arm
    assert a[0]["overrides"] == a[1]["overrides"] and a[0]["seed"] == a[1]["seed"]
    assert len({r["inputs_hash"] for r in a}) == 6
    other = plan(tiny_spec, seed=5)
    assert other[0]["overrides"] != a[0]["overrides"]


def test_a_relative_parameter_scales_each_key_from_its_nominal(tiny_spec):
    import json

    from hil.plant.params import load_plant_params

    nominal = load_plant_params()
    row = plan(tiny_spec)[0]
    plant = json.loads(row["overrides"])["plant"]
    scale = row["friction_scale"]
    assert 0.3 <= scale <= 2.0
    assert plant["motor.viscous_friction_nms_rad"] == pytest.approx(nominal["motor.viscous_friction_nms_rad"] * scale)
    assert plant["cylinder3.viscous_friction_ns_m"] == pytest.approx(nominal["cylinder3.viscous_friction_ns_m"] * scale)
    assert plant["hydraulics.bulk_modulus_pa"] == row["bulk_modulus"]


def test_the_example_spec_is_valid_and_about_200_cases():
    from pathlib import Path

    spec = load_sweep_spec(str(Path(__file__).parents[2] / "examples" / "robustness.toml"))
    assert 190 <= spec.cases <= 210
    assert {p.name for p in spec.parameters} >= {"bulk_modulus", "payload", "supply_pressure", "friction_scale",
                                                  "pressure_noise", "frame_loss"}
