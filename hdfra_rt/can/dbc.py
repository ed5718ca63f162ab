"""Load a bus contract (a DBC under ``can_dbc/``) with cantools, strictly.

The DBC is the only place frame layouts are written. Everything else (codec layouts,
kernel filters, the schedule's frame ids and lengths) is derived from the database
returned here. Which DBC a run uses is its bus profile's (``hdfra_rt.can.profile``).
"""
from __future__ import annotations

import functools
import os
from pathlib import Path

from ..errors import ConfigError

DBC_DIR = Path(__file__).resolve().parents[2] / "can_dbc"
#: the DBC of each shipped profile (can_dbc/<profile>.toml names it)
CIA_DBC_PATH = DBC_DIR / "cia.dbc"
E2E_DBC_PATH = DBC_DIR / "hdfra.dbc"


def load_dbc(path: str | os.PathLike | None = None, strict: bool = True):
    """Parse a DBC file with cantools (``strict``: overlapping or out-of-frame signals
    are errors); None: the default profile's DBC. Each file is parsed once per process
    and cached (treat the result as read-only: ``BusProfile.configured`` copies it)."""
    if path is None:
        from .profile import load_profile

        return load_profile(None).db
    return _load(str(Path(path).resolve()), strict)


@functools.lru_cache(maxsize=8)
def _load(path: str, strict: bool):
    import cantools

    if not os.path.exists(path):
        raise ConfigError(path, "dbc", "file not found")
    try:
        return cantools.database.load_file(path, database_format="dbc", strict=strict)
    except Exception as exc:  # cantools raises several types; report one line
        raise ConfigError(path, "dbc", f"{type(exc).__name__}: {exc}") from exc


def node_ids(db) -> dict[str, int]:
    """CANopen node id of every DBC node (attribute ``NodeId``)."""
    out = {}
    for node in db.nodes:
        attrs = node.dbc.attributes if node.dbc is not None else {}
        if "NodeId" in attrs:
            out[node.name] = int(attrs["NodeId"].value)
    return out
