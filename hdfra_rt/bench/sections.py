"""How a `bench` command runs its sections (both `hdfra-rt bench` and `hdfra-hil bench`):
each section is a function imported only when it runs, called with the keyword arguments it
accepts; a section that cannot be imported or that raises becomes ``{"error": "..."}`` in the
results without failing the others."""
from __future__ import annotations

import importlib
import inspect
import traceback
from typing import Any


def call_accepted(fn: Any, **kwargs: Any) -> Any:
    """Call ``fn`` with only the keyword arguments it accepts."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return fn()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return fn(**kwargs)
    return fn(**{k: v for k, v in kwargs.items() if k in params})


def run_section(module_name: str, func_name: str, kwargs: dict[str, Any], debug: bool = False) -> dict:
    """The section's result as a dict, or its error entry."""
    try:
        fn = getattr(importlib.import_module(module_name), func_name)
    except Exception as exc:  # noqa: BLE001 - a missing section degrades to an error entry
        return {"error": f"section unavailable: {type(exc).__name__}: {exc}"}
    try:
        result = call_accepted(fn, **kwargs)
    except Exception as exc:  # noqa: BLE001 - a failing section degrades to an error entry
        if debug:
            traceback.print_exc()
        return {"error": f"{type(exc).__name__}: {exc}"}
    return result if isinstance(result, dict) else {"result": result}


def flatten(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """Nested results as (dotted key, value) pairs: the JSON paths other tools read."""
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.extend(flatten(v, f"{prefix}{k}."))
        else:
            out.append((f"{prefix}{k}", v))
    return out


def print_if_error(res: dict) -> bool:
    """Print a section's error entry and return True; anything else is the caller's to format."""
    if "error" in res and len(res) == 1:
        print(f"  error: {res['error']}")
        return True
    return False
