"""Supervisor and fault-injector tests. The compiled supervisor is built with
``HDFRA_EXT=hdfra_rt.safety python3 setup.py build_ext --inplace``."""
import pytest

pytest.importorskip("hdfra_rt.safety.supervisor", reason="compiled supervisor not built "
                    "(HDFRA_EXT=hdfra_rt.safety python3 setup.py build_ext --inplace)")
