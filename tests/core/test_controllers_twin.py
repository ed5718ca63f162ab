"""The compiled controllers (controllers.pyx) and their pure-Python twins
(pyref_controllers.py) agree.

* the nominal model terms the twin generates from the C headers at import time equal
  the compiled ones (G1, Phi1 against nominal.NominalView; the 5x5 mass matrix against
  the plant's own compiled mass matrix from the same generator, with the plant's
  parameter vector);
* the header translator handles the C constructs that mean something else in Python
  (int / int) and refuses what it does not know;
* on a closed loop on the real plant (0.3 s, default bus schedule, paper trajectory)
  driven by the compiled controller, the twin fed the very same measurements gives the
  same currents, statuses and diagnostics (to 1e-9 relative of each field's scale; on
  this machine they are in fact bit-identical).
"""
import math

import numpy as np
import pytest

from hil.recording import record_closed_loop
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.core import controllers as C
from hdfra_rt.core import pyref_controllers as P
from hdfra_rt.core.nominal import NominalView

RTOL = 1e-9
KEY_DIAG = ("xd", "xd_dot", "xd_ddot", "gamma_hat", "gamma_dot_hat", "x3_hat", "x3_law", "nu", "s", "torque_ref_nm",
            "torque_meas_nm", "d1_hat", "current_a", "modal_hat", "modal_dot_hat", "torque_sfs_nm", "t_s")


@pytest.fixture(scope="module")
def cfg():
    return load_controller_config()


# ---------------------------------------------------------------- generated nominal model
def test_twin_diag_layout_is_the_compiled_one():
    assert P.DIAG_FIELDS == C.DIAG_FIELDS
    assert P.DIAG_SIZE == C.DIAG_SIZE
    assert P.diag_slices() == C.diag_slices()


def test_rigid_model_matches_compiled(cfg):
    nv, pn = NominalView(cfg), P.PyNominal(cfg)
    rng = np.random.default_rng(3)
    for _ in range(2000):
        g = rng.uniform(-3.0, 3.0, 3)
        gd = rng.uniform(-5.0, 5.0, 3)
        G, Phi = nv.rigid(g, gd)
        G2, Phi2 = pn.rigid(g.tolist(), gd.tolist())
        np.testing.assert_allclose(np.reshape(G2, (3, 3)), G, rtol=1e-13, atol=1e-9)
        np.testing.assert_allclose(Phi2, Phi, rtol=1e-13, atol=1e-9)


def test_mass_matrix_matches_plant_generator():
    from hil.plant.integrator import CompiledPlant
    from hil.plant.params import load_plant_params

    params = load_plant_params()
    plant = CompiledPlant(params)
    prm = params.arm_vector().tolist()
    rng = np.random.default_rng(5)
    for _ in range(500):
        q = rng.uniform(-1.0, 1.0, 5) * np.array([3.0, 1.5, 1.5, 0.05, 0.01])
        D = np.reshape(P.nominal_arm_mass_matrix(q.tolist(), prm), (5, 5))
        np.testing.assert_allclose(D, plant.mass_matrix(q), rtol=1e-13, atol=1e-9)
        np.testing.assert_array_equal(D, D.T)


def test_hydraulic_coefficients_match_compiled(cfg):
    nv, pn = NominalView(cfg), P.PyNominal(cfg)
    rng = np.random.default_rng(7)
    names = ("arm", "A", "B", "C_pos", "C_neg", "torque_nm")
    for _ in range(500):
        j = int(rng.integers(3))
        gamma, pa, pb = rng.uniform(-1.5, 1.5), rng.uniform(0.0, 29e6), rng.uniform(0.0, 29e6)
        ref = nv.hydraulics(j, gamma, pa, pb)
        got = P.hyd_coeffs(pn, j, gamma, pa, pb)
        for name, value in zip(names, got):
            assert math.isclose(value, ref[name], rel_tol=1e-13, abs_tol=1e-12), (name, j, gamma, pa, pb)


def test_header_translator_c_semantics(tmp_path):
    h = tmp_path / "t.h"
    h.write_text("""
/* comment with const double x = 1; */
static inline void f(const double *q, const double *prm, double *out)
{
    const double a = q[0];
    const double b = 1/2*a + 7/2 + (-7)/2;
    const double c = (1.0/3.0)*pow(a, 3) + pow(a, 2);
    const double d = -1.0/2.0*prm[0]*a + 2*a;
    out[0] = b;
    out[1] = c;
    out[2] = d;
    out[3] = 0;
    out[4] = out[2];
}
""")
    f = P.load_c_header(h)["f"]
    out = f([3.0], [4.0])
    # C: 1/2 == 0, 7/2 == 3, (-7)/2 == -3 (truncation, not floor)
    assert out[0] == 0.0
    assert out[1] == (1.0 / 3.0) * math.pow(3.0, 3) + 3.0 * 3.0
    assert out[2] == -1.0 / 2.0 * 4.0 * 3.0 + 2 * 3.0
    assert out[3] == 0.0 and type(out[3]) is float
    assert out[4] == out[2]


@pytest.mark.parametrize("stmt", ["out[0] = q[0] > 1 ? 1 : 2;", "out[0] = q[0] % 2;", "out[0] = foo(q[0]);",
                                  "out[0] = y;", "double z = 1;", "out[0] = q[i];"])
def test_header_translator_refuses_unknown_c(tmp_path, stmt):
    h = tmp_path / "t.h"
    h.write_text("static inline void f(const double *q, double *out)\n{\n    " + stmt + "\n}\n")
    with pytest.raises((ValueError, SyntaxError)):
        P.load_c_header(h)


def test_header_translator_refuses_unassigned_outputs(tmp_path):
    h = tmp_path / "t.h"
    h.write_text("static inline void f(const double *q, double *out)\n{\n    out[1] = q[0];\n}\n")
    with pytest.raises(ValueError, match="never assigned"):
        P.load_c_header(h)


def test_the_real_headers_are_translated():
    # every function of both headers, the ones the controllers use among them
    assert {"nominal_G1", "nominal_Phi1"} <= set(P._RIGID)
    assert "arm_mass_matrix" in P._ARM
    assert len(P.nominal_G1([0.1, 0.2, 0.3], [1.0] * 24)) == 9
    assert len(P.nominal_arm_mass_matrix([0.1, 0.2, 0.3, 0.0, 0.0], [1.0] * 24)) == 25


# ---------------------------------------------------------------- closed loop
def _assert_close(name, a, b):
    scale = max(float(np.max(np.abs(a))), 1e-300)
    err = float(np.max(np.abs(a - b)))
    assert err <= RTOL * scale, f"{name}: max |compiled - python| = {err:.3e} (scale {scale:.3e})"


CASES = {
    "cc": ("cc", {}, {}),
    "cc-sfs-measured-torque": ("cc", {"sfs.enabled": True, "fhs.use_observer_state": False,
                                      "fhs.velocity_feedforward_weight": 0.5}, {}),
    # encoders every substep (the observer runs at 1 ms) / every third major cycle (the
    # observer predicts without a sample at the cycles in between)
    # the observer's prediction from the measured torque on every joint / on none
    "cc-measured-torque-all-joints": ("cc", {"beso.measured_torque_weight": [1.0, 1.0, 0.5]}, {}),
    "cc-reference-torque": ("cc", {"beso.measured_torque_weight": [0.0, 0.0, 0.0]}, {}),
    "cc-encoders-every-substep": ("cc", {}, {"encoder_every": 1, "encoder_phase": 0}),
    # the torque sample predicted over its age (pressures every other substep, and every
    # third: ages of one and two substeps), on the measurement and on the SMO's estimate
    "cc-torque-predicted": ("cc", {"fhs.predict_sample_age": True}, {}),
    "cc-torque-predicted-smo-state": ("cc", {"fhs.predict_sample_age": True, "fhs.use_observer_state": True},
                                      {"pressure_every": 3}),
    "cc-encoder-missing": ("cc", {}, {"encoder_every": 30}),
    "adrc": ("adrc", {}, {}),
    "adrc-encoder-missing": ("adrc", {}, {"encoder_every": 30}),
    "pid": ("pid", {}, {}),
    # the paper's forms of the blocks (switches of the shipped controllers), on the arm
    "cc-paper-td-beso": ("cc", {"td.form": "paper", "beso.form": "paper", "beso.measured_torque_weight": [0.0] * 3,
                                "beso.gamma_max": [0.6, 0.6, 0.6], "srs.rigid_feedforward": False}, {}),
    "cc-paper-beso-encoder-missing": ("cc", {"beso.form": "paper", "beso.measured_torque_weight": [0.0] * 3},
                                      {"encoder_every": 30}),
    "cc-paper-sfs-fhs": ("cc", {"sfs.enabled": True, "sfs.form": "paper", "sfs.mode_gain": [1.0, 1.0],
                                "fhs.integral": False, "fhs.disturbance_feedforward": False,
                                "fhs.torque_unit": "newton_metre"}, {}),
    "cc-paper-sfs-one-mode": ("cc", {"sfs.enabled": True, "sfs.form": "paper", "sfs.mode_gain": [1.0, 0.0]}, {}),
    "adrc-paper-beso": ("adrc", {"beso.form": "paper", "beso.measured_torque_weight": [0.0] * 3}, {}),
    "pid-paper": ("pid", {"td.form": "paper", "pid.reference": "trajectory"}, {}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_twin(case):
    from hil.transports.direct import SensorModel

    name, overrides, sensor_kw = CASES[case]
    cfg = load_controller_config(overrides=overrides or None)
    comp, py = C.make_controller(name, cfg), P.make_py_controller(name, cfg)
    sensors = SensorModel(substeps=cfg.substeps, gauge_positions_m=tuple(cfg["nominal.gauge_positions_m"]),
                          **sensor_kw) if sensor_kw else None
    rec = record_closed_loop(comp, cfg, duration_s=0.3, shadows=(py,), sensors=sensors)
    np.testing.assert_array_equal(rec["status"], rec["shadow_status"][0])
    _assert_close("current", rec["current"], rec["shadow_current"][0])
    assert np.max(np.abs(rec["current"])) > 1e-3          # the loop really did something
    dc, dp = rec["diag"], rec["shadow_diag"][0]
    for key in KEY_DIAG:
        s = C.diag_slices()[key]
        _assert_close(key, dc[:, s], dp[:, s])
    if overrides.get("sfs.enabled"):
        # the SFS law (and so the N3 coupling from the generated mass matrix) was active
        assert np.max(np.abs(dc[:, C.diag_slices()["torque_sfs_nm"]])) > 0.0
    # the final diagnostics dict has the same keys and values
    dcomp, dpy = comp.diagnostics(), py.diagnostics()
    assert dcomp.keys() == dpy.keys()
    for k in dcomp:
        _assert_close(k, dcomp[k], dpy[k])


@pytest.mark.parametrize("name", ["cc", "adrc"])
def test_sample_time_compensation_twin(name):
    """SYNCs told late by up to 0.8 ms (encoders every substep, so every law step sees one):
    the twin moves the samples back to the grid as the compiled controller does, and the
    compensation really acts (the currents differ from the run told nothing)."""
    from hil.transports.direct import SensorModel

    cfg = load_controller_config()
    late = np.random.default_rng(5).uniform(0.0, 0.8e-3, 300)
    sensors = dict(substeps=cfg.substeps, gauge_positions_m=tuple(cfg["nominal.gauge_positions_m"]),
                   encoder_every=1, encoder_phase=0)
    comp, py = C.make_controller(name, cfg), P.make_py_controller(name, cfg)
    rec = record_closed_loop(comp, cfg, duration_s=0.3, shadows=(py,), sensors=SensorModel(**sensors),
                             sample_late_s=late)
    _assert_close("current", rec["current"], rec["shadow_current"][0])
    for key in KEY_DIAG:
        s = C.diag_slices()[key]
        _assert_close(key, rec["diag"][:, s], rec["shadow_diag"][0][:, s])
    told_nothing = record_closed_loop(C.make_controller(name, cfg), cfg, duration_s=0.3,
                                      sensors=SensorModel(**sensors))
    assert np.max(np.abs(rec["current"] - told_nothing["current"])) > 1e-4


class _Tandem:
    """The compiled controller in the loop, its twin fed the very same measurements."""

    def __init__(self, comp, py):
        self.comp, self.py = comp, py
        self.rows = []

    def set_reference(self, table, dt):
        self.comp.set_reference(table, dt)
        self.py.set_reference(table, dt)

    def activate(self, meas, k0=0):
        self.comp.activate(meas, k0)
        self.py.activate(meas, k0)

    def step_arrays(self, pos, pa, pb, strain, fresh, out, vel=None, sample_late_s=0.0):
        status = self.comp.step_arrays(pos, pa, pb, strain, fresh, out, vel, sample_late_s)
        shadow = np.zeros(3)
        shadow_status = self.py.step_arrays(pos, pa, pb, strain, fresh, shadow, vel, sample_late_s)
        dc, dp = np.zeros(C.DIAG_SIZE), np.zeros(C.DIAG_SIZE)
        self.comp.diag_into(dc)
        self.py.diag_into(dp)
        self.rows.append((status, shadow_status, out.copy(), shadow, dc, dp))
        return status

    def diag_into(self, buf):
        self.comp.diag_into(buf)


@pytest.mark.parametrize("name,overrides", [
    ("cc", {"td.r_rad_s2": [50.0, 50.0, 50.0]}),     # a TD that moves: the laws are exercised
    ("pid", {}),
])
def test_paper_scheme_on_the_paper_plant_twin(name, overrides):
    """--config paper on --plant paper (eq. 15 nominal model, N m FHS, SFS of eqs. 56-57,
    eq. 40 on the measured velocity) through the ideal loop: the twin agrees."""
    from hil.plant.params import load_plant_params
    from hil.scenarios import get_scenario
    from hil.transports.ideal import run_direct_ideal

    cfg = load_controller_config("paper", overrides)
    tandems = []

    def factory(n, c):
        tandems.append(_Tandem(C.make_controller(n, c), P.make_py_controller(n, c)))
        return tandems[-1]

    # 1.02 s: the run's summary takes its settled metrics from t = 1 s
    run_direct_ideal(name, get_scenario("paper-nominal-rest"), load_plant_params("paper"), cfg, duration_s=1.02,
                     controller_factory=factory)
    rows = tandems[0].rows
    status, shadow_status, cur, shadow, dc, dp = (np.array(x) for x in zip(*rows))
    np.testing.assert_array_equal(status, shadow_status)
    _assert_close("current", cur, shadow)
    assert np.max(np.abs(cur)) > 1e-2                      # amperes of flow current
    for key in KEY_DIAG:
        s = C.diag_slices()[key]
        _assert_close(key, dc[:, s], dp[:, s])


def test_make_py_controller_names(cfg):
    assert isinstance(P.make_py_controller("cc", cfg), P.PyCompositeController)
    assert isinstance(P.make_py_controller("adrc", cfg), P.PyADRCController)
    assert isinstance(P.make_py_controller("pid", cfg), P.PyPIDController)
    with pytest.raises(ValueError, match="unknown controller"):
        P.make_py_controller("lqr", cfg)


def test_paper_td_inside_the_controller_is_the_td_block():
    """td.form = paper: the CC's reference is the compiled TD block of eqs. 35-37 run on the
    reference position alone at the major cycle (golden: the block, not the twin)."""
    from hdfra_rt.core import blocks

    cfg = load_controller_config(overrides={"td.form": "paper", "td.r_rad_s2": [20.0, 8.0, 8.0]})
    rec = record_closed_loop(C.make_controller("cc", cfg), cfg, duration_s=0.3)
    sl = C.diag_slices()
    tds = [blocks.TD(r, cfg.major_period_s, cfg["td.h0_s"]) for r in cfg["td.r_rad_s2"]]
    for j, td in enumerate(tds):
        td.seed(rec["meas0"]["joint_pos_rad"][j], 0.0)
    table = rec["table"]                        # row k: the reference at substep k
    srs = [0] + [k for k in range(1, len(rec["t"])) if k % cfg.substeps == 1]
    for k in srs:
        x1 = [td.x1 for td in tds]
        x2 = [td.x2 for td in tds]
        for j, td in enumerate(tds):
            td.step(table[k, j, 0])
        np.testing.assert_array_equal(rec["diag"][k, sl["xd"]], x1)
        np.testing.assert_array_equal(rec["diag"][k, sl["xd_dot"]], x2)
        np.testing.assert_array_equal(rec["diag"][k, sl["xd_ddot"]], [td.fh for td in tds])
