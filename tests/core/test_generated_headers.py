"""The committed generated headers are what hdfra_rt/core/derive.py produces now."""
from __future__ import annotations

import pytest


def test_generated_headers_are_current():
    pytest.importorskip("sympy", reason="sympy (a test dependency) is needed to re-derive the model")
    from hdfra_rt.core import derive

    assert derive.main(["--check"]) == 0, "run: python -m hdfra_rt.core.derive (then rebuild: hdfra_rt.core and hil.plant compile it)"
