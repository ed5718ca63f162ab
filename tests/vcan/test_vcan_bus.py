"""The back-to-back bus tests of tests/can, on the kernel's socketcan:vcan0.

``tests/can/test_can_bus.py`` and ``test_can_capture.py`` take their bus from the
``bus_spec`` fixture (``HDFRA_TEST_BUS``, default a ``virtual:`` channel). Here the same
test functions (and their module fixtures) are collected again with ``bus_spec`` =
``socketcan:vcan0`` and the ``vcan`` mark, so ``pytest -m vcan tests/vcan`` inside the
guest runs them on real kernel CAN: kernel receive filters, the kernel's loopback to
other sockets, real ``ENOBUFS``/``ENETDOWN`` paths of python-can's socketcan backend.
Only tests that use the bus are taken; the ones that can only run on python-can's
``virtual`` interface are left out rather than collected as skips.
"""
from __future__ import annotations

import importlib.util
import inspect
from pathlib import Path

import pytest

pytest.importorskip("hdfra_rt.can.codec", reason="compiled codec not built "
                    "(HDFRA_EXT=hdfra_rt.can python3 setup.py build_ext --inplace)")

CAN_TESTS = Path(__file__).resolve().parents[1] / "can"
SOURCES = ("test_can_bus.py", "test_can_capture.py")
#: tests that only python-can's virtual interface can run (they skip themselves elsewhere)
VIRTUAL_ONLY = {"test_error_frame_over_virtual_bus"}
BUS_FIXTURES = {"bus_spec", "pair", "on_socketcan"}


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"hdfra_vcan_reuse_{Path(name).stem}", CAN_TESTS / name)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fixture_names(mod) -> set[str]:
    out = set()
    for name, obj in vars(mod).items():
        if getattr(obj, "_fixture_function_marker", None) is not None or \
                type(obj).__name__ == "FixtureFunctionDefinition":
            out.add(name)
    return out


def _reexport() -> list[str]:
    taken = []
    g = globals()
    for src in SOURCES:
        mod = _load(src)
        fixtures = _fixture_names(mod)
        for name in fixtures:
            g.setdefault(name, getattr(mod, name))
        bus_using = BUS_FIXTURES | fixtures
        for name, fn in vars(mod).items():
            if not (name.startswith("test_") and callable(fn)) or name in VIRTUAL_ONLY:
                continue
            params = set(inspect.signature(fn).parameters)
            if params & bus_using:
                g[name] = fn
                taken.append(name)
    return taken


REUSED = _reexport()


def test_reused_tests_are_collected():
    """Guard: the reuse must keep finding the back-to-back tests."""
    assert {"test_frames_cross_back_to_back_and_decode_into_measurement",
            "test_controller_only_receives_the_ids_it_consumes",
            "test_kernel_filters_installed_on_socketcan",
            "test_bus_capture_writes_sent_and_received_frames"} <= set(REUSED), REUSED


def test_bus_is_the_kernel_one(bus_spec, vcan_iface):
    from hdfra_rt.can.bus import open_bus

    assert bus_spec.startswith("socketcan:") and Path(f"/sys/class/net/{vcan_iface}").exists()
    b = open_bus(bus_spec, rx_ids=[0x1B0])
    try:
        assert type(b.bus).__name__ == "SocketcanBus" and b.filtering == "kernel"
    finally:
        b.shutdown()
