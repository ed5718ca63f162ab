"""The campaign TOML files: the sweep spec (`hdfra-hil sweep`) and the tune spec
(`hdfra-hil tune`), their schema and their validation.

Validated once, at load, like every TOML here: unknown keys, wrong types, bounds and
parameter targets are one ``ConfigError`` naming the file and the dotted key. A
parameter's target is checked by applying its extreme values to the loader that owns
it (plant schema, controller schema, device config classes), so a range the plant
would refuse fails before any case runs. docs/campaigns.md describes every key.
"""
from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hdfra_rt.errors import ConfigError

from ..scenarios import SCENARIOS

CONTROLLERS = ("cc", "adrc", "pid")
TRANSPORTS = ("direct", "virtual")
METHODS = ("lhs", "random")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "list")
DEVICE_TYPES = ("valve", "encoder", "pressure", "strain")
PAPER = "paper"
#: columns every case row has; parameter names must not take them
RESERVED = frozenset({
    "case", "point", "controller", "scenario", "trajectory", "trajectory_spec", "seed", "duration_s",
    "transport", "plant_file", "config_file", "overrides", "inputs_hash"})
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Parameter:
    """One sampled input: its column name, target keys, distribution and bounds."""

    name: str
    keys: tuple[str, ...]          # "plant.<key>", "controller.<key>", "devices.<type>.<field>", "faults.drop"
    distribution: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    values: tuple = ()
    relative: bool = False         # the value multiplies each key's base value
    index: int | None = None       # one element of a list-valued controller/plant key
    integer: bool = False          # rounded to an integer (an int-valued target)


@dataclass(frozen=True)
class FailureRules:
    max_abs_error_ss_rad: float = 0.05
    saturation_max_s: float | None = None     # None: the safety config's output.saturation_max_s
    position_limits: bool = True


@dataclass(frozen=True)
class SweepSpec:
    source: str
    method: str
    points: int
    seed: int
    controllers: tuple[str, ...]
    duration_s: float
    transport: str
    scenarios: tuple[str, ...]
    trajectories: dict          # name -> expression ("a; b; c"), CSV path, or PAPER
    seeds: tuple[int, ...]
    plant_file: str             # "" = packaged
    config_file: str            # "" = packaged
    parameters: tuple[Parameter, ...]
    failure: FailureRules
    text: str                   # the file's bytes as text (hashed for resume)

    @property
    def cases(self) -> int:
        return self.points * len(self.controllers)


@dataclass(frozen=True)
class TuneSpec:
    source: str
    sweep: SweepSpec
    controller: str
    train_points: int
    holdout_points: int
    trials: int
    seed: int
    duration_s: float
    trip_penalty_rad: float
    error_score_rad: float
    gains: tuple[Parameter, ...]
    text: str


# ----------------------------------------------------------------------------- helpers
class _Table:
    """Typed access to one TOML table; every key read is checked, leftovers are errors."""

    def __init__(self, source: str, prefix: str, tree: Any):
        self.source, self.prefix = source, prefix
        if not isinstance(tree, dict):
            raise ConfigError(source, prefix, f"expected a table, got {tree!r}")
        self.tree = dict(tree)
        self.seen: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def bad(self, k: str, problem: str) -> ConfigError:
        return ConfigError(self.source, self.key(k), problem)

    def has(self, k: str) -> bool:
        return k in self.tree

    def get(self, k: str, kind: str, default: Any = ..., lo: float | None = None, hi: float | None = None,
            choices: tuple | None = None) -> Any:
        self.seen.add(k)
        if k not in self.tree:
            if default is ...:
                raise self.bad(k, "missing")
            return default
        v = self.tree[k]
        if kind == "str":
            if not isinstance(v, str):
                raise self.bad(k, f"expected a string, got {v!r}")
            if choices and v not in choices:
                raise self.bad(k, f"{v!r} is not one of {', '.join(choices)}")
            return v
        if kind == "bool":
            if not isinstance(v, bool):
                raise self.bad(k, f"expected true or false, got {v!r}")
            return v
        if kind in ("int", "float"):
            return self._number(k, v, kind, lo, hi)
        if kind in ("strs", "ints", "numbers"):
            if not isinstance(v, list) or not v:
                raise self.bad(k, f"expected a non-empty list, got {v!r}")
            if kind == "strs":
                out = []
                for x in v:
                    if not isinstance(x, str) or (choices and x not in choices):
                        raise self.bad(k, f"{x!r} is not " + (f"one of {', '.join(choices)}" if choices else "a string"))
                    out.append(x)
                if len(set(out)) != len(out):
                    raise self.bad(k, "repeated entries")
                return tuple(out)
            return tuple(self._number(k, x, "int" if kind == "ints" else "float", lo, hi) for x in v)
        raise AssertionError(kind)

    def _number(self, k: str, v: Any, kind: str, lo, hi):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.bad(k, f"expected a number, got {v!r}")
        if kind == "int":
            if isinstance(v, float) and not v.is_integer():
                raise self.bad(k, f"expected an integer, got {v!r}")
            v = int(v)
        else:
            v = float(v)
            if not math.isfinite(v):
                raise self.bad(k, f"{v!r} is not finite")
        if lo is not None and v < lo:
            raise self.bad(k, f"{v!r} is below {lo:g}")
        if hi is not None and v > hi:
            raise self.bad(k, f"{v!r} is above {hi:g}")
        return v

    def done(self) -> None:
        import difflib

        for k in self.tree:
            if k not in self.seen:
                close = difflib.get_close_matches(k, list(self.seen), n=1)
                raise self.bad(k, "unknown key" + (f" (did you mean {close[0]}?)" if close else ""))


def _read(path: str) -> tuple[dict, str]:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "(file)", "file not found") from None
    except UnicodeDecodeError:
        raise ConfigError(str(path), "(file)", "not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(str(path), "(file)", f"cannot read: {exc.strerror}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "(syntax)", f"malformed TOML: {exc}") from None


def _relative_file(source: str, value: str) -> str:
    if not value:
        return ""
    p = Path(value)
    if not p.is_absolute():
        p = Path(source).resolve().parent / p
    if not p.is_file():
        raise FileNotFoundError(str(p))
    return str(p)


# ----------------------------------------------------------------------------- targets
def base_value(key: str, plant_file: str = "", config_file: str = "") -> Any:
    """The value a target key has before any override (for relative parameters)."""
    ns, _, rest = key.partition(".")
    if ns == "plant":
        from ..plant.params import load_plant_params, resolve_key

        return load_plant_params(plant_file or None)[resolve_key(rest)]
    if ns == "controller":
        from hdfra_rt.config.controller import load_controller_config

        return load_controller_config(config_file or None)[rest]
    if ns == "devices":
        from ..rig.devices import DeviceConfigs

        typ, _, fld = rest.partition(".")
        return getattr(getattr(DeviceConfigs(), typ), fld)
    if ns == "faults":
        return 0.0
    raise KeyError(key)


def target_is_int(key: str) -> bool:
    ns, _, rest = key.partition(".")
    if ns == "devices":
        from ..rig.devices import DeviceConfigs

        typ, _, fld = rest.partition(".")
        return isinstance(getattr(getattr(DeviceConfigs(), typ), fld), int) and \
            not isinstance(getattr(getattr(DeviceConfigs(), typ), fld), bool)
    if ns == "plant":
        from ..plant.params import PLANT_SCHEMA, resolve_key

        return PLANT_SCHEMA.by_key[resolve_key(rest)].kind == "int"
    if ns == "controller":
        from hdfra_rt.config.controller import CONTROLLER_SCHEMA

        return CONTROLLER_SCHEMA.by_key[rest].kind == "int"
    return False


def check_value(param: Parameter, value: float, plant_file: str, config_file: str) -> None:
    """Apply one value of ``param`` to the loaders that own its keys; their ConfigError
    or ValueError if they refuse it."""
    from .overrides import build_inputs
    from .sampling import point_overrides

    build_inputs(point_overrides((param,), (value,), plant_file, config_file), plant_file, config_file)


def _check_key(t: _Table, field: str, key: str) -> None:
    ns, _, rest = key.partition(".")
    if ns == "plant":
        from ..plant.params import PLANT_SCHEMA, resolve_key

        if resolve_key(rest) not in PLANT_SCHEMA.by_key:
            raise t.bad(field, f"{key!r}: unknown plant key")
    elif ns == "controller":
        from hdfra_rt.config.controller import CONTROLLER_SCHEMA

        if rest not in CONTROLLER_SCHEMA.by_key:
            raise t.bad(field, f"{key!r}: unknown controller key")
    elif ns == "devices":
        from ..rig.devices import DeviceConfigs

        typ, _, fld = rest.partition(".")
        if typ not in DEVICE_TYPES or fld not in {f.name for f in dataclasses.fields(getattr(DeviceConfigs(), typ))}:
            raise t.bad(field, f"{key!r}: expected devices.<valve|encoder|pressure|strain>.<config field>")
    elif key != "faults.drop":
        raise t.bad(field, f"{key!r}: a target is plant.<key>, controller.<key>, devices.<type>.<field> "
                           "or faults.drop")


def _parameter(source: str, prefix: str, tree: Any, plant_file: str, config_file: str,
               allowed_ns: tuple[str, ...]) -> Parameter:
    t = _Table(source, prefix, tree)
    if t.has("keys") and t.has("key"):
        raise t.bad("keys", "give key or keys, not both")
    keys = t.get("keys", "strs") if t.has("keys") else (t.get("key", "str"),)
    for k in keys:
        _check_key(t, "keys" if len(keys) > 1 else "key", k)
        if k.partition(".")[0] not in allowed_ns:
            raise t.bad("key", f"{k!r}: here a target is one of {', '.join(n + '.' for n in allowed_ns)}")
    if t.has("name") or len(keys) > 1:
        name = t.get("name", "str")
    else:
        name = "frame_loss" if keys[0] == "faults.drop" else keys[0].rsplit(".", 1)[-1]
    if not _NAME.match(name) or name in RESERVED:
        raise t.bad("name", f"{name!r}: a column name (letters, digits, _) other than {', '.join(sorted(RESERVED))}")
    dist = t.get("distribution", "str", "uniform", choices=DISTRIBUTIONS)
    relative = t.get("relative", "bool", False)
    index = t.get("index", "int", None, lo=0, hi=16)
    low = high = mean = std = None
    values: tuple = ()
    if dist in ("uniform", "loguniform"):
        low, high = t.get("low", "float"), t.get("high", "float")
        if not high > low:
            raise t.bad("high", f"{high!r} must exceed low {low!r}")
        if dist == "loguniform" and low <= 0:
            raise t.bad("low", "loguniform needs low > 0")
        probe = (low, high)
    elif dist == "normal":
        mean, std = t.get("mean", "float"), t.get("std", "float", lo=0.0)
        if std <= 0:
            raise t.bad("std", "must be > 0")
        low, high = t.get("low", "float", None), t.get("high", "float", None)
        if low is not None and high is not None and not high > low:
            raise t.bad("high", f"{high!r} must exceed low {low!r}")
        probe = tuple(v for v in (low, mean, high) if v is not None)
        if low is None or high is None:
            probe = probe + (mean - 4 * std, mean + 4 * std)
    else:
        values = t.get("values", "numbers")
        probe = values
    t.done()
    integer = any(target_is_int(k) for k in keys)
    param = Parameter(name, keys, dist, low, high, mean, std, values, relative, index, integer)
    for v in probe:
        try:
            check_value(param, v, plant_file, config_file)
        except (ConfigError, ValueError, TypeError, IndexError) as exc:
            raise t.bad("keys" if len(keys) > 1 else "key",
                        f"{name} = {v!r} is refused by its owner: {exc}") from None
    return param


def _failure(source: str, tree: Any) -> FailureRules:
    t = _Table(source, "failure", tree or {})
    rules = FailureRules(
        max_abs_error_ss_rad=t.get("max_abs_error_ss_rad", "float", 0.05, lo=1e-9),
        saturation_max_s=t.get("saturation_max_s", "float", None, lo=0.0),
        position_limits=t.get("position_limits", "bool", True))
    t.done()
    return rules


# ----------------------------------------------------------------------------- loaders
def load_sweep_spec(path: str) -> SweepSpec:
    """Read and validate a sweep spec (docs/campaigns.md). Raises ConfigError."""
    tree, text = _read(path)
    return _sweep_from_tree(str(path), tree, text)


def _sweep_from_tree(source: str, tree: dict, text: str) -> SweepSpec:
    top = _Table(source, "", tree)
    for k in ("sampling", "run", "trajectories", "failure", "parameter"):
        top.seen.add(k)
    top.done()
    s = _Table(source, "sampling", tree.get("sampling", {}))
    method = s.get("method", "str", "lhs", choices=METHODS)
    points = s.get("points", "int", lo=1, hi=1_000_000)
    seed = s.get("seed", "int", 0, lo=0)
    s.done()
    r = _Table(source, "run", tree.get("run", {}))
    controllers = r.get("controllers", "strs", ("cc",), choices=CONTROLLERS)
    duration = r.get("duration_s", "float", 10.0, lo=1.0 + 1e-9, hi=3600.0)
    transport = r.get("transport", "str", "direct", choices=TRANSPORTS)
    scenarios = r.get("scenarios", "strs", ("paper-nominal",), choices=SCENARIOS)
    traj_names = r.get("trajectories", "strs", (PAPER,))
    seeds = r.get("seeds", "ints", (0,), lo=0, hi=2**31 - 1)
    files = {}
    for k in ("plant", "config"):
        v = r.get(k, "str", "")
        try:
            files[k] = _relative_file(source, v)
        except FileNotFoundError as exc:
            raise r.bad(k, f"file not found: {exc}") from None
    r.done()
    if len(set(seeds)) != len(seeds):
        raise ConfigError(source, "run.seeds", "repeated entries")
    tt = _Table(source, "trajectories", tree.get("trajectories", {}))
    trajectories = {}
    for name in traj_names:
        if name == PAPER and not tt.has(name):
            trajectories[name] = PAPER
            continue
        if not tt.has(name):
            raise ConfigError(source, "run.trajectories", f"{name!r} is not defined in [trajectories]")
        spec = tt.get(name, "str")
        trajectories[name] = _trajectory(source, f"trajectories.{name}", spec)
    for k in tt.tree:
        tt.seen.add(k)              # defined but unused trajectories are allowed
    failure = _failure(source, tree.get("failure"))
    raw = tree.get("parameter", [])
    if not isinstance(raw, list):
        raise ConfigError(source, "parameter", "expected [[parameter]] tables")
    allowed = ("plant", "controller", "devices", "faults")
    params = tuple(_parameter(source, f"parameter[{i}]", p, files["plant"], files["config"], allowed)
                   for i, p in enumerate(raw))
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise ConfigError(source, "parameter", f"repeated parameter names: {sorted({n for n in names if names.count(n) > 1})}")
    targets = [(k, p.index) for p in params for k in p.keys]
    if len(set(targets)) != len(targets):
        raise ConfigError(source, "parameter", "two parameters set the same key")
    if transport != "direct":
        for p in params:
            if any(k.startswith("devices.") for k in p.keys):
                raise ConfigError(source, f"parameter {p.name}", "devices.* parameters need run.transport = direct")
    return SweepSpec(source, method, points, seed, controllers, duration, transport, scenarios, trajectories,
                     seeds, files["plant"], files["config"], params, failure, text)


def _trajectory(source: str, key: str, spec: str) -> str:
    from hdfra_rt.errors import UserError
    from hdfra_rt.reference import reference_table

    if spec.strip().lower().endswith(".csv"):
        try:
            spec = _relative_file(source, spec.strip())
        except FileNotFoundError as exc:
            raise ConfigError(source, key, f"file not found: {exc}") from None
    try:
        reference_table(spec, 2.0, 0.01)
    except UserError as exc:
        raise ConfigError(source, key, str(exc).replace("--trajectory", "trajectory")) from None
    return spec


def load_tune_spec(path: str) -> TuneSpec:
    """Read and validate a tune spec (docs/campaigns.md). Raises ConfigError."""
    tree, text = _read(path)
    source = str(path)
    top = _Table(source, "", tree)
    top.seen.update(("tune", "gain"))
    top.done()
    t = _Table(source, "tune", tree.get("tune", {}))
    sweep_file = t.get("sweep", "str")
    try:
        sweep_path = _relative_file(source, sweep_file)
    except FileNotFoundError as exc:
        raise t.bad("sweep", f"file not found: {exc}") from None
    sweep = load_sweep_spec(sweep_path)
    controller = t.get("controller", "str", "cc", choices=CONTROLLERS)
    spec = TuneSpec(
        source=source, sweep=sweep, controller=controller,
        train_points=t.get("train_points", "int", 16, lo=1, hi=100_000),
        holdout_points=t.get("holdout_points", "int", 16, lo=1, hi=100_000),
        trials=t.get("trials", "int", 30, lo=1, hi=10_000),
        seed=t.get("seed", "int", 0, lo=0),
        duration_s=t.get("duration_s", "float", sweep.duration_s, lo=1.0 + 1e-9, hi=3600.0),
        trip_penalty_rad=t.get("trip_penalty_rad", "float", 1e-3, lo=0.0),
        error_score_rad=t.get("error_score_rad", "float", 1.0, lo=0.0),
        gains=(), text=text)
    t.done()
    raw = tree.get("gain", [])
    if not isinstance(raw, list) or not raw:
        raise ConfigError(source, "gain", "expected at least one [[gain]] table")
    gains = tuple(_parameter(source, f"gain[{i}]", g, sweep.plant_file, sweep.config_file, ("controller",))
                  for i, g in enumerate(raw))
    for g in gains:
        if g.distribution not in ("uniform", "loguniform"):
            raise ConfigError(source, f"gain {g.name}", "a gain takes distribution uniform or loguniform")
    names = [g.name for g in gains]
    if len(set(names)) != len(names):
        raise ConfigError(source, "gain", "repeated gain names")
    return dataclasses.replace(spec, gains=gains)
