"""The CAN bus contracts, one DBC per bus profile, with the profile's roles and schedule.

* ``cia.dbc`` + ``cia.toml``: off-the-shelf CiA 301/406/408 devices (the default profile);
* ``hdfra.dbc`` + ``hdfra-e2e.toml``: the E2E-protected contract (CRC-8 + alive counter).

Each DBC is the single source of truth for its frames (hdfra_rt.can.profile loads them).
"""
from pathlib import Path

HERE = Path(__file__).parent
CIA_DBC_PATH = HERE / "cia.dbc"
E2E_DBC_PATH = HERE / "hdfra.dbc"
