"""The committed generated headers are what hil/plant/derive.py produces now."""
from __future__ import annotations

import pytest


def test_generated_headers_are_current():
    pytest.importorskip("sympy", reason="sympy (a test dependency) is needed to re-derive the model")
    from hil.plant import derive

    assert derive.main(["--check"]) == 0, "run: python -m hil.plant.derive (then rebuild hil.plant)"
