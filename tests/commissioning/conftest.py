"""Fixtures of the commissioning tests: independent CANopen devices (``canopen_arm``: canopen
LocalNodes from the shipped EDS files, not this project's firmware models) on a fresh
python-can ``virtual`` channel per test, and controller configurations with short timeouts."""
from __future__ import annotations

import sys
import uuid
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:          # canopen_arm is a helper module beside the tests
    sys.path.insert(0, str(HERE))

from canopen_arm import CanopenArm  # noqa: E402

#: [bus] of the test configurations (the waits end as soon as the devices answer; SDO over
#: `virtual` takes well under a millisecond, but the machine may be loaded)
FAST_BUS = {"boot_timeout_s": 3.0, "sdo_timeout_s": 0.5}


def write_config(path: Path, bus: dict | None = None, node_ids: dict | None = None,
                 identity: dict | None = None) -> Path:
    """A controller configuration: the packaged defaults with these [bus] values."""
    lines = ["[bus]"]
    for k, v in {**FAST_BUS, **(bus or {})}.items():
        lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    if node_ids:
        lines.append("[bus.node_id]")
        lines += [f"{k} = {v}" for k, v in node_ids.items()]
    for kind, table in (identity or {}).items():
        lines.append(f"[bus.identity.{kind}]")
        lines += [f"{k} = {v}" for k, v in table.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def channel() -> str:
    return f"hdfra-commission-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def bus_spec(channel) -> str:
    return f"virtual:{channel}"


@pytest.fixture
def config_file(tmp_path):
    def make(**kw) -> Path:
        return write_config(tmp_path / f"controller-{uuid.uuid4().hex[:6]}.toml", **kw)

    return make


@pytest.fixture
def settings_of():
    from hdfra_rt.config.bus import BusSettings
    from hdfra_rt.config.controller import load_controller_config

    def load(path):
        return BusSettings.of(load_controller_config(path))

    return load


@pytest.fixture
def arm(channel):
    """``arm(profile, **options)``: a started ``CanopenArm`` on this test's channel (closed
    at teardown)."""
    made = []

    def make(profile, **kw) -> CanopenArm:
        a = CanopenArm(channel, profile, **kw).start()
        made.append(a)
        return a

    yield make
    for a in made:
        a.close()
        assert not a.errors, a.errors


@pytest.fixture
def controller_bus(bus_spec):
    """The controller's side: an open ``hdfra_rt.can.bus.CanBus`` on the test channel."""
    from hdfra_rt.can.bus import open_bus

    bus = open_bus(bus_spec)
    yield bus
    bus.shutdown()
