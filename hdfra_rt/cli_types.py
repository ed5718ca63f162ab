"""Typed command-line values for both CLIs: finite numbers within stated bounds.

argparse's ``type=float`` accepts ``nan``, ``inf`` and ``1e300``; a run then hangs,
fails deep inside (numpy, the loop) or silently does something else. These converters
refuse such values while parsing, with the bound in the message; the parser
(cli_common) prints it as one ``error:`` line and exits 2.
"""
from __future__ import annotations

import argparse
import math
from typing import Callable

SEED_MAX = 2**32 - 1      # numpy's SeedSequence takes any non-negative int; keep it portable


def _bounds_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False, integer: bool = False, unit: str = "") -> Callable[[str], float | int]:
    """A converter for ``type=``: a finite number (an integer with ``integer``) within
    [lo, hi] (open ends with lo_open / hi_open)."""
    kind = "an integer" if integer else "a finite number"
    bounds = _bounds_text(lo, hi, lo_open, hi_open)
    suffix = f" {unit}" if unit else ""

    def convert(text: str) -> float | int:
        try:
            value: float | int = int(text, 10) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not integer and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}")
        if ((lo is not None and (value < lo or (lo_open and value == lo)))
                or (hi is not None and (value > hi or (hi_open and value == hi)))):
            raise argparse.ArgumentTypeError(f"{text}{suffix} is out of range (must be {bounds}{suffix})")
        return value

    convert.__name__ = "integer" if integer else "number"
    return convert


#: --seed: the disturbance, noise and fault generators' seed
seed = number(0, SEED_MAX, integer=True)
