"""Typed, bounded configuration schemas loaded from TOML (see schema.py)."""
from .schema import Field, Schema, load_toml, parse_set_option

__all__ = ["Field", "Schema", "load_toml", "parse_set_option"]
