"""The systemd unit works as shipped: the project installs from its wheel into a fresh
virtualenv, and the unit's ExecStart command line, expanded as systemd expands it, runs
that venv's `hdfra-rt` (for a second, on a virtual bus, with the synthetic worker).

Cost: the wheel build reuses the extensions compiled in place (HDFRA_REUSE_INPLACE=1,
setup.py): seconds after `pip install -e .` (CI); a tree whose .pyx changed since its
in-place build recompiles those modules (in parallel). The venv sees the system's
site-packages for the dependencies (numpy, scipy, python-can, cantools, matplotlib: no
download); the test checks that hdfra itself is imported from the venv.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "deploy" / "hdfra-rt.service"
VENV_IN_UNIT = "/opt/hdfra/venv"
SKIP = ("build", "dist", "out", ".git", ".hypothesis", ".pytest_cache", "__pycache__", "runs")


def unit_settings(text: str) -> dict[str, list[str]]:
    """key -> values of the [Service] section (continuation lines joined)."""
    text = re.sub(r"\\\n\s*", " ", text)
    out: dict[str, list[str]] = {}
    section = None
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line
            continue
        key, _, value = line.partition("=")
        out.setdefault(f"{section}{key}", []).append(value)
    return out


def unit_environment(settings: dict[str, list[str]]) -> dict[str, str]:
    env: dict[str, str] = {}
    for value in settings.get("[Service]Environment", []):
        for word in shlex.split(value):
            k, _, v = word.partition("=")
            env[k] = v.replace("%%", "%")
    return env


def expand_exec(line: str, env: dict[str, str]) -> list[str]:
    """systemd's rules: ``%%`` is ``%``; ``$X`` alone is X split at whitespace (zero or
    more words); ``${X}`` is X's value within its word."""
    argv = []
    for word in shlex.split(line.lstrip("@-:+!")):
        word = word.replace("%%", "%")
        m = re.fullmatch(r"\$([A-Za-z_][A-Za-z0-9_]*)", word)
        if m:
            argv.extend(env.get(m.group(1), "").split())
            continue
        argv.append(re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}", lambda g: env.get(g.group(1), ""), word))
    return argv


def test_unit_exec_start_runs_the_venv_entry_point():
    settings = unit_settings(UNIT.read_text())
    (exec_start,) = settings["[Service]ExecStart"]
    argv = expand_exec(exec_start, unit_environment(settings))
    assert argv[0] == f"{VENV_IN_UNIT}/bin/hdfra-rt" and argv[1] == "run"
    assert "--boot-timeout" in argv and argv[argv.index("--boot-timeout") + 1] == "0"
    assert "--require-rt" in argv and "--timing-log" in argv
    assert settings["[Service]RestartPreventExitStatus"] == ["2"]   # input errors only: 1 and 3 restart


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    """The wheel of this tree, installed into a fresh venv."""
    tmp = tmp_path_factory.mktemp("deploy")
    src = tmp / "src"
    # a copy of the tree (with its in-place build products): the build writes only there
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(*SKIP, "*.egg-info"))
    env = dict(os.environ, HDFRA_REUSE_INPLACE="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
    env.pop("PYTHONPATH", None)
    dist = tmp / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(dist), str(src)], check=True, env=env, cwd=tmp, timeout=1800)
    (wheel,) = dist.glob("hdfra-*.whl")
    assert re.search(r"-cp\d+-cp\d+-linux_", wheel.name), wheel.name       # a binary wheel
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True, timeout=300)
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall",
                    str(wheel)], check=True, env=env, cwd=tmp, timeout=600)
    return venv, env, wheel


def test_the_wheel_installs_a_working_hdfra_rt_into_a_fresh_venv(venv, tmp_path):
    venv_dir, env, _wheel = venv
    where = subprocess.run([str(venv_dir / "bin" / "python"), "-c",
                            "import hdfra_rt, hdfra_rt.rt.loop as l, scipy; print(hdfra_rt.__file__); print(l.__file__)"],
                           check=True, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    for path in where.stdout.split():
        assert path.startswith(str(venv_dir)), where.stdout          # the venv's copy, compiled parts too
    # the unit's ExecStart, with the site values a test machine can run: a virtual bus, the
    # synthetic worker (no devices), no real-time settings, one second, logs in a temp folder
    settings = unit_settings(UNIT.read_text())
    unit_env = unit_environment(settings)
    unit_env.update(HDFRA_BUS="virtual:unit-test", HDFRA_WORKER="synthetic",
                    HDFRA_TIMING_LOG=str(tmp_path / "timing-%Y%m%d-%H%M%S.htl"), HDFRA_OPTIONS="--duration 1")
    (exec_start,) = settings["[Service]ExecStart"]
    argv = expand_exec(exec_start, unit_env)
    argv[0] = argv[0].replace(VENV_IN_UNIT, str(venv_dir))
    run = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "stopped: done" in run.stderr
    (log,) = tmp_path.glob("timing-*.htl")                              # strftime expanded: one log per start
    report = subprocess.run([str(venv_dir / "bin" / "hdfra-rt"), "timing-report", str(log)], capture_output=True,
                            text=True, env=env, cwd=tmp_path, timeout=120)
    assert report.returncode == 0 and "complete" in report.stdout, report.stderr


def test_the_wheel_carries_every_data_file_the_packages_load(venv):
    """Every file of the packaged folders that is not code (EDS, DBC, TOML, headers) is in the
    wheel: `pip install .` then `hdfra-hil table5` must find the devices' EDS files."""
    import zipfile

    _venv_dir, _env, wheel = venv
    tracked = subprocess.run(["git", "-C", str(ROOT), "ls-files", "hdfra_rt", "hil", "firmware_model", "can_dbc"],
                             check=True, capture_output=True, text=True, timeout=60).stdout.split()
    data = {f for f in tracked if not f.endswith((".py", ".c"))}
    assert any(f.endswith(".eds") for f in data) and any(f.endswith(".dbc") for f in data)
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    assert sorted(data - names) == []


def test_the_installed_wheel_runs_a_hil_case_on_the_standard_profile(venv, tmp_path):
    """The README's main job from the installed copy: a cia device set (EDS files) on a HIL case."""
    venv_dir, env, _wheel = venv
    code = ("import hil, firmware_model; from hil.harness import run_case; "
            "r = run_case('cc', 'paper-nominal', transport='virtual', mode='lockstep', duration_s=1.1); "
            "print(firmware_model.__file__); print(r.summary['bus_profile'], r.summary['metrics']['rmse_rad'])")
    run = subprocess.run([str(venv_dir / "bin" / "python"), "-c", code], capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    where, result = run.stdout.split("\n")[:2]
    assert where.startswith(str(venv_dir)) and result.startswith("cia"), run.stdout


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verifies_the_unit(venv, tmp_path):
    """The unit as shipped, with its two executables pointed at this machine's copies
    (the venv above, the tree's can0-setup): systemd finds nothing to complain about."""
    venv_dir, _env, _wheel = venv
    text = UNIT.read_text().replace(VENV_IN_UNIT, str(venv_dir)).replace(
        "/usr/local/lib/hdfra/can0-setup", str(ROOT / "deploy" / "can0-setup"))
    unit = tmp_path / "hdfra-rt.service"
    unit.write_text(text)
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=120)
    problems = [ln for ln in (res.stdout + res.stderr).splitlines()
                if "hdfra-rt.service" in ln and "User=" not in ln and "Group=" not in ln]
    assert res.returncode == 0 or not problems, res.stdout + res.stderr
    assert not problems, problems
