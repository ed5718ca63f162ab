"""Helpers of the command-line tests: run a CLI in-process through its main(argv) and
read what it printed; files the bad-input cases point at."""
from __future__ import annotations

import pytest

from hdfra_rt.cli import main as rt_main
from hil.cli import main as hil_main

CLIS = {"hdfra-rt": rt_main, "hdfra-hil": hil_main}


def run_cli(tool: str, argv: list[str], capsys) -> tuple[int, str, str]:
    rc = CLIS[tool](argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def error_lines(err: str) -> list[str]:
    """stderr without warnings and blank lines (a refused input may warn before it errs)."""
    return [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]


def assert_one_line_error(rc: int, err: str, code: int, needle: str) -> None:
    lines = error_lines(err)
    assert "Traceback" not in err, err
    assert rc == code, err
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert needle in lines[0], err


@pytest.fixture(scope="session")
def files(tmp_path_factory):
    """Paths the bad-input cases name: an existing file, a folder, a CSV with a NaN, a
    malformed TOML, a valid timing log, a timing log with a corrupt header."""
    from hdfra_rt.rt import loop
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule

    d = tmp_path_factory.mktemp("cli")
    (d / "existing_file").write_text("x\n")
    (d / "folder").mkdir()
    (d / "nan.csv").write_text("0,0,0,0\n1,nan,0,0\n2,0,0,0\n3,0,0,0\n")
    (d / "short.csv").write_text("0,0,0,0\n1,0,0,0\n")
    (d / "bad.toml").write_text("[srs\nk1 = 1\n")
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    log = d / "ok.htl"
    Runtime(Schedule(), lambda s: loop.CycleWorker(), clock=loop.SimClock(), timing_log=str(log),
            max_cycles=50).run()
    data = bytearray(log.read_bytes())
    data[40] ^= 0xFF                      # inside the header JSON: its checksum fails
    (d / "bad_header.htl").write_bytes(bytes(data))
    (d / "garbage.htl").write_bytes(b"not a log at all")
    return {k: str(d / v) for k, v in {
        "file": "existing_file", "dir": "folder", "nan_csv": "nan.csv", "short_csv": "short.csv",
        "bad_toml": "bad.toml", "binary_toml": "binary.toml", "log": "ok.htl", "bad_header": "bad_header.htl",
        "garbage": "garbage.htl", "tmp": ""}.items()}
