"""Real-SocketCAN tests: run inside ``python -m hil.vm`` (or where kernel CAN exists).

Every test under ``tests/vcan`` is marked ``vcan``. Tests marked ``vcan`` run only when
``HDFRA_TEST_BUS`` names a ``socketcan:`` interface (the runner sets
``HDFRA_TEST_BUS=socketcan:vcan0`` and ``HDFRA_IN_VM=1`` in the guest; on a machine with
kernel CAN set it yourself, see docs/vcan.md); elsewhere they are skipped with a reason
that says how to run them. If the interface is asked for but does not exist, the session
stops with an error instead of skipping: a missing vcan0 inside the guest is a failure.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from hil.vm.guest import BUS_ENV, IN_VM_ENV, iface_of, interface_exists, kernel_bus

SKIP_REASON = ("needs kernel CAN: run `python -m hil.vm -- python -m pytest -m vcan tests/vcan` "
               "(see docs/vcan.md)")
HERE = Path(__file__).resolve().parent


def _kernel_can_requested() -> str | None:
    return kernel_bus()


def pytest_collection_modifyitems(config, items):
    spec = _kernel_can_requested()
    if spec is not None:
        iface = iface_of(spec)
        if not interface_exists(iface):
            raise pytest.UsageError(
                f"{BUS_ENV}={spec} but there is no interface {iface} "
                f"(ip link add dev {iface} type vcan && ip link set up {iface}; "
                f"{IN_VM_ENV}={os.environ.get(IN_VM_ENV, '')!r})")
    skip = pytest.mark.skip(reason=SKIP_REASON)
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.vcan)
        if spec is None and item.get_closest_marker("vcan") is not None:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def vcan_spec() -> str:
    """``socketcan:vcan0`` (from HDFRA_TEST_BUS)."""
    spec = _kernel_can_requested()
    assert spec is not None
    return spec


@pytest.fixture(scope="session")
def vcan_iface(vcan_spec) -> str:
    return iface_of(vcan_spec)


# The reused back-to-back tests of tests/can take these fixtures (tests/can/conftest.py
# is not visible from here): same definitions, the bus being the kernel one.

@pytest.fixture
def bus_spec(vcan_spec) -> str:
    return vcan_spec


@pytest.fixture
def on_socketcan(bus_spec) -> bool:
    return bus_spec.startswith("socketcan:")


@pytest.fixture(scope="session")
def db():
    """The hdfra-e2e database: the back-to-back bus tests reused from tests/can pin it."""
    from hdfra_rt.can.profile import load_profile

    return load_profile("hdfra-e2e").db


@pytest.fixture(scope="session")
def messages(db):
    return sorted(db.messages, key=lambda m: m.frame_id)
