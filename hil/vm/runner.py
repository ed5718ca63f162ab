"""Host side of ``python -m hil.vm [OPTIONS] -- COMMAND [ARG...]``.

Boots Debian's kernel under qemu with virtme-ng (``vng --run KERNEL --disable-kvm``:
``-accel tcg``; KVM hangs on these machines), with the host's root filesystem shared
read-only, the project tree as a writable overlay (guest writes vanish with the guest),
and one host directory shared read-write (``HDFRA_VM_OUT``). Inside, a generated shell
script loads ``can can-raw can-dev vcan``, brings up ``vcan0`` and ``vcan1``, exports the
test environment and runs COMMAND from the project root with this interpreter
(``python``/``python3`` mean ``sys.executable``, also for COMMAND's own children).

Exit status: COMMAND's, or one of

* 2   -- a prerequisite is missing (kernel image, modules, qemu, virtme-ng, busybox) or
         bad usage; the message says what to install;
* 97  -- the guest booted but could not load the CAN modules or bring up vcan0;
* 98  -- the guest ended without reporting COMMAND's exit status (boot failure, panic);
* 124 -- the hard timeout (``--timeout``, default 900 s) expired; the guest was killed.
"""
from __future__ import annotations

import argparse
import glob
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from .guest import BUS2_ENV, BUS_ENV, IN_VM_ENV, OUT_ENV, PROJECT_ROOT

EXIT_MISSING = 2
EXIT_GUEST_SETUP = 97
EXIT_NO_STATUS = 98
EXIT_TIMEOUT = 124

DEFAULT_TIMEOUT_S = 900.0
CAN_MODULES = ("can", "can-raw", "can-dev", "vcan")
#: module files that must exist for a kernel to be usable (relative to /lib/modules/VER)
REQUIRED_MODULE_FILES = ("kernel/net/can/can.ko", "kernel/net/can/can-raw.ko",
                         "kernel/drivers/net/can/dev/can-dev.ko", "kernel/drivers/net/can/vcan.ko")
#: directories virtme-ng already overlays read-write in the guest
VNG_OVERLAID = ("/etc", "/lib", "/home", "/opt", "/srv", "/usr", "/var", "/tmp")

SETUP_HINT = "run tools/vm-setup.sh (apt-get install qemu-system-x86 linux-image-amd64 busybox-static can-utils kmod iproute2; pip install virtme-ng)"


class Missing(RuntimeError):
    """A prerequisite of the guest is missing; the message says what to install."""


def log(msg: str) -> None:
    sys.stdout.write(f"hil.vm: {msg}\n")
    sys.stdout.flush()


# ------------------------------------------------------------------ pre-flight

def _version_key(ver: str):
    return [int(x) if x.isdigit() else x for x in re.split(r"[.\-+]", ver)]


def _module_present(moddir: Path, rel: str) -> bool:
    return any((moddir / (rel + ext)).exists() for ext in ("", ".xz", ".zst", ".gz"))


def kernel_version(image: Path) -> str:
    name = image.name
    for prefix in ("vmlinuz-", "vmlinux-", "bzImage-"):
        if name.startswith(prefix):
            return name[len(prefix):]
    raise Missing(f"cannot tell the kernel version of {image} (expected /boot/vmlinuz-VERSION); "
                  "pass a Debian kernel image with --kernel")


def check_modules(version: str) -> Path:
    moddir = Path("/lib/modules") / version
    if not moddir.is_dir():
        raise Missing(f"no modules for kernel {version} ({moddir} missing): apt-get install linux-image-amd64")
    missing = [rel for rel in REQUIRED_MODULE_FILES if not _module_present(moddir, rel)]
    if missing:
        raise Missing(f"kernel {version} lacks CAN modules {missing} under {moddir}: "
                      "use Debian's linux-image-amd64 (apt-get install linux-image-amd64)")
    return moddir


def find_kernel(explicit: str | None = None) -> tuple[Path, str]:
    """The kernel image to boot and its version: ``explicit`` (``--kernel`` or
    ``HDFRA_VM_KERNEL``), else the newest ``/boot/vmlinuz-*`` whose modules include vcan."""
    explicit = explicit or os.environ.get("HDFRA_VM_KERNEL")
    if explicit:
        image = Path(explicit)
        if not image.is_file():
            raise Missing(f"kernel image {image} not found: apt-get install linux-image-amd64 "
                          "(installs /boot/vmlinuz-VERSION), or pass an existing --kernel")
        if not os.access(image, os.R_OK):
            raise Missing(f"kernel image {image} is not readable (run as root)")
        ver = kernel_version(image)
        check_modules(ver)
        return image, ver
    images = sorted(glob.glob("/boot/vmlinuz-*"), key=lambda p: _version_key(kernel_version(Path(p))),
                    reverse=True)
    if not images:
        raise Missing("no kernel image in /boot (/boot/vmlinuz-*): apt-get install linux-image-amd64")
    problems = []
    for p in images:
        image = Path(p)
        ver = kernel_version(image)
        try:
            check_modules(ver)
        except Missing as exc:
            problems.append(str(exc))
            continue
        if not os.access(image, os.R_OK):
            problems.append(f"{image} is not readable (run as root)")
            continue
        return image, ver
    raise Missing("no usable kernel in /boot: " + "; ".join(problems))


def find_tool(name: str, hint: str, extra_dirs: tuple[str, ...] = ()) -> str:
    for d in extra_dirs:
        cand = Path(d) / name
        if cand.is_file() and os.access(cand, os.X_OK):
            return str(cand)
    found = shutil.which(name)
    if not found:
        raise Missing(f"{name} not found: {hint}")
    return found


def preflight(args) -> dict:
    """Everything the guest needs, checked before booting. Raises ``Missing``."""
    py_bin = str(Path(sys.executable).parent)
    image, ver = find_kernel(args.kernel)
    qemu = find_tool("qemu-system-x86_64", "apt-get install qemu-system-x86")
    vng = args.vng or find_tool("vng", f"{sys.executable} -m pip install virtme-ng", (py_bin,))
    if not (Path(vng).is_file() and os.access(vng, os.X_OK)):
        raise Missing(f"vng {vng} not found or not executable: {sys.executable} -m pip install virtme-ng")
    virtme_run = find_tool("virtme-run", f"{sys.executable} -m pip install virtme-ng",
                           (str(Path(vng).parent), py_bin))
    busybox = None
    for cand in ("busybox-static", "busybox.static", "busybox"):
        busybox = shutil.which(cand) or (f"/bin/{cand}" if os.path.exists(f"/bin/{cand}") else None)
        if busybox:
            break
    if not busybox:
        raise Missing("busybox not found (virtme-ng builds the guest's initramfs with it): "
                      "apt-get install busybox-static")
    for tool, pkg in (("modprobe", "kmod"), ("ip", "iproute2")):
        if not (shutil.which(tool) or os.path.exists(f"/sbin/{tool}") or os.path.exists(f"/usr/sbin/{tool}")):
            raise Missing(f"{tool} not found (the guest uses the host's): apt-get install {pkg}")
    if not shutil.which("candump"):
        log("warning: candump not found (apt-get install can-utils); capture tests will fail")
    return {"kernel": image, "version": ver, "qemu": qemu, "vng": vng, "virtme_run": virtme_run,
            "busybox": busybox}


# ------------------------------------------------------------------ guest script

def guest_script(command: list[str], out: Path, root: Path, vcan1: bool) -> str:
    """The shell script the guest runs: modules, vcan interfaces, environment, COMMAND."""
    q = shlex.quote
    shim = out / ".bin"
    ifaces = ["vcan0"] + (["vcan1"] if vcan1 else [])
    argv = [sys.executable if a in ("python", "python3") and i == 0 else a for i, a in enumerate(command)]
    lines = [
        "#!/bin/sh",
        "# generated by python -m hil.vm; runs inside the guest",
        "up() { cut -d' ' -f1 /proc/uptime; }",
        'echo "hil.vm: guest up: kernel $(uname -r), $(nproc) CPUs, uptime $(up) s"',
        "for m in " + " ".join(CAN_MODULES) + "; do",
        '  modprobe "$m" || { echo "hil.vm: ERROR: modprobe $m failed in the guest (kernel $(uname -r);'
        ' modules from /lib/modules/$(uname -r)): install Debian\'s linux-image-amd64" >&2; exit %d; }' % EXIT_GUEST_SETUP,
        "done",
    ]
    for i in ifaces:
        lines += [
            f"ip link add dev {i} type vcan && ip link set up {i} || "
            f"{{ echo 'hil.vm: ERROR: cannot bring up {i} (ip link add dev {i} type vcan)' >&2; exit {EXIT_GUEST_SETUP}; }}",
        ]
    lines += [
        f'echo "hil.vm: {" ".join(ifaces)} up at uptime $(up) s"',
        f"export {IN_VM_ENV}=1",
        f"export {BUS_ENV}=socketcan:vcan0",
    ]
    if vcan1:
        lines.append(f"export {BUS2_ENV}=socketcan:vcan1")
    lines += [
        f"export {OUT_ENV}={q(str(out))}",
        f"export PATH={q(str(shim))}:{q(str(Path(sys.executable).parent))}:$PATH",
        f"export PYTHONPATH={q(str(root))}${{PYTHONPATH:+:$PYTHONPATH}}",
        "export PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1",
        f"cd {q(str(root))} || exit {EXIT_GUEST_SETUP}",
        f"echo {q('hil.vm: running: ' + shlex.join(argv))}",
        "t0=$(up)",
        shlex.join(argv),
        "rc=$?",
        f"echo $rc > {q(str(out / '.rc'))}",
        'echo "hil.vm: command exited with status $rc after $(echo "$(up) $t0" | awk \'{printf "%.1f", $1-$2}\') s in the guest"',
        "exit $rc",
    ]
    return "\n".join(lines) + "\n"


def write_guest_files(command: list[str], out: Path, root: Path, vcan1: bool) -> Path:
    shim = out / ".bin"
    shim.mkdir(parents=True, exist_ok=True)
    for name in ("python", "python3"):
        p = shim / name
        p.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} "$@"\n')
        p.chmod(0o755)
    script = out / ".guest.sh"
    script.write_text(guest_script(command, out, root, vcan1))
    script.chmod(0o755)
    rc = out / ".rc"
    if rc.exists():
        rc.unlink()
    return script


def vng_argv(tools: dict, script: Path, out: Path, root: Path, cpus: int, memory: str) -> list[str]:
    argv = [tools["vng"], "--run", str(tools["kernel"]), "--disable-kvm", "--user", "root",
            "--cpus", str(cpus), "--memory", memory, "--rwdir", str(out), "--cwd", str(root)]
    if not any(str(root) == d or str(root).startswith(d + "/") for d in VNG_OVERLAID):
        argv += ["--overlay-rwdir", str(root)]
    argv += ["--exec", f"sh {shlex.quote(str(script))}"]
    return argv


# ------------------------------------------------------------------ running

def _kill(proc: subprocess.Popen) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            return
        try:
            proc.wait(10)
            return
        except subprocess.TimeoutExpired:
            continue


def run_guest(argv: list[str], env: dict, timeout: float) -> tuple[int | None, dict]:
    """Run vng, echo its output live, kill it at ``timeout``. Returns (exit status or None
    on timeout, timings: boot_s = start to the 'vcan0 up' line)."""
    t0 = time.monotonic()
    timings: dict = {}
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=env, start_new_session=True)

    def pump():
        for raw in iter(proc.stdout.readline, b""):
            line = raw.decode(errors="replace")
            if "hil.vm: vcan0" in line and "boot_s" not in timings:
                timings["boot_s"] = time.monotonic() - t0
            sys.stdout.write(line)
            sys.stdout.flush()

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    try:
        rc = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        _kill(proc)
        rc = None
    except KeyboardInterrupt:
        _kill(proc)
        raise
    t.join(5)
    timings["total_s"] = time.monotonic() - t0
    return rc, timings


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m hil.vm",
        description="Boot Debian's kernel under qemu (tcg), bring up vcan0/vcan1 and run COMMAND "
                    "with this Python inside. Streams the guest's output; exits with COMMAND's status.",
        epilog="example: python -m hil.vm -- python -m pytest -m vcan tests/vcan   (see docs/vcan.md)")
    p.add_argument("--timeout", type=float, default=float(os.environ.get("HDFRA_VM_TIMEOUT", DEFAULT_TIMEOUT_S)),
                   help="hard limit for the whole guest, boot included, in s (default 900; HDFRA_VM_TIMEOUT)")
    p.add_argument("--kernel", help="kernel image (default: newest /boot/vmlinuz-* with CAN modules; HDFRA_VM_KERNEL)")
    p.add_argument("--cpus", type=int, default=2, help="guest CPUs (default 2)")
    p.add_argument("--memory", default="2G", help="guest memory (default 2G)")
    p.add_argument("--out", help="host directory shared read-write with the guest as HDFRA_VM_OUT "
                                 "(default: a new /tmp/hdfra-vm-* directory, kept)")
    p.add_argument("--no-vcan1", action="store_true", help="bring up vcan0 only")
    p.add_argument("--vng", help="virtme-ng's vng (default: beside this Python, else on PATH)")
    p.add_argument("--check", action="store_true", help="only check the prerequisites, do not boot")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARG...]")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = list(args.command)
    if command[:1] == ["--"]:
        command = command[1:]
    if not command and not args.check:
        log("ERROR: no command; usage: python -m hil.vm [OPTIONS] -- COMMAND [ARG...]")
        return EXIT_MISSING
    if args.timeout <= 0:
        log("ERROR: --timeout must be > 0")
        return EXIT_MISSING
    try:
        tools = preflight(args)
    except Missing as exc:
        log(f"ERROR: {exc}")
        log(f"hint: {SETUP_HINT}")
        return EXIT_MISSING
    log(f"kernel {tools['kernel']} ({tools['version']}), {tools['qemu']}, {tools['vng']}")
    if args.check:
        log("all prerequisites present")
        return 0

    root = PROJECT_ROOT
    out = Path(args.out).resolve() if args.out else Path(tempfile.mkdtemp(prefix="hdfra-vm-"))
    out.mkdir(parents=True, exist_ok=True)
    script = write_guest_files(command, out, root, vcan1=not args.no_vcan1)
    env = dict(os.environ)
    # vng calls virtme-run and qemu through PATH; the guest's PATH is set by the script
    env["PATH"] = os.pathsep.join([str(Path(tools["vng"]).parent), str(Path(sys.executable).parent),
                                   env.get("PATH", "/usr/bin:/bin")])
    argv_vng = vng_argv(tools, script, out, root, args.cpus, args.memory)
    log(f"booting (tcg, {args.cpus} CPUs, {args.memory}, timeout {args.timeout:.0f} s), "
        f"HDFRA_VM_OUT={out}")
    log("vng: " + shlex.join(argv_vng))
    rc, timings = run_guest(argv_vng, env, args.timeout)
    boot = timings.get("boot_s")
    boot_txt = f"vcan0 up {boot:.1f} s after start, " if boot is not None else ""
    if rc is None:
        log(f"ERROR: timeout: the guest ran longer than {args.timeout:.0f} s and was killed "
            f"({boot_txt or 'vcan0 never came up, '}raise --timeout or HDFRA_VM_TIMEOUT if the command needs longer)")
        return EXIT_TIMEOUT
    rc_file = out / ".rc"
    if not rc_file.exists():
        if rc == EXIT_GUEST_SETUP:
            log("ERROR: the guest could not load the CAN modules or bring up vcan0 (see above)")
            return EXIT_GUEST_SETUP
        log(f"ERROR: the guest ended (vng status {rc}) without running the command to its end: "
            "boot failure or kernel panic (see the output above)")
        return EXIT_NO_STATUS
    status = int(rc_file.read_text().strip() or EXIT_NO_STATUS)
    log(f"{boot_txt}guest total {timings['total_s']:.1f} s; command status {status}; outputs in {out}")
    return status
