"""A small typed schema for TOML configuration: types, bounds, units, descriptions.

Validation happens once, at load; the result is a flat ``{dotted.key: value}`` dict that
callers freeze into C structs. Every problem is one ConfigError naming the source file,
the dotted key, the value and the violated bound. Unknown keys are errors (a typo in a
gain must not silently fall back to a default).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from ..errors import ConfigError


@dataclass(frozen=True)
class Field:
    """One configuration value.

    kind: "float", "int", "bool", "str", "floats" or "ints" (fixed-length lists).
    lo/hi: inclusive bounds unless lo_open/hi_open. choices: allowed strings.
    """

    key: str
    kind: str
    default: Any
    unit: str = ""
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    length: int | None = None
    choices: tuple[str, ...] | None = None

    def bound_text(self) -> str:
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        return " and ".join(parts)

    def check(self, value: Any, source: str) -> Any:
        if self.kind in ("floats", "ints"):
            if not isinstance(value, (list, tuple)) or (self.length and len(value) != self.length):
                raise ConfigError(source, self.key, f"expected a list of {self.length} "
                                  f"{'integers' if self.kind == 'ints' else 'numbers'}, got {value!r}")
            return tuple(self._check_scalar(v, source, self.kind[:-1] if self.kind == "ints" else "float") for v in value)
        return self._check_scalar(value, source, self.kind)

    def _check_scalar(self, value: Any, source: str, kind: str) -> Any:
        if kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(source, self.key, f"expected true or false, got {value!r}")
            return value
        if kind == "str":
            if not isinstance(value, str):
                raise ConfigError(source, self.key, f"expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ConfigError(source, self.key, f"{value!r} is not one of {', '.join(self.choices)}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, self.key, f"expected a number ({self.unit or 'no unit'}), got {value!r}")
        if kind == "int":
            if isinstance(value, float) and not value.is_integer():
                raise ConfigError(source, self.key, f"expected an integer, got {value!r}")
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(source, self.key, f"value {value!r} is not finite")
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            raise ConfigError(source, self.key, f"value {value!r} violates bound {self.bound_text()}")
        if self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi)):
            raise ConfigError(source, self.key, f"value {value!r} violates bound {self.bound_text()}")
        return value


@dataclass
class Schema:
    """A set of fields under a common prefix plus cross-field rules."""

    name: str
    fields: list[Field]
    rules: list[tuple[str, Callable[[Mapping[str, Any]], str | None]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.by_key = {f.key: f for f in self.fields}

    def defaults(self) -> dict[str, Any]:
        return {f.key: f.default for f in self.fields}

    def validate(self, values: Mapping[str, Any], source: str) -> dict[str, Any]:
        """Check a flat mapping (missing keys take defaults) and the cross-field rules."""
        out = self.defaults()
        for key, value in values.items():
            if key not in self.by_key:
                raise ConfigError(source, key, f"unknown key{_suggest(key, self.by_key)}")
            out[key] = self.by_key[key].check(value, source)
        for key, rule in self.rules:
            problem = rule(out)
            if problem:
                raise ConfigError(source, key, problem)
        return out

    def describe(self) -> list[dict[str, Any]]:
        return [
            {"key": f.key, "default": f.default, "unit": f.unit, "bounds": f.bound_text(), "doc": f.doc}
            for f in self.fields
        ]


@dataclass(frozen=True)
class ValidatedConfig:
    """A configuration its schema has checked: dotted key -> value, and where it came from
    (a file, or "packaged"). The base of the controller, safety and plant configurations."""

    values: Mapping[str, Any]
    source: str

    def __getitem__(self, key: str) -> Any:
        return self.values[key]


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def load_toml(path: str) -> dict[str, Any]:
    """Read a TOML file into a flat dotted dict; malformed files are one ConfigError."""
    try:
        with open(path, "rb") as fh:
            tree = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(path), "(file)", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "(syntax)", f"malformed TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(str(path), "(file)", "not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(str(path), "(file)", f"cannot read: {exc.strerror}") from None
    return flatten(tree)


def parse_set_option(text: str) -> tuple[str, Any]:
    """Parse one ``--set KEY=VALUE``; VALUE is read as a TOML value (numbers, lists, ...)."""
    if "=" not in text:
        raise ConfigError("--set", text, "expected KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: let the schema decide (str fields)
    return key, value


def _suggest(key: str, known: Iterable[str]) -> str:
    import difflib

    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean {close[0]}?)" if close else ""
