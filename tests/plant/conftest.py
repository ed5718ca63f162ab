"""Fixtures of the plant tests (issue 2). The compiled plant must be built in place:
HDFRA_EXT=hil.plant python3 setup.py build_ext --inplace"""
from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # plain `pytest` (without python -m) from anywhere
    sys.path.insert(0, str(ROOT))

pytest.importorskip("hil.plant.integrator", reason="compiled plant not built "
                    "(HDFRA_EXT=hil.plant python3 setup.py build_ext --inplace)")


@pytest.fixture(scope="session")
def params():
    from hil.plant.params import load_plant_params

    return load_plant_params()


@pytest.fixture(scope="session")
def params_no_payload():
    from hil.plant.params import load_plant_params

    return load_plant_params(overrides={"plant.payload_mass": 0.0})


@pytest.fixture(scope="module")
def plant(params):
    """Shared by a module: only for evaluations (mass matrix, bias, energy); tests that
    integrate build their own."""
    from hil.plant.integrator import CompiledPlant

    return CompiledPlant(params)


@pytest.fixture(scope="session")
def rest_home(params):
    from hil.plant.model import rest_state

    return rest_state(params)

