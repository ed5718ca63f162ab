"""Shared fixtures of the CAN contract tests.

Back-to-back bus tests take their bus from ``HDFRA_TEST_BUS`` (default: a fresh
``virtual:`` channel per test), so the same tests run on ``socketcan:vcan0`` inside the
VM. Tests that need real kernel CAN are marked ``vcan`` and skipped otherwise.
"""
from __future__ import annotations

import os
import uuid

import pytest

codec_mod = pytest.importorskip("hdfra_rt.can.codec", reason="compiled codec not built "
                                "(HDFRA_EXT=hdfra_rt.can python3 setup.py build_ext --inplace)")


@pytest.fixture(scope="session")
def db():
    """The hdfra-e2e profile's database: the contract tests in this folder pin it
    (the cia profile has its own: test_can_cia.py)."""
    from hdfra_rt.can.profile import load_profile

    return load_profile("hdfra-e2e").db


@pytest.fixture(scope="session")
def messages(db):
    return sorted(db.messages, key=lambda m: m.frame_id)


def default_bus_spec() -> str:
    spec = os.environ.get("HDFRA_TEST_BUS")
    if spec:
        return spec
    return f"virtual:hdfra-test-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def bus_spec() -> str:
    return default_bus_spec()


@pytest.fixture
def on_socketcan(bus_spec) -> bool:
    return bus_spec.startswith("socketcan:")
