"""Helpers for code running where kernel CAN exists: inside ``python -m hil.vm``, or on a
machine with ``ip link add dev vcan0 type vcan``.

Nothing here needs the guest itself; everything needs a real SocketCAN interface (and
``candump`` from Debian's ``can-utils`` for :class:`CandumpCapture`). No function here
asserts anything about time: inside an emulated guest timing means nothing.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

#: set to ``1`` by the runner inside the guest
IN_VM_ENV = "HDFRA_IN_VM"
#: the bus the back-to-back tests use (``socketcan:vcan0`` inside the guest)
BUS_ENV = "HDFRA_TEST_BUS"
#: a second, independent bus (``socketcan:vcan1`` inside the guest)
BUS2_ENV = "HDFRA_TEST_BUS2"
#: a directory shared read-write with the host (captures, reports)
OUT_ENV = "HDFRA_VM_OUT"

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def in_guest() -> bool:
    """True inside ``python -m hil.vm``."""
    return os.environ.get(IN_VM_ENV) == "1"


def kernel_bus(env: Mapping[str, str] | None = None) -> str | None:
    """The ``socketcan:IFACE`` bus spec asked for with ``HDFRA_TEST_BUS``, else None."""
    spec = (os.environ if env is None else env).get(BUS_ENV, "")
    return spec if spec.startswith("socketcan:") else None


def iface_of(spec: str) -> str:
    """``socketcan:vcan0,bitrate=...`` -> ``vcan0``."""
    return spec.split(":", 1)[1].split(",", 1)[0]


def interface_exists(iface: str) -> bool:
    return os.path.exists(f"/sys/class/net/{iface}")


def out_dir() -> Path:
    """Where to leave files the host should see: ``HDFRA_VM_OUT`` (shared with the host
    by the runner), else a fresh temporary directory."""
    d = os.environ.get(OUT_ENV)
    p = Path(d) if d else Path(tempfile.mkdtemp(prefix="hdfra-vcan-"))
    p.mkdir(parents=True, exist_ok=True)
    return p


# ------------------------------------------------------------------ candump capture

def _rx_all_receivers(iface: str) -> int | None:
    """Number of unfiltered receivers (candump without filters is one) on ``iface``,
    from ``/proc/net/can/rcvlist_all``; None when the file is not there."""
    try:
        text = Path("/proc/net/can/rcvlist_all").read_text()
    except OSError:
        return None
    return sum(1 for line in text.splitlines() if line.split()[:1] == [iface])


class CandumpCapture:
    """``candump -L IFACE > path`` in the background, as a context manager.

    ``start`` returns once candump's socket is registered with the kernel (so no frame
    sent afterwards is missed); ``stop`` ends candump (SIGINT: it flushes its output) and
    returns the number of frames in the capture. With ``count`` candump exits by itself
    after that many frames (``candump -n``); ``wait`` waits for that.

    ``rcvbuf`` is candump's socket receive buffer (``candump -r``, forced as root): vcan
    delivers at once, and an emulated candump drains slower than a sender can send, so
    the default buffer (~300 frames) drops frames. 32 MiB holds ~40,000 frames. Drops
    still show as fewer frames in the capture than were sent.
    """

    def __init__(self, path: str | os.PathLike, iface: str = "vcan0", count: int | None = None,
                 candump: str | None = None, rcvbuf: int = 32 << 20):
        self.path = Path(path)
        self.iface = iface
        self.count = count
        self.rcvbuf = rcvbuf
        self.candump = candump or shutil.which("candump")
        self.proc: subprocess.Popen | None = None
        self._fh = None

    def start(self, ready_timeout: float = 20.0) -> "CandumpCapture":
        if not self.candump:
            raise RuntimeError("candump not found: apt-get install can-utils (tools/vm-setup.sh)")
        if not interface_exists(self.iface):
            raise RuntimeError(f"no CAN interface {self.iface!r} (ip link add dev {self.iface} type vcan)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        before = _rx_all_receivers(self.iface)
        argv = [self.candump, "-L"]
        if self.rcvbuf:
            argv += ["-r", str(int(self.rcvbuf))]
        if self.count is not None:
            argv += ["-n", str(int(self.count))]
        argv.append(self.iface)
        self._fh = open(self.path, "wb")
        self.proc = subprocess.Popen(argv, stdout=self._fh, stderr=subprocess.PIPE)
        t_end = time.monotonic() + ready_timeout
        while True:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace").strip()
                self._close_file()
                raise RuntimeError(f"candump exited at once ({self.proc.returncode}): {err}")
            now = _rx_all_receivers(self.iface)
            if now is None:           # no procfs view: give it a moment
                time.sleep(1.0)
                break
            if now > (before or 0):
                break
            if time.monotonic() > t_end:
                self.stop()
                raise RuntimeError(f"candump did not open {self.iface} within {ready_timeout} s")
            time.sleep(0.02)
        return self

    def wait(self, timeout: float = 60.0) -> int:
        """Wait for a ``count``-limited candump to finish; returns frames captured."""
        assert self.proc is not None
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
        return self.stop()

    def stop(self) -> int:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._close_file()
        return len(read_candump_log(self.path)) if self.path.exists() else 0

    def _close_file(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        if self.proc is not None and self.proc.stderr is not None:
            self.proc.stderr.close()

    def __enter__(self) -> "CandumpCapture":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


_LOG_LINE = re.compile(r"^\((?P<ts>[0-9.]+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]+)#(?P<data>[0-9A-Fa-f]*)")


@dataclass(frozen=True)
class LoggedFrame:
    timestamp: float
    iface: str
    frame_id: int
    data: bytes
    line: str


def read_candump_log(path: str | os.PathLike) -> list[LoggedFrame]:
    """Frames of a ``candump -L`` file (classic CAN data frames; other lines ignored)."""
    out = []
    for line in Path(path).read_text(errors="replace").splitlines():
        m = _LOG_LINE.match(line.strip())
        if m:
            out.append(LoggedFrame(float(m["ts"]), m["iface"], int(m["id"], 16),
                                   bytes.fromhex(m["data"]), line.strip()))
    return out


def cantools_decode(path: str | os.PathLike, dbc: str | os.PathLike,
                    single_line: bool = True) -> str:
    """``python -m cantools decode [-s] DBC < path`` with this Python; its stdout."""
    argv = [sys.executable, "-m", "cantools", "decode"] + (["-s"] if single_line else []) + [str(dbc)]
    with open(path, "rb") as fh:
        return subprocess.run(argv, stdin=fh, capture_output=True, text=True, check=True).stdout


@dataclass
class CaptureCheck:
    """Result of :func:`check_capture`."""
    frames: int = 0
    decoded_text: str = ""                                   # cantools decode -s output
    unknown: list[str] = field(default_factory=list)         # lines cantools did not know
    rejected: list[tuple[str, str]] = field(default_factory=list)  # (line, codec reason)
    by_message: Counter = field(default_factory=Counter)
    counters: dict[str, list[int]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.frames > 0 and not self.unknown and not self.rejected

    def summary(self) -> str:
        per = ", ".join(f"{n} x{c}" for n, c in sorted(self.by_message.items()))
        return (f"{self.frames} frames, {len(self.by_message)} messages, "
                f"{len(self.unknown)} unknown, {len(self.rejected)} rejected (counter/CRC/DLC/range)"
                f"{': ' + per if per else ''}")


def check_capture(path: str | os.PathLike, profile=None) -> CaptureCheck:
    """Check a ``candump -L`` capture against a bus profile's DBC (``profile``: a
    ``BusProfile`` as configured, or a name set up as the packaged configuration's [bus]
    does; None: the packaged configuration's profile), two independent ways:

    * ``cantools decode`` must know every frame (no "Unknown frame id");
    * the project's ``Codec`` (every endpoint, E2E state per message, in capture order)
      must accept every frame: right DLC, CRC-8 valid, alive counter advancing, values in
      range. Frames of messages without E2E are only checked for DLC and range.
    """
    import tempfile

    from hdfra_rt.can.codec import RX_OK, Codec
    from hdfra_rt.can.profile import BusProfile
    from hdfra_rt.config.controller import load_controller_config

    prof = profile if isinstance(profile, BusProfile) else load_controller_config().bus.profile(profile)
    frames = read_candump_log(path)
    res = CaptureCheck(frames=len(frames))
    with tempfile.TemporaryDirectory(prefix="hdfra-dbc-") as tmp:
        # the effective database (node ids, SYNC as configured): what cantools must know
        res.decoded_text = cantools_decode(path, prof.write_dbc(os.path.join(tmp, f"{prof.name}.dbc")))
    decoded_lines = [ln for ln in res.decoded_text.splitlines() if " :: " in ln]
    res.unknown = [ln for ln in decoded_lines if ":: Unknown frame id" in ln]
    if len(decoded_lines) != len(frames):
        res.unknown.append(f"cantools printed {len(decoded_lines)} decoded lines for {len(frames)} frames")
    codec = Codec(prof)
    for f in frames:
        d = codec.decode(f.frame_id, f.data)
        if d.status != RX_OK:
            res.rejected.append((f.line, d.reason))
            continue
        res.by_message[d.name] += 1
        if d.counter is not None:
            res.counters.setdefault(d.name, []).append(d.counter)
    return res


# ------------------------------------------------------------------ processes over the bus

@dataclass
class ProcessResult:
    name: str
    argv: list[str]
    returncode: int | None          # None: killed at the timeout
    output: str
    timed_out: bool = False


def run_processes(commands: Mapping[str, Sequence[str]], *, timeout: float = 600.0,
                  env: Mapping[str, str] | None = None, cwd: str | os.PathLike | None = None,
                  stream: bool = True, start_order_delay: float = 0.0) -> dict[str, ProcessResult]:
    """Run several commands at once as separate processes (e.g. the plant simulator and
    the controller, each with ``--bus socketcan:vcan0``) and wait for all of them.

    This is the hook for the two-process HIL case: start the plant and the controller,
    with :class:`CandumpCapture` around the call to record the bus, then compare the
    controller's metrics with the same case over ``virtual``. ``commands`` maps a name
    to an argv (``argv[0] == "python"`` means this interpreter). Each process gets
    ``env`` on top of the current environment. Output is collected per process and, with
    ``stream``, echoed live prefixed by the name. At ``timeout`` (a hang guard, not a
    timing check) every process still running is killed and marked ``timed_out``; when
    one process fails, the others are still waited for (a lockstep peer exits by its own
    watchdog, or at the timeout). ``start_order_delay`` seconds separate the starts, in
    the mapping's order (the plant, which answers, usually goes first).
    """
    full_env = dict(os.environ)
    full_env.update(env or {})
    full_env.setdefault("PYTHONUNBUFFERED", "1")
    procs: dict[str, subprocess.Popen] = {}
    outputs: dict[str, list[str]] = {}
    threads = []
    lock = threading.Lock()

    def pump(name, pipe):
        for raw in iter(pipe.readline, b""):
            line = raw.decode(errors="replace")
            outputs[name].append(line)
            if stream:
                with lock:
                    sys.stdout.write(f"[{name}] {line}")
                    sys.stdout.flush()
        pipe.close()

    try:
        for name, argv in commands.items():
            argv = list(argv)
            if argv and argv[0] in ("python", "python3"):
                argv[0] = sys.executable
            outputs[name] = []
            procs[name] = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL, env=full_env, cwd=cwd,
                                           start_new_session=True)
            t = threading.Thread(target=pump, args=(name, procs[name].stdout), daemon=True)
            t.start()
            threads.append(t)
            if start_order_delay:
                time.sleep(start_order_delay)
        deadline = time.monotonic() + timeout
        timed_out = set()
        for name, p in procs.items():
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                timed_out.add(name)
                _kill_group(p)
        for t in threads:
            t.join(5)
    finally:
        for p in procs.values():
            if p.poll() is None:
                _kill_group(p)
    return {name: ProcessResult(name, list(commands[name]), None if name in timed_out else p.returncode,
                                "".join(outputs[name]), name in timed_out)
            for name, p in procs.items()}


def _kill_group(p: subprocess.Popen) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(p.pid, sig)
        except (ProcessLookupError, PermissionError):
            return
        try:
            p.wait(5)
            return
        except subprocess.TimeoutExpired:
            continue
