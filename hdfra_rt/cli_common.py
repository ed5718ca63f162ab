"""Shared CLI machinery for `hdfra-rt` and `hdfra-hil`.

Every subcommand is a module in a `commands` package exposing
``add_subparser(subparsers)`` (which registers a parser and sets ``func``). Modules are
discovered, so adding a subcommand touches no shared file. An optional import that fails
disables that one subcommand, not the tool (as cantools does).
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import sys
import traceback
from typing import Callable, Sequence

from .errors import UserError


class OneLineParser(argparse.ArgumentParser):
    """argparse prints its usage block (several lines) before an error; the project's
    rule is one ``error:`` line and exit 2. Subparsers inherit the class."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser(prog: str, description: str, package: str) -> argparse.ArgumentParser:
    parser = OneLineParser(prog=prog, description=description)
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    pkg = importlib.import_module(package)
    broken: dict[str, str] = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        try:
            module = importlib.import_module(f"{package}.{info.name}")
        except Exception as exc:  # noqa: BLE001 - degrade one subcommand, keep the tool
            broken[info.name] = f"{type(exc).__name__}: {exc}"
            continue
        module.add_subparser(sub)
    for name, why in broken.items():
        p = sub.add_parser(name.replace("_", "-"), help=f"(unavailable: {why})")
        p.set_defaults(func=_unavailable(name, why))
    return parser


def _unavailable(name: str, why: str) -> Callable[[argparse.Namespace], int]:
    def run(_args: argparse.Namespace) -> int:
        raise UserError(f"subcommand {name} is unavailable: {why}")

    return run


def run_cli(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed one line; keep its exit code 2
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # noqa: BLE001 - a bug: one line for the user, the traceback with --debug
        if args.debug:
            traceback.print_exc()
        print(f"error: internal error (please report it): {type(exc).__name__}: {_one_line(exc)}"
              + ("" if args.debug else " (--debug shows the traceback)"), file=sys.stderr)
        return 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def write_json(path: str | None, obj: object, option: str = "--json") -> None:
    """Write `obj` as JSON to `path` ('-' is stdout); parent folders are created. The
    file is replaced atomically (a reader never sees half of it). Commands check the
    destination before their work (cli_outputs.check_outputs); a failure here (disk
    full) is still one line naming the option."""
    if not path:
        return
    text = json.dumps(obj, indent=2, sort_keys=False, default=_json_default)
    if path == "-":
        print(text)
        return
    tmp = f"{path}.tmp"
    try:
        folder = os.path.dirname(path)
        if folder:
            os.makedirs(folder, exist_ok=True)
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
        os.replace(tmp, path)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot write ({exc.strerror or exc})") from None


def _json_default(obj: object) -> object:
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
