"""Load the bus contract (``can_dbc/hdfra.dbc``) with cantools, strictly.

The DBC is the only place frame layouts are written. Everything else (codec layouts,
kernel filters, the schedule's frame ids and lengths) is derived from the database
returned here.
"""
from __future__ import annotations

import functools
import os
from pathlib import Path

from ..errors import ConfigError

#: names of the E2E signals (declared as ordinary unsigned signals in the DBC)
CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"

#: the default DBC; ``HDFRA_DBC`` in the environment overrides it
DBC_PATH = Path(__file__).resolve().parents[2] / "can_dbc" / "hdfra.dbc"


def default_dbc_path() -> Path:
    env = os.environ.get("HDFRA_DBC")
    return Path(env) if env else DBC_PATH


def load_dbc(path: str | os.PathLike | None = None, strict: bool = True):
    """Parse a DBC file with cantools (``strict``: overlapping or out-of-frame signals
    are errors). The default file is parsed once per process and cached."""
    p = Path(path) if path is not None else default_dbc_path()
    return _load(str(p.resolve()), strict)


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
