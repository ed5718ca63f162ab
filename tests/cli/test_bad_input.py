"""Every bad input is refused before any work: one line `error: ...` naming the option,
key or file, exit code 2 (3: a peer that never answered), no traceback, no hang.

Each row: (tool, argv, exit code, a phrase the one line must contain). ``{name}`` in an
argument is a file of the ``files`` fixture (conftest.py). The first block is the table
of issue 17; the rest are the holes found around it.
"""
from __future__ import annotations

import pytest

from .conftest import assert_one_line_error, run_cli

LONG_SUM = "+".join(["t"] * 30000) + ";0;0"
LONG_NEG = "-" * 30000 + "t;0;0"

CASES = [
    # --- the table
    ("hdfra-hil", ["run", "--trajectory", "1/0;0;0"], 2, "the position is not a finite real number at t = 0 s"),
    ("hdfra-hil", ["run", "--trajectory", "'a';0;0"], 2, "'a' is not a real number"),
    ("hdfra-hil", ["run", "--trajectory", LONG_SUM], 2, "59999 characters, at most 500"),
    ("hdfra-hil", ["run", f"--trajectory={LONG_NEG}"], 2, "30001 characters, at most 500"),
    ("hdfra-hil", ["run", "--trajectory", "9**9**9**9;0;0"], 2, "not a finite real number at t = 0 s"),
    ("hdfra-hil", ["run", "--trajectory", "t**0.5;0;0"], 2, "joint 1"),
    ("hdfra-hil", ["run", "--trajectory", "sqrt(-1-t);0;0"], 2, "not a finite real number at t = 0 s"),
    ("hdfra-hil", ["run", "--trajectory", "{nan_csv}"], 2, "row 2 of the data holds a value that is not a finite"),
    ("hdfra-hil", ["run", "--json", "/proc/x.json"], 2, "--json /proc/x.json: cannot write"),
    ("hdfra-hil", ["table5", "--json", "/proc/x.json", "--out", "{tmp}"], 2, "--json /proc/x.json: cannot write"),
    ("hdfra-hil", ["model-info", "--json", "/proc/x.json"], 2, "--json /proc/x.json: cannot write"),
    ("hdfra-hil", ["run", "--out", "{file}"], 2, "is a file, expected a folder"),
    ("hdfra-hil", ["run", "--transport", "virtual", "--capture", "/proc/x.log"], 2, "--capture /proc/x.log: cannot write"),
    ("hdfra-hil", ["run", "--seed", "-1"], 2, "argument --seed: -1 is out of range"),
    ("hdfra-hil", ["run", "--fault", "crc:0.1"], 2, "bus profile cia has no E2E CRC (crc faults need hdfra-e2e)"),
    ("hdfra-hil", ["run", "--fault", "node-silence:ValveJ1@1s"], 2, "node-silence needs a bus transport"),
    ("hdfra-hil", ["run", "--transport", "virtual", "--fault", "estop@5s", "--duration", "2"], 2,
     "onset 5 s is not within the run"),
    ("hdfra-hil", ["run", "--set", "controller.beso.omega0_rad_s=1e30"], 2, "beso.omega0_rad_s: value 1e+30 violates"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--duration", "nan"], 2,
     "argument --duration: 'nan' is not a finite number"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--duration", "1e300"], 2,
     "argument --duration: 1e300 s is out of range"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--major-period-ms", "nan"], 2,
     "argument --major-period-ms: 'nan'"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--spin-us", "nan"], 2, "argument --spin-us: 'nan'"),
    ("hdfra-rt", ["timing-report", "{dir}"], 2, "is a folder, expected a timing log"),
    ("hdfra-rt", ["timing-report", "{log}", "--json", "/proc/r.json"], 2, "--json /proc/r.json: cannot write"),
    ("hdfra-rt", ["timing-report", "{log}", "--plot", "/proc/r.png"], 2, "--plot /proc/r.png: cannot write"),
    ("hdfra-hil", ["plant", "--bus", "virtual:cli-x", "--start-timeout", "nan"], 2, "argument --start-timeout: 'nan'"),
    ("hdfra-hil", ["plant", "--bus", "virtual:cli-nobody", "--start-timeout", "0.3"], 3,
     "no SYNC from a controller on virtual:cli-nobody within --start-timeout 0.3 s"),
    # --- trajectories: other ways to be wrong
    ("hdfra-hil", ["run", "--trajectory", "sin(t);0"], 2, "expected three expressions separated by ';', got 2"),
    ("hdfra-hil", ["run", "--trajectory", "__import__('os').getpid();0;0"], 2, "is not a function here"),
    ("hdfra-hil", ["run", "--trajectory", "t.real;0;0"], 2, "Attribute is not allowed"),
    ("hdfra-hil", ["run", "--trajectory", "sin(t,t);0;0"], 2, "sin takes exactly one argument"),
    ("hdfra-hil", ["run", "--trajectory", "x;0;0"], 2, "unknown name 'x'"),
    ("hdfra-hil", ["run", "--trajectory", "1e999;0;0"], 2, "the constant 1e999 is not a finite number"),
    ("hdfra-hil", ["run", "--trajectory", "exp(1000*t);0;0"], 2, "not a finite real number at t ="),
    ("hdfra-hil", ["run", "--trajectory", "sin(" * 40 + "t" + ")" * 40 + ";0;0"], 2, "levels deep, at most 32"),
    ("hdfra-hil", ["run", "--trajectory", "2*sin(t);0;0"], 2, "joint 1 reaches 1.3"),
    ("hdfra-hil", ["run", "--trajectory", "0.5*sin(11.8*t);0;0"], 2, "faster than its valve allows"),
    ("hdfra-hil", ["run", "--trajectory", "0;0.5*sin(6*t);0"], 2, "x its actuator's stall torque"),
    ("hdfra-hil", ["run", "--trajectory", "{file}.csv"], 2, "cannot read CSV"),
    ("hdfra-hil", ["run", "--trajectory", "{short_csv}"], 2, "at least 4"),
    # --- outputs
    ("hdfra-hil", ["run", "--capture", "{tmp}/c.log"], 2, "--capture needs a bus transport"),
    ("hdfra-hil", ["run", "--transport", "virtual", "--capture", "{tmp}/c.xyz"], 2, "unknown capture format '.xyz'"),
    ("hdfra-hil", ["run", "--timing-log", "{tmp}/t.htl"], 2, "--timing-log needs a bus transport"),
    ("hdfra-hil", ["run", "--transport", "virtual", "--json", "{tmp}/same", "--timing-log", "{tmp}/same"], 2,
     "--json and --timing-log name the same file"),
    ("hdfra-hil", ["run", "--json", "{dir}"], 2, "is a folder, expected a file name"),
    ("hdfra-hil", ["table5", "--capture", "{tmp}/c.log"], 2, "--capture needs a bus transport"),
    ("hdfra-rt", ["timing-report", "{log}", "--json", "{log}"], 2, "would overwrite the input LOG"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--timing-log", "/proc/x.htl"], 2,
     "--timing-log /proc/x.htl: cannot write"),
    ("hdfra-rt", ["bench", "--json", "/proc/b.json"], 2, "--json /proc/b.json: cannot write"),
    # --- numbers, parameters, files
    ("hdfra-hil", ["run", "--seed", "1.5"], 2, "'1.5' is not an integer"),
    ("hdfra-hil", ["run", "--duration", "nan"], 2, "argument --duration: 'nan'"),
    ("hdfra-hil", ["run", "--duration", "5000"], 2, "5000 s is out of range"),
    ("hdfra-hil", ["run", "--set", "plant.bulk_modulus=1e30"], 2, "hydraulics.bulk_modulus_pa: value 1e+30 violates"),
    ("hdfra-hil", ["run", "--set", "controller.beso.omega0_rad_s=300"], 2, "is not below the Nyquist rate"),
    ("hdfra-hil", ["run", "--set", "controller.srs.k1=nan"], 2, "srs.k1: value nan is not finite"),
    ("hdfra-hil", ["run", "--set", "controller.nominal.payload_mass_kg=1e9"], 2, "nominal.payload_mass_kg"),
    ("hdfra-hil", ["run", "--set", "nokey=1"], 2, "nokey: unknown key"),
    ("hdfra-hil", ["run", "--config", "{tmp}/missing.toml"], 2, "file not found"),
    ("hdfra-hil", ["run", "--config", "{bad_toml}"], 2, "malformed TOML"),
    ("hdfra-hil", ["run", "--plant", "{binary_toml}"], 2, "not UTF-8 text"),
    ("hdfra-hil", ["run", "--transport", "virtual", "--fault", "nonsense:1"], 2, "unknown fault kind 'nonsense'"),
    ("hdfra-hil", ["run", "--rt-priority", "100"], 2, "argument --rt-priority: 100 is out of range"),
    ("hdfra-hil", ["plant", "--bus", "virtual:x", "--substeps", "0"], 2, "argument --substeps: 0 is out of range"),
    ("hdfra-hil", ["plant", "--bus", "virtual:x", "--sync-timeout", "inf"], 2, "argument --sync-timeout: 'inf'"),
    ("hdfra-hil", ["bench", "--duration", "inf"], 2, "argument --duration: 'inf'"),
    ("hdfra-hil", ["model-info", "--set", "plant.payload_mass=-1"], 2, "arm.payload_mass_kg: value -1"),
    ("hdfra-hil", ["nonsense"], 2, "invalid choice: 'nonsense'"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--spin-us", "5000"], 2,
     "spin tail 5000 us must be in [0, substep period"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--substeps", "0"], 2, "argument --substeps: 0"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--rt-priority", "0"], 2, "--rt-priority must be"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--cpu", "-1"], 2, "argument --cpu: -1"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--boot-timeout", "-1"], 2,
     "argument --boot-timeout: -1"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--config", "{dir}"], 2, "is a folder, expected a TOML file"),
    ("hdfra-rt", ["run", "--bus", "nocolon", "--worker", "synthetic"], 2, "nocolon"),
    ("hdfra-rt", ["timing-report", "{tmp}/missing.htl"], 2, "no such file"),
    ("hdfra-rt", ["timing-report", "{garbage}"], 2, "not an hdfra timing log"),
    ("hdfra-rt", ["timing-report", "{bad_header}"], 2, "the header is corrupt (checksum mismatch)"),
    ("hdfra-rt", ["bus-load", "--major-period-ms", "nan"], 2, "argument --major-period-ms: 'nan'"),
    ("hdfra-rt", ["bus-load", "--substeps", "1e3"], 2, "'1e3' is not an integer"),
    ("hdfra-rt", ["bench", "--section", "loop", "--cycles", "-5"], 2, "argument --cycles: -5 is out of range"),
    ("hdfra-hil", ["model-info", "--set", "plant.arm.link3_length_m=100"], 2,
     "actuator 2 cannot hold the arm at rest"),
    ("hdfra-hil", ["run", "--set", "controller.schedule.substeps=3"], 2,
     "is not a whole multiple of the plant's integrator step"),
    ("hdfra-hil", ["plant", "--bus", "virtual:x", "--substeps", "3"], 2,
     "is not a whole multiple of the plant's integrator step"),
    # --- the safety supervisor's configuration
    ("hdfra-hil", ["run", "--safety", "{tmp}/missing.toml"], 2, "missing.toml: no such file"),
    ("hdfra-hil", ["table5", "--safety", "{dir}", "--out", "{tmp}"], 2, "is a folder, expected a TOML file"),
    ("hdfra-hil", ["run", "--safety", "{bad_toml}"], 2, "malformed TOML"),
    ("hdfra-hil", ["run", "--set", "safety.sync_window.max_lat=1"], 2, "unknown key (did you mean sync_window.max_late?)"),
    ("hdfra-hil", ["run", "--set", "safety.sync_window.max_late=0"], 2, "sync_window.max_late: value 0 violates"),
    ("hdfra-hil", ["run", "--transport", "virtual", "--set", "safety.sync_window.late_window_s=0.005"], 2,
     "a delayed EncoderJ1 would never trip"),
    ("hdfra-hil", ["fair-baselines", "--set", "safety.sync_window.max_late=1"], 2, "which has no supervisor"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--worker", "synthetic", "--safety", "{file}"], 2,
     "the synthetic worker has no supervisor"),
    ("hdfra-rt", ["run", "--bus", "virtual:x", "--config", "{file}", "--safety", "{tmp}/missing.toml"], 2,
     "no such file"),
]


def _ids():
    return [f"{i:02d}-{tool}-{' '.join(a[:40] for a in argv)[:60]}" for i, (tool, argv, _c, _n) in enumerate(CASES)]


@pytest.mark.parametrize("tool, argv, code, needle", CASES, ids=_ids())
def test_bad_input_is_one_line_error(tool, argv, code, needle, files, capsys):
    argv = [a.format(**files) if "{" in a and len(a) < 300 else a for a in argv]
    rc, _out, err = run_cli(tool, argv, capsys)
    assert_one_line_error(rc, err, code, needle)


def test_there_are_at_least_forty_cases_across_both_tools():
    assert len(CASES) >= 40
    assert {tool for tool, *_ in CASES} == {"hdfra-rt", "hdfra-hil"}


ENV_CASES = [
    ({"HDFRA_TRAJECTORY": "1/0;0;0"}, "HDFRA_TRAJECTORY '1/0': the position is not a finite real number"),
    ({"HDFRA_TRAJECTORY": "2*sin(t);0;0"}, "HDFRA_TRAJECTORY: joint 1 reaches"),
    ({"HDFRA_REFERENCE_S": "abc"}, "HDFRA_REFERENCE_S='abc': not a number of seconds"),
    ({"HDFRA_REFERENCE_S": "1e9"}, "HDFRA_REFERENCE_S='1e9': must be within"),
    ({"HDFRA_BOOT_TIMEOUT_S": "nan"}, "HDFRA_BOOT_TIMEOUT_S='nan': must be within"),
]


@pytest.mark.parametrize("env, needle", ENV_CASES, ids=[next(iter(e)) + "=" + next(iter(e.values())) for e, _ in ENV_CASES])
def test_the_deployed_controllers_environment_is_checked_like_its_options(env, needle, capsys, monkeypatch):
    """`hdfra-rt run` with the controller worker takes its reference and boot wait from
    the environment (systemd's EnvironmentFile): the same one-line rule."""
    from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE

    monkeypatch.setenv("HDFRA_REFERENCE_S", "5")
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    rc, _out, err = run_cli("hdfra-rt", ["run", "--bus", "virtual:cli-env", "--config", str(DEFAULT_CONTROLLER_FILE),
                                         "--duration", "0.1", "--progress", "off"], capsys)
    assert_one_line_error(rc, err, 2, needle)
