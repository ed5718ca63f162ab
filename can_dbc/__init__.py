"""The CAN bus contract. `hdfra.dbc` is the single source of truth for every frame."""
from pathlib import Path

DBC_PATH = Path(__file__).with_name("hdfra.dbc")
