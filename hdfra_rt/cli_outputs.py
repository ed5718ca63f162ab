"""Output destinations of both CLIs, checked before any work starts.

A run that computes for minutes and then cannot write its result has lost that work.
Every command therefore calls ``check_outputs`` first with all its destinations
(``--json``, ``--out``, ``--capture``, ``--timing-log``, ``--plot``, ...): each must be
creatable and writable now, none may be a folder where a file is expected (or the
reverse), two outputs may not name the same file, and no output may overwrite one of
the command's inputs. Missing parent folders are created here, as the writers would.
Each problem is one ``UserError`` naming the option and the path.
"""
from __future__ import annotations

import os
import tempfile
import time
from typing import Mapping

from .errors import UserError


def expand_time_pattern(path: str | None) -> str | None:
    """``strftime`` fields in a path (``timing-%Y%m%d-%H%M%S.htl``: one log per start,
    as the systemd unit asks); ``%%`` is a literal ``%``. Other paths are unchanged."""
    if not path or "%" not in path:
        return path
    return time.strftime(path)


def _fail(option: str, path: str, problem: str) -> UserError:
    return UserError(f"{option} {path}: {problem}")


def _make_parent(option: str, path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(parent):
        return
    if os.path.exists(parent):
        raise _fail(option, path, f"{parent} is not a folder")
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise _fail(option, path, f"cannot create the folder {parent} ({exc.strerror})") from None


def check_input_file(option: str, path: str | None, expected: str = "a TOML file") -> None:
    """An input the command will read exists and is a file (its content is the loader's
    to check)."""
    if not path:
        return
    if not os.path.exists(path):
        raise _fail(option, path, "no such file")
    if os.path.isdir(path):
        raise _fail(option, path, f"is a folder, expected {expected}")


def check_output_file(option: str, path: str | None, *, stdout_ok: bool = False) -> None:
    """`path` can be written as a file now (``-`` means stdout where ``stdout_ok``).
    An existing file is opened for appending and left as it was; a new one is created
    and removed again."""
    if not path or (stdout_ok and path == "-"):
        return
    if path == "-":
        raise _fail(option, path, "this option needs a file name")
    if os.path.isdir(path):
        raise _fail(option, path, "is a folder, expected a file name")
    _make_parent(option, path)
    try:
        if os.path.exists(path):
            with open(path, "ab"):
                pass
        else:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            os.close(fd)
            os.unlink(path)
    except OSError as exc:
        raise _fail(option, path, f"cannot write a file here ({exc.strerror})") from None


def check_output_dir(option: str, path: str | None) -> None:
    """`path` is (or is created now as) a folder this process can write files into."""
    if not path:
        return
    if os.path.exists(path) and not os.path.isdir(path):
        raise _fail(option, path, "is a file, expected a folder")
    try:
        os.makedirs(path, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".hdfra-write-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise _fail(option, path, f"cannot write files into this folder ({exc.strerror})") from None


def _key(path: str) -> str:
    return os.path.normcase(os.path.realpath(path))


def check_outputs(files: Mapping[str, str | None] | None = None, dirs: Mapping[str, str | None] | None = None,
                  *, inputs: Mapping[str, str | None] | None = None, stdout_ok: tuple[str, ...] = ("--json",)) -> None:
    """Check every output destination of a command before it starts working.

    files / dirs: {option: path or None}; inputs: {option or name: path} that no output
    may overwrite; stdout_ok: options for which ``-`` (stdout) is accepted."""
    files = {k: v for k, v in (files or {}).items() if v}
    dirs = {k: v for k, v in (dirs or {}).items() if v}
    seen: dict[str, str] = {}
    for option, path in files.items():
        if path == "-":
            continue
        other = seen.get(_key(path))
        if other:
            raise UserError(f"{other} and {option} name the same file {path}")
        seen[_key(path)] = option
    for name, path in (inputs or {}).items():
        if path and path != "-" and _key(path) in seen:
            raise UserError(f"{seen[_key(path)]} {path}: would overwrite the input {name}")
    for option, path in dirs.items():
        check_output_dir(option, path)
    for option, path in files.items():
        check_output_file(option, path, stdout_ok=option in stdout_ok)
