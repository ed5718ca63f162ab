"""The fixed-step RK4 plant against solve_ivp (Radau, rtol 1e-10) over 2 s.

Profile: the rest state's hold currents plus 3/2/2 mA sinusoids (1/1.5/2 Hz): spools
up to ~240 um (24x the null underlap), the joints moving by up to 0.23 rad and a chamber of
joint 2 drained down to the cavitation floor, so the orifice regularisation, the
underlap edges and the pressure-floor model are all exercised. Every joint is compared
after every 1 ms substep.
"""
from __future__ import annotations

import numpy as np
import pytest

from hil.bench.plant import current_profile
from hil.plant.integrator import CompiledPlant
from hil.plant.model import reference_trajectory

SUBSTEP = 1e-3
N = 2000


@pytest.fixture(scope="module")
def runs(params, rest_home):
    currents = current_profile(rest_home.hold_current_a, N)
    plant = CompiledPlant(params)
    plant.set_state(rest_home.y)
    fixed = np.empty((N, 19))
    for k in range(N):
        plant.step(currents[k], SUBSTEP)
        fixed[k] = plant.get_state()
    ref = reference_trajectory(params, rest_home.y, lambda k: currents[k], N, SUBSTEP)
    return fixed, ref


def test_profile_is_non_trivial(runs, params):
    fixed, _ = runs
    assert np.ptp(fixed[:, 0]) > 0.2 and np.ptp(fixed[:, 1]) > 0.05 and np.ptp(fixed[:, 2]) > 0.05
    assert np.abs(fixed[:, 10:13]).max() > 2e-4                      # spool well past the underlap
    assert fixed[:, 13:19].min() < params["hydraulics.pressure_floor_pa"] * 1.5   # floor reached


def test_fixed_step_matches_solve_ivp_within_1e6_rad(runs):
    fixed, ref = runs
    err = np.abs(fixed[:, :3] - ref[:, :3])
    assert err.max() < 1e-6, f"max |fixed - solve_ivp| per joint {err.max(axis=0)} rad"
    # the modal coordinates too (m)
    assert np.abs(fixed[:, 3:5] - ref[:, 3:5]).max() < 1e-6


def test_reference_respects_the_pressure_limits(runs, params):
    _, ref = runs
    lo, hi = params["hydraulics.pressure_floor_pa"], params["hydraulics.relief_pressure_pa"]
    assert ref[:, 13:19].min() > lo - 1.0 and ref[:, 13:19].max() < hi + 1.0


def test_step_and_run_profile_are_identical(params, rest_home):
    currents = current_profile(rest_home.hold_current_a, 300)
    a, b = CompiledPlant(params), CompiledPlant(params)
    a.set_state(rest_home.y)
    b.set_state(rest_home.y)
    out = np.zeros((300, 5))
    a.run_profile(currents, SUBSTEP, out)
    for k in range(300):
        b.step(currents[k], SUBSTEP)
        assert np.array_equal(b.q, out[k])
    assert np.array_equal(a.get_state(), b.get_state())
    assert abs(a.t - 0.3) < 1e-12 and abs(b.t - 0.3) < 1e-12


def test_step_rejects_a_non_multiple(params):
    plant = CompiledPlant(params)
    with pytest.raises(ValueError, match="multiple"):
        plant.step(np.zeros(3), 1.5e-4)


def test_advance_by_a_multiple_is_step(params, rest_home):
    currents = current_profile(rest_home.hold_current_a, 50)
    a, b = CompiledPlant(params), CompiledPlant(params)
    a.set_state(rest_home.y)
    b.set_state(rest_home.y)
    for k in range(50):
        a.advance(currents[k], SUBSTEP)
        b.step(currents[k], SUBSTEP)
    assert np.array_equal(a.get_state(), b.get_state())


def test_advance_lands_on_arbitrary_times_within_1e6_rad_of_the_reference(runs, params, rest_home):
    """The real-time simulator integrates to each frame's arrival: every substep split at
    an off-grid instant (0.37 ms, then 0.63 ms: a step of h = 0.2 ms and a shorter one in
    each piece) stays on the reference trajectory as closely as whole steps do."""
    _fixed, ref = runs
    currents = current_profile(rest_home.hold_current_a, N)
    plant = CompiledPlant(params)
    plant.set_state(rest_home.y)
    split = np.empty((N, 19))
    for k in range(N):
        plant.advance(currents[k], 0.37e-3)
        plant.advance(currents[k], SUBSTEP - 0.37e-3)
        split[k] = plant.get_state()
    assert abs(plant.t - N * SUBSTEP) < 1e-9
    assert np.max(np.abs(split[:, :3] - ref[:, :3])) < 1e-6


def test_advance_rejects_a_non_positive_interval(params):
    plant = CompiledPlant(params)
    with pytest.raises(ValueError, match="positive"):
        plant.advance(np.zeros(3), 0.0)
