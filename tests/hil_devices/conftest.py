"""Fixtures of the device-model and plant-simulator tests.

The tests written before bus profiles existed pin the E2E firmware's behaviour: they run
in the ``hdfra-e2e`` profile (``e2e``, ``db``, ``cantools_db``, ``ControllerSide``) and
are the reference it must keep bit for bit. The CiA 301/406/408 devices of the ``cia``
profile have their own tests (test_cia_*.py).

Bus tests take their bus from ``HDFRA_TEST_BUS`` (default: a fresh ``virtual:`` channel
per test; the simulator then runs in a thread of the test process).
"""
from __future__ import annotations

import os
import time
import uuid

import pytest

pytest.importorskip("hdfra_rt.can.codec", reason="compiled codec not built")
pytest.importorskip("hil.plant.integrator", reason="compiled plant not built")


E2E = "hdfra-e2e"


@pytest.fixture(scope="session")
def e2e():
    """The hdfra-e2e bus profile, as shipped."""
    from hdfra_rt.can.profile import load_profile

    return load_profile(E2E)


@pytest.fixture(scope="session")
def db(e2e):
    return e2e.db


@pytest.fixture(scope="session")
def cantools_db():
    """The E2E DBC loaded by cantools directly (independent of hdfra_rt.can.dbc)."""
    import cantools

    from hdfra_rt.can.dbc import E2E_DBC_PATH

    return cantools.database.load_file(str(E2E_DBC_PATH), database_format="dbc", strict=True)


@pytest.fixture(scope="session")
def plant_params():
    from hil.plant.params import load_plant_params

    return load_plant_params()


@pytest.fixture(scope="session")
def node_ids(db):
    from hdfra_rt.can.dbc import node_ids as ids

    return ids(db)


def fresh_bus_spec() -> str:
    return os.environ.get("HDFRA_TEST_BUS") or f"virtual:hdfra-hil-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def bus_spec() -> str:
    return fresh_bus_spec()


@pytest.fixture
def sims(plant_params):
    """``make(spec, bus_profile, **kw)``: a PlantSimulator started in a thread (lockstep,
    seed 0, nominal scenario unless given), stopped after the test."""
    made = []

    def make(spec, bus_profile, **kw):
        from hil.rig.plant_sim import PlantSimulator

        kw.setdefault("sync_timeout_s", 5.0)
        sim = PlantSimulator(spec, plant_params, kw.pop("scenario", None), kw.pop("mode", "lockstep"),
                             kw.pop("seed", 0), bus_profile=bus_profile, **kw)
        made.append(sim)
        return sim.start()

    yield make
    for s in made:
        s.stop()
        s.join(10.0)


class ControllerSide:
    """The controller's end of the bus, reduced to what the tests need: NMT, control
    words, SYNC + setpoints, and collecting the answers to one SYNC."""

    def __init__(self, spec: str):
        from hdfra_rt.can.bus import open_bus
        from hdfra_rt.can.codec import Codec
        from firmware_model.signals import value_table

        self.bus = open_bus(spec)
        self.codec = Codec(E2E, node="Controller")
        self.rx = Codec(E2E, node="Controller")     # checks CRC / counters of what arrives
        db = self.codec.db
        self.cw = value_table(db, "ValveControlWords", "ControlWordJ1")
        self.nmt_cmd = value_table(db, "Nmt", "Command")
        self.n = 0

    def send(self, name: str, values) -> None:
        assert self.bus.send_frame(self.codec.frame_id(name), self.codec.encode(name, values))

    def nmt(self, command: str = "START", node: int = 0) -> None:
        self.send("Nmt", {"Command": self.nmt_cmd.code(command), "NodeId": node})

    def control_words(self, words=("DEVICE_MODE_ACTIVE",) * 3) -> None:
        self.send("ValveControlWords", [self.cw.code(w) for w in words])

    def heartbeat(self) -> None:
        self.send("HeartbeatController", {"NmtState": 5})

    def estop(self, active: bool, reason: int = 1) -> None:
        self.send("EStop", {"Active": int(active), "Reason": reason})

    def sync(self, setpoints=(0.0, 0.0, 0.0), expected: int | None = None, quiet_s: float = 0.003,
             timeout_s: float = 1.0):
        """SYNC n (counter n % 240 + 1), then the setpoints; returns the frames received
        until ``expected`` arrived and the bus stayed quiet for ``quiet_s`` (or, without
        ``expected``, until the first quiet gap after at least one frame / timeout)."""
        self.send("Sync", [self.n % 240 + 1])
        if setpoints is not None:
            self.send("ValveSetpoints", list(setpoints))
        self.n += 1
        return self.collect(expected, quiet_s, timeout_s)

    def collect(self, expected: int | None = None, quiet_s: float = 0.003, timeout_s: float = 1.0):
        out = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.bus.bus.recv(quiet_s)
            if m is None:
                if expected is None and out:
                    break
                if expected is not None and len(out) >= expected:
                    break
                continue
            out.append(m)
        return out

    def drain(self, wait_s: float = 0.05):
        time.sleep(wait_s)
        return self.bus.drain(1000)

    def close(self) -> None:
        self.bus.shutdown()


@pytest.fixture
def controller_factory():
    made = []

    def make(spec):
        c = ControllerSide(spec)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def expected_ids(schedule, db, n: int, heartbeat_period_substeps: int = 100) -> list[int]:
    """Frame ids the devices must send after SYNC n (counter n % 240 + 1) in lockstep,
    when every node is OPERATIONAL and no fault occurs: the sync TPDOs due in substep
    k = n (schedule order), then the heartbeats of the 10 nodes when their 100 ms timer
    expires (node time n * substep)."""
    ids = [db.get_message_by_name(name).frame_id for name in schedule.due(n % 240, trigger="sync")]
    if n > 0 and n % heartbeat_period_substeps == 0:
        ids += sorted(m.frame_id for m in db.messages
                      if m.name.startswith("Heartbeat") and m.name != "HeartbeatController")
    return ids


DEVICE_NODES = {"ValveJ1", "ValveJ2", "ValveJ3", "EncoderJ1", "EncoderJ2", "EncoderJ3",
                "PressureJ1", "PressureJ2", "PressureJ3", "StrainL3"}


def check_answers(frames, n: int, schedule, cantools_db, rx_codec) -> None:
    """The frames answering SYNC n are exactly the expected ones, in order, each a valid
    DBC frame of a device (cantools decodes it with its declared length) whose CRC and
    alive counter the controller's codec accepts, with the same values cantools reads."""
    ids = [m.arbitration_id for m in frames]
    assert ids == expected_ids(schedule, cantools_db, n), f"SYNC {n}: {[hex(i) for i in ids]}"
    for m in frames:
        msg = cantools_db.get_message_by_frame_id(m.arbitration_id)
        assert set(msg.senders) <= DEVICE_NODES and msg.senders, msg.name
        assert len(m.data) == msg.length and not m.is_extended_id
        ref = cantools_db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
        d = rx_codec.decode(m.arbitration_id, bytes(m.data))
        assert d.status == 0, f"{msg.name}: {d.reason}"
        for name, v in d.values.items():
            assert v == pytest.approx(ref[name], rel=1e-12, abs=1e-12), (msg.name, name)


def wait_boot_up(ctl: "ControllerSide", cantools_db, timeout_s: float = 10.0) -> list:
    """The 10 boot-up heartbeats (NmtState BOOT_UP = 0)."""
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < 10 and time.monotonic() < deadline:
        m = ctl.bus.bus.recv(0.05)
        if m is not None:
            got.append(m)
    for m in got:
        msg = cantools_db.get_message_by_frame_id(m.arbitration_id)
        assert msg.name.startswith("Heartbeat")
        assert cantools_db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=True)["NmtState"] == "BOOT_UP"
        assert ctl.rx.decode(m.arbitration_id, bytes(m.data)).status == 0
    return got
