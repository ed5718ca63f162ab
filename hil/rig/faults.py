"""Fault injection for the HIL rig: specifications, a frame-level injector on the plant
simulator's device frames, and device-level hooks on ``hil.rig.devices.DeviceSet``.

Grammar of one ``--fault SPEC`` (repeatable; docs/safety.md has the table)::

    SPEC   := KIND [":" ARG] ["@" ONSET ["+" DURATION]] ("," KEY "=" VALUE)*
    ONSET, DURATION := number [s | ms]          (default unit s; no "@": from t = 0)
    ARG    := probability (0..1) | target | duration (delay)

    drop:0.05                  every device frame dropped with probability 0.05
    drop:EncoderJ2@2s+0.5s     every EncoderJ2 frame dropped in [2.0, 2.5) s (also 0x1A1)
    drop:EncoderJ2@2s,p=0.3    ... with probability 0.3
    delay:5ms@2s               every device frame held back 5 ms (whole substeps); ,id=TARGET limits it
    duplicate:0.1  duplicate:PressureJ1@2s       frames sent twice (the copy repeats the counter)
    reorder:0.05   reorder:EncoderJ1@2s          a frame held back behind the next frame of its id
    crc:PressureJ1@2s  crc:0.01                  CRC byte corrupted (E2E messages only: hdfra-e2e)
    stuck-counter:EncoderJ3@2s                   alive counter frozen, CRC still valid (hdfra-e2e)
    timeout:PressureJ1@2s      the TPDO stops (aliases: encoder-timeout:J2, pressure-timeout:J1,
                               strain-timeout, valve-status-timeout:J3)
    sensor-stuck:pressure-J1@2s   the node repeats its last reading (encoder-Jx, pressure-Jx, strain)
    sensor-nan:encoder-J1@2s      a NaN inside the sensor: status ALARM/FAULT, EMCY SENSOR, value at
                                  the signal's lower end (NaN cannot travel in an integer signal);
                                  cia: EMCY and the device's alarm / AI status object only
    sensor-range:pressure-J2@2s   a reading beyond the sensor's range (,value=X): clamped, status
                                  OVER_RANGE (encoder: ALARM), EMCY
    node-silence:ValveJ1@2s       no frame at all from the node (TPDO, heartbeat, EMCY)
    amp-fault:J3@2s               the amplifier goes FAULT_DISABLED and sends EMCY (,code=NAME)
    estop@2s[+1s]                 an external E-stop: hdfra-e2e: EStop ACTIVE on the bus (every
                                  major cycle), the amplifiers act on it (,reason=NAME); cia (no
                                  E-stop frame): an E-stop relay master's NMT STOP to all nodes
                                  (every major cycle): the valves leave OPERATIONAL and disable
    bus-error@2s+0.1s             CAN error frames, ,rate=N per substep (1), ,p=P frames lost (0)
    kill-plant@2s                 the plant process dies: nothing more from any device
    kill-controller@2s            the controller process is killed (callback of the harness)
    sync-jitter:10us[@2s+1s]      direct only: every SYNC (the devices' sample and the valves'
                                  latch) taken late by |N(0, 10 us)|, seeded; sync-jitter:FILE.npz
                                  replays the offsets a real-time run measured (`hdfra-hil run
                                  --mode realtime --out DIR` writes them: sync_k, sync_offset_s);
                                  sync-jitter:measured, the packaged ones (hil/data)

Wiring in the plant simulator (per SYNC n at node time t; ``k`` below is the SYNC count n,
monotonic, so delays are exact substeps in lockstep)::

    inj.before_sync(n, t, devices)          # device-level hooks, before the devices sample
    res = devices.sync(k_schedule, truth, t)
    frames = inj.on_sync(n, t, res.frames, devices)
    send_frames(bus, frames)                # ErrorFrame items become error frames
    ... asynchronous responses: send_frames(bus, inj.filter_async(t, frames))

Random decisions come from one ``random.Random`` per fault seeded from (seed, index):
deterministic for a seed, and adding a fault does not change the others' draws.
"""
from __future__ import annotations

import math
import random
import re
from pathlib import Path
from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple

from hdfra_rt.errors import UserError

FRAME_KINDS = ("drop", "delay", "duplicate", "reorder", "crc", "stuck-counter", "timeout",
               "node-silence", "bus-error", "kill-plant")
DEVICE_KINDS = ("sensor-stuck", "sensor-nan", "sensor-range", "amp-fault", "estop")
PROCESS_KINDS = ("kill-controller",)
TIMING_KINDS = ("sync-jitter",)
#: SYNC offsets measured in a real-time run (two processes over unixcan, CC, 10 s, 2-core VM,
#: 2026-12-23: |offset| p50 2 us, p99 17 us, p99.9 255 us): sync-jitter:measured
MEASURED_OFFSETS = Path(__file__).resolve().parents[1] / "data" / "sync_offsets_measured.npz"
KINDS = FRAME_KINDS + DEVICE_KINDS + PROCESS_KINDS + TIMING_KINDS
ALIASES = {"encoder-timeout": "Encoder", "pressure-timeout": "Pressure",
           "valve-status-timeout": "ValveStatus", "strain-timeout": "StrainL3"}
#: which kinds take a probability, a target, a duration as ARG
_PROB_OR_TARGET = ("drop", "duplicate", "reorder", "crc")
_TARGET = ("stuck-counter", "timeout", "node-silence", "sensor-stuck", "sensor-nan", "sensor-range",
           "amp-fault")
_NO_ARG = ("estop", "bus-error", "kill-plant", "kill-controller")
_PARAMS = {"drop": {"p"}, "delay": {"id"}, "duplicate": {"p"}, "reorder": {"p"}, "crc": {"p"},
           "sensor-range": {"value"}, "amp-fault": {"code"}, "estop": {"reason"},
           "bus-error": {"rate", "p"}}
SENSOR_DEFAULT_RANGE = {"encoder": 30.0, "pressure": 40e6, "strain": 5e-3}

# Linux CAN error classes (hdfra_rt.can.bus): protocol violation + bus error
CAN_ERR_PROT_BUSERROR = 0x008 | 0x080


class ErrorFrame(NamedTuple):
    """A CAN error frame in a frame list (unpacks like (frame_id, data)): ``frame_id``
    is the error class (linux/can/error.h), sent with ``is_error_frame`` set."""

    frame_id: int = CAN_ERR_PROT_BUSERROR
    data: bytes = bytes(8)


@dataclass(frozen=True)
class Fault:
    kind: str
    spec: str
    onset_s: float = 0.0
    duration_s: float | None = None          # None: until the end of the run
    probability: float | None = None
    target: str | None = None                # DBC message, node, sensor (kind-specific)
    frame_ids: tuple[int, ...] = ()          # frames the fault acts on (empty: all device frames)
    delay_s: float = 0.0
    params: dict = field(default_factory=dict)

    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.onset_s + self.duration_s

    def active(self, t):
        """At time ``t`` (s; or an array of times: a mask)."""
        return (self.onset_s - 1e-9 <= t) & (t < self.end_s - 1e-9)


def _bad(spec: str, problem: str) -> UserError:
    return UserError(f"--fault {spec!r}: {problem}")


def _time(spec: str, text: str, what: str) -> float:
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ms|us|s)?\s*", text)
    if not m:
        raise _bad(spec, f"{what} {text!r} is not a time (e.g. 2.0s, 500ms, 20us)")
    v = float(m.group(1)) * {"ms": 1e-3, "us": 1e-6}.get(m.group(2) or "s", 1.0)
    if not math.isfinite(v) or v > 1e6:
        raise _bad(spec, f"{what} {text!r} is out of range")
    return v


def _prob(spec: str, text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        raise _bad(spec, f"{text!r} is not a probability") from None
    if not 0.0 <= p <= 1.0:
        raise _bad(spec, f"probability {p:g} outside 0..1")
    return p


def _profile(profile):
    """A ``BusProfile`` (or a name; None: the default profile)."""
    from hdfra_rt.can.profile import load_profile

    return load_profile(profile)


def _message(spec: str, db, text: str):
    """A DBC message from a name or a frame id (0x1A1, 417)."""
    try:
        fid = int(text, 0)
    except ValueError:
        fid = None
    try:
        if fid is not None:
            return db.get_message_by_frame_id(fid)
        return db.get_message_by_name(text)
    except KeyError:
        raise _bad(spec, f"no DBC message {text!r}") from None


def _device_message(spec, db, text):
    msg = _message(spec, db, text)
    if "Controller" in msg.senders:
        raise _bad(spec, f"{msg.name} is sent by the controller, not by a device")
    return msg


def _joint(spec: str, text: str) -> int:
    m = re.fullmatch(r"J([123])", text.strip())
    if not m:
        raise _bad(spec, f"{text!r} is not a joint (J1, J2, J3)")
    return int(m.group(1)) - 1


def _sensor(spec: str, text: str) -> tuple[str, int]:
    t = text.strip()
    m = re.fullmatch(r"(encoder|pressure)-?(J[123])", t, re.IGNORECASE) or \
        re.fullmatch(r"(Encoder|Pressure)(J[123])", t)
    if m:
        return m.group(1).lower(), int(m.group(2)[1]) - 1
    if t.lower() in ("strain", "strain-l3", "strainl3"):
        return "strain", 0
    raise _bad(spec, f"{text!r} is not a sensor (encoder-J1..J3, pressure-J1..J3, strain)")


def parse_fault(spec: str, profile=None) -> Fault:
    """One --fault SPEC against a bus profile (its frames, its E2E signals)."""
    """Parse one fault specification (grammar in the module docstring). Raises
    ``UserError`` (one line naming the spec and the problem)."""
    if not isinstance(spec, str) or not spec.strip():
        raise _bad(str(spec), "empty fault specification")
    text = spec.strip()
    head, *raw_params = text.split(",")
    params: dict[str, str] = {}
    for p in raw_params:
        if "=" not in p or not p.split("=", 1)[0].strip():
            raise _bad(spec, f"parameter {p!r} is not KEY=VALUE")
        k, v = p.split("=", 1)
        params[k.strip()] = v.strip()
    when = None
    if "@" in head:
        head, when = head.rsplit("@", 1)
    kind, _, arg = head.partition(":")
    kind = kind.strip().lower()
    arg = arg.strip()
    alias_prefix = None
    if kind in ALIASES:
        alias_prefix = ALIASES[kind]
        kind = "timeout"
    if kind not in KINDS:
        raise _bad(spec, f"unknown fault kind {kind!r} (one of {', '.join(KINDS + tuple(ALIASES))})")
    allowed = _PARAMS.get(kind, set())
    for k in params:
        if k not in allowed:
            raise _bad(spec, f"unknown parameter {k!r} for {kind}"
                             + (f" (allowed: {', '.join(sorted(allowed))})" if allowed else ""))
    onset, duration = 0.0, None
    if when is not None:
        on, plus, dur = when.partition("+")
        onset = _time(spec, on, "onset")
        if plus:
            duration = _time(spec, dur, "duration")
            if duration <= 0:
                raise _bad(spec, "duration must be > 0")
    prof = _profile(profile)
    db = prof.db
    e2e = prof.e2e
    prob = None
    target = None
    ids: tuple[int, ...] = ()
    delay = 0.0
    extra: dict = {}
    if kind in _NO_ARG:
        if arg:
            raise _bad(spec, f"{kind} takes no argument (got {arg!r})")
        if kind in ("kill-plant", "kill-controller", "estop") and when is None:
            raise _bad(spec, f"{kind} needs an onset (e.g. {kind}@2s)")
    elif kind == "sync-jitter":
        if not arg:
            raise _bad(spec, "sync-jitter needs an RMS time, a file or 'measured' "
                             "(e.g. sync-jitter:10us, sync-jitter:run.npz, sync-jitter:measured)")
        if arg == "measured":           # the packaged offsets of a real-time run (hil/data)
            extra = {"file": str(MEASURED_OFFSETS)}
        elif arg.lower().endswith(".npz"):
            extra = {"file": arg}
        else:
            delay = _time(spec, arg, "jitter")
            if not 0.0 < delay <= 1e-3:
                raise _bad(spec, "jitter must be in (0, 1 ms]")
    elif kind == "delay":
        if not arg:
            raise _bad(spec, "delay needs a duration (e.g. delay:5ms@2s)")
        delay = _time(spec, arg, "delay")
        if delay <= 0:
            raise _bad(spec, "delay must be > 0")
        if "id" in params:
            msg = _device_message(spec, db, params["id"])
            target, ids = msg.name, (msg.frame_id,)
    elif kind in _PROB_OR_TARGET:
        if not arg:
            raise _bad(spec, f"{kind} needs a probability or a target (e.g. {kind}:0.05)")
        if re.fullmatch(r"[0-9.eE+-]+", arg) and not arg.lower().startswith("0x"):
            prob = _prob(spec, arg)
        else:
            msg = _device_message(spec, db, arg)
            target, ids = msg.name, (msg.frame_id,)
            prob = _prob(spec, params["p"]) if "p" in params else 1.0
        if kind == "crc" and e2e is None:
            raise _bad(spec, f"bus profile {prof.name} has no E2E CRC (crc faults need hdfra-e2e)")
        if kind == "crc" and target is not None:
            if not any(s.name == e2e.crc for s in db.get_message_by_name(target).signals):
                raise _bad(spec, f"{target} has no E2E CRC")
    elif kind in ("stuck-counter", "timeout"):
        if not arg and alias_prefix != "StrainL3":
            raise _bad(spec, f"{kind} needs a target message")
        if alias_prefix is not None:
            name = alias_prefix if alias_prefix == "StrainL3" and arg in ("", "L3", "StrainL3") else None
            if name is None:
                if alias_prefix == "StrainL3":
                    raise _bad(spec, f"{arg!r}: strain-timeout takes L3 (or nothing)")
                name = f"{alias_prefix}J{_joint(spec, arg) + 1}"
            msg = _device_message(spec, db, name)
        else:
            msg = _device_message(spec, db, arg)
        if kind == "stuck-counter" and (e2e is None or not any(s.name == e2e.counter for s in msg.signals)):
            raise _bad(spec, f"{msg.name} has no alive counter (bus profile {prof.name})")
        target, ids = msg.name, (msg.frame_id,)
    elif kind == "node-silence":
        nodes = [n.name for n in db.nodes if n.name != "Controller"]
        if arg not in nodes:
            raise _bad(spec, f"{arg!r} is not a device node ({', '.join(nodes)})")
        target = arg
        ids = tuple(m.frame_id for m in db.messages if arg in m.senders)
    elif kind in ("sensor-stuck", "sensor-nan", "sensor-range"):
        if not arg:
            raise _bad(spec, f"{kind} needs a sensor (encoder-J1, pressure-J2, strain)")
        typ, j = _sensor(spec, arg)
        target = f"{typ}-J{j + 1}" if typ != "strain" else "strain"
        extra = {"sensor": typ, "joint": j}
        if kind == "sensor-range":
            try:
                extra["value"] = float(params.get("value", SENSOR_DEFAULT_RANGE[typ]))
            except ValueError:
                raise _bad(spec, f"value {params['value']!r} is not a number") from None
            if not math.isfinite(extra["value"]):
                raise _bad(spec, "value must be finite")
    elif kind == "amp-fault":
        j = _joint(spec, arg)
        target = f"ValveJ{j + 1}"
        extra = {"joint": j, "code": params.get("code", "DEVICE_HARDWARE")}
        codes = {str(v) for v in db.get_message_by_name(f"Emcy{target}").get_signal_by_name("ErrorCode").choices.values()}
        if extra["code"] not in codes or extra["code"] == "ERROR_RESET":
            raise _bad(spec, f"code {extra['code']!r} is not an EMCY error code of the DBC")
    if kind == "estop":
        extra = {"reason": params.get("reason", "OPERATOR")}
        if prof.has("estop.reason"):
            ref = prof.require("estop.reason")
            reasons = {str(v) for v in db.get_message_by_name(ref.message).get_signal_by_name(ref.signal).choices.values()}
            if extra["reason"] not in reasons or extra["reason"] == "NONE":
                raise _bad(spec, f"reason {extra['reason']!r} is not in the DBC table EStopReason")
        elif "reason" in params:
            raise _bad(spec, f"bus profile {prof.name} has no E-stop frame to carry a reason")
    if kind == "bus-error":
        try:
            extra = {"rate": int(params.get("rate", "1"))}
        except ValueError:
            raise _bad(spec, f"rate {params['rate']!r} is not an integer") from None
        if not 1 <= extra["rate"] <= 100:
            raise _bad(spec, "rate must be 1..100 error frames per substep")
        prob = _prob(spec, params["p"]) if "p" in params else 0.0
    if kind in ("drop", "duplicate", "reorder", "crc") and prob is None:
        raise _bad(spec, "missing probability")
    return Fault(kind, text, onset, duration, prob, target, ids, delay, extra)


def parse_faults(specs: Iterable[str] | None, profile=None) -> list[Fault]:
    return [parse_fault(s, profile) for s in (specs or ())]


# ----------------------------------------------------------------------------- timing
def sync_lateness(faults: Iterable[Fault], seed: int, n: int, h: float) -> tuple["np.ndarray", dict] | None:
    """The direct transport's SYNC times: how late SYNC k (k = 0..n) is taken, in s, from
    the ``sync-jitter`` faults (summed), and a summary; None without one. Offsets beyond
    half a substep are clamped there: a real-time loop that late overruns, and the direct
    loop has no overruns (the summary counts them)."""
    import numpy as np

    from ..metrics import offset_stats_us

    jit = [(i, f) for i, f in enumerate(faults) if f.kind == "sync-jitter"]
    if not jit:
        return None
    d = np.zeros(n + 1)
    t = np.arange(n + 1) * h
    sources = []
    for i, f in jit:
        on = f.active(t)
        if "file" in f.params:
            k, off = _offsets_file(f)
            keep = (k >= 0) & (k <= n)
            add = np.zeros(n + 1)
            add[k[keep]] = off[keep]
            sources.append(f"{f.params['file']} ({int(keep.sum())} SYNCs)")
        else:
            rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, i, 0x5F1])
            add = np.abs(rng.normal(0.0, f.delay_s, n + 1))
            sources.append(f"|N(0, {f.delay_s * 1e6:g} us)|")
        d += np.where(on, add, 0.0)
    clamped = int(np.count_nonzero(np.abs(d) > 0.5 * h))
    d = np.clip(d, -0.5 * h, 0.5 * h)
    # the same figures a real-time run reports (sampling.jitter_us), about the median
    return d, {"kind": "sync-jitter", "sources": sources, "jitter_us": offset_stats_us(d - np.median(d)),
               "clamped": clamped}


def _offsets_file(f: Fault):
    import numpy as np

    path = f.params["file"]
    try:
        with np.load(path, allow_pickle=False) as z:
            if "sync_k" not in z.files or "sync_offset_s" not in z.files:
                raise _bad(f.spec, f"{path} has no sync_k / sync_offset_s arrays (a real-time run's "
                                   "`hdfra-hil run --mode realtime --out DIR` writes them)")
            k = np.asarray(z["sync_k"], dtype=np.int64)
            off = np.asarray(z["sync_offset_s"], dtype=float)
    except (OSError, ValueError, EOFError) as exc:
        raise _bad(f.spec, f"cannot read {path}: {exc}") from None
    if k.shape != off.shape or k.ndim != 1 or not np.all(np.isfinite(off)):
        raise _bad(f.spec, f"{path}: sync_k and sync_offset_s must be 1-D, of one length, finite")
    return k, off


# ----------------------------------------------------------------------------- injector

class _E2E:
    """CRC byte and alive-counter position of each E2E message (the profile's E2E
    signals in its DBC; none in a profile without E2E)."""

    def __init__(self, profile):
        self.crc_byte: dict[int, int] = {}
        self.counter: dict[int, tuple[int, int]] = {}
        e2e = profile.e2e
        if e2e is None:
            return
        for m in profile.db.messages:
            sigs = {s.name: s for s in m.signals}
            if e2e.crc in sigs and e2e.counter in sigs:
                self.crc_byte[m.frame_id] = sigs[e2e.crc].start // 8
                c = sigs[e2e.counter]
                self.counter[m.frame_id] = (c.start, c.length)

    def get_counter(self, fid: int, data: bytes) -> int:
        start, n = self.counter[fid]
        word = int.from_bytes(data, "little")
        return (word >> start) & ((1 << n) - 1)

    def set_counter(self, fid: int, data: bytes, value: int) -> bytes:
        from hdfra_rt.can.codec import crc8

        start, n = self.counter[fid]
        mask = ((1 << n) - 1) << start
        word = int.from_bytes(data, "little")
        word = (word & ~mask) | ((value << start) & mask)
        b = bytearray(word.to_bytes(len(data), "little"))
        i = self.crc_byte[fid]
        b[i] = crc8(bytes(b), fid, i)
        return bytes(b)


class _State:
    def __init__(self, fault: Fault, rng: random.Random):
        self.f = fault
        self.rng = rng
        self.onset: float | None = None       # first time the fault had an effect
        self.affected = 0
        self.done = False
        self.queue: list[tuple[int, tuple]] = []     # delay: (release n, frame)
        self.held: dict[int, tuple] = {}             # reorder: id -> frame
        self.last_counter: dict[int, int] = {}       # stuck-counter
        self.stuck: dict[int, int] = {}
        self.installed = False
        self.n0 = 0
        self.undo: list[Callable[[], None]] = []

    def hit(self, t: float, n: int = 1) -> None:
        if self.onset is None:
            self.onset = t
        self.affected += n


class FaultInjector:
    """Applies a list of faults to the plant simulator's device frames and devices.

    ``FaultInjector(faults, seed=0, *, profile=None, substep_s=0.001, major_substeps=10,
    on_kill_controller=None, on_kill_plant=None)``: ``faults`` are ``Fault`` objects or
    spec strings. ``on_kill_controller()`` is called once at the onset of
    ``kill-controller`` (the harness kills the process); ``on_kill_plant()`` once at the
    onset of ``kill-plant`` (e.g. ``os.kill(os.getpid(), SIGKILL)`` in a plant process
    on vcan); without it the plant goes silent (every frame dropped from then on).
    """

    def __init__(self, faults, seed: int = 0, *, profile=None, substep_s: float = 0.001, major_substeps: int = 10,
                 on_kill_controller: Callable[[], None] | None = None,
                 on_kill_plant: Callable[[], None] | None = None):
        from hdfra_rt.can.codec import Codec

        self.profile = _profile(profile)
        self.db = self.profile.db
        self.faults = [f if isinstance(f, Fault) else parse_fault(f, self.profile) for f in (faults or ())]
        for f in self.faults:
            if f.kind in TIMING_KINDS:
                raise _bad(f.spec, "a direct-transport fault (--transport direct): over a bus in real time "
                                   "the loop's own SYNC jitter is the real one (the result's sampling.jitter_us)")
        self.seed = int(seed)
        self.substep_s = float(substep_s)
        self.major_substeps = int(major_substeps)
        self.states = [_State(f, random.Random((self.seed << 20) + 7919 * i + 1)) for i, f in enumerate(self.faults)]
        self.e2e = _E2E(self.profile)
        self.sender = {m.frame_id: (m.senders[0] if m.senders else None) for m in self.db.messages}
        self.codec = Codec(self.profile)         # frames the injector itself puts on the bus
        self.on_kill_controller = on_kill_controller
        self.on_kill_plant = on_kill_plant
        self.plant_killed = False
        self.controller_killed = False
        self.t = 0.0
        self.n = -1
        self._extra: list = []                   # device-hook frames for the next on_sync

    # ------------------------------------------------------------------ device level
    def before_sync(self, n: int, t: float, devices=None) -> None:
        """Device-level hooks for SYNC ``n`` at node time ``t`` (call before
        ``devices.sync``). Frames the hooks cause are added by the next ``on_sync``."""
        self.n, self.t = n, t
        for st in self.states:
            f = st.f
            if f.kind in DEVICE_KINDS:
                if devices is None:
                    continue
                if f.active(t) and not st.installed:
                    self._install(st, t, devices)
                elif st.installed and not f.active(t) and not st.done:
                    for u in reversed(st.undo):
                        u()
                    st.undo.clear()
                    st.done = True
                    if f.kind == "estop" and self.profile.has("estop.active"):
                        self._extra += devices.estop(False, t)
                        self._extra.append(self._estop_frame(0, 0))
                if f.kind == "estop" and st.installed and not st.done and \
                        (n - st.n0) % self.major_substeps == 0:
                    self._extra.append(self._estop_frame(1, self._estop_reason(f)))
                    st.hit(t, 0)
            elif f.kind == "kill-controller" and f.active(t) and not st.installed:
                st.installed = True
                st.hit(t)
                self.controller_killed = True
                if self.on_kill_controller is not None:
                    self.on_kill_controller()
            elif f.kind == "kill-plant" and f.active(t) and not st.installed:
                st.installed = True
                st.hit(t)
                self.plant_killed = True
                if self.on_kill_plant is not None:
                    self.on_kill_plant()

    def _estop_reason(self, f: Fault) -> int:
        if not self.profile.has("estop.reason"):
            return 0
        ref = self.profile.require("estop.reason")
        table = {str(v): int(k) for k, v in self.db.get_message_by_name(ref.message).get_signal_by_name(ref.signal).choices.items()}
        return table[f.params["reason"]]

    def _estop_frame(self, active: int, reason: int) -> tuple[int, bytes]:
        """The external E-stop on the bus: the E-stop frame (profiles with one), else an
        E-stop relay master's NMT STOP to every node."""
        if self.profile.has("estop.active"):
            name = self.profile.require("estop.active").message
            return self.codec.frame_id(name), self.codec.encode(name, (active, reason))
        nmt = self.profile.require("nmt.command").message
        stop = {str(v): int(k) for k, v in self.db.get_message_by_name(nmt).get_signal_by_name(
            self.profile.require("nmt.command").signal).choices.items()}["STOP"]
        return self.codec.frame_id(nmt), self.codec.encode(nmt, (stop, 0))

    def _install(self, st: _State, t: float, devices) -> None:
        f = st.f
        st.installed = True
        st.n0 = self.n
        st.hit(t)
        if f.kind == "amp-fault":
            v = devices.valves[f.params["joint"]]
            v.amp.device_fault(f.params["code"], t)
            v.emit(v.amp.emcy_out)
            return
        if f.kind == "estop":
            st.undo.append(lambda: None)
            if self.profile.has("estop.active"):
                self._extra += devices.estop(True, t, self._estop_reason(f))
            else:                       # the relay master's NMT STOP reaches every node
                self._extra += devices.nmt("STOP", 0, t)
            return
        typ, j = f.params["sensor"], f.params["joint"]
        node = devices.encoders[j] if typ == "encoder" else devices.pressures[j] if typ == "pressure" else devices.strain
        orig = node.sample
        if f.kind == "sensor-stuck":
            frozen: list = []

            def sample(*args, _orig=orig, _frozen=frozen):
                if not _frozen:
                    _frozen.append(_orig(*args))
                return _frozen[0]
        elif f.kind == "sensor-nan":
            dev = node.enc if typ == "encoder" else node.dev
            setter = dev.set_alarm if typ == "encoder" else dev.set_fault
            setter(True)
            st.undo.append(lambda: setter(False))
            if getattr(node, "mapped", False):
                # cia: the device reports the fault (EMCY, its alarm / AI status object);
                # its PDO keeps an integer process value, there is no status field to carry it
                return
            if typ == "encoder":
                lo = (node.q_pos.phys_lo,)
            elif typ == "pressure":
                lo = (node.q_a.phys_lo, node.q_b.phys_lo)
            else:
                lo = (node.q1.phys_lo, node.q2.phys_lo)

            def sample(*args, _orig=orig, _lo=lo):
                r = _orig(*args)
                return (r[0], *_lo)
        else:   # sensor-range
            value = f.params["value"]
            if typ == "strain":
                dev = node.dev
                orig_true = dev.true_strain
                dev.true_strain = lambda p1, p2, _o=orig_true, _v=value: (_v, _o(p1, p2)[1])
                st.undo.append(lambda: delattr(dev, "true_strain"))
                return
            if typ == "encoder":
                def sample(angle, t_, _orig=orig, _v=value):
                    return _orig(_v, t_)
            else:
                def sample(pa, pb, t_, _orig=orig, _v=value):
                    return _orig(_v, pb, t_)
        node.sample = sample
        st.undo.append(lambda: delattr(node, "sample"))

    # ------------------------------------------------------------------ frame level
    def on_sync(self, n: int, t: float, frames: list, devices=None) -> list:
        """The frames of SYNC ``n`` (node time ``t``) after the frame-level faults;
        device-hook frames (EMCY of an injected E-stop, the EStop frames) first."""
        self.n, self.t = n, t
        out = self._extra + list(frames)
        self._extra = []
        for st in self.states:
            out = self._apply(st, n, t, out)
        return out

    def filter_async(self, t: float, frames: list) -> list:
        """Frames sent outside a SYNC (responses to NMT, EMCY on reception): the faults
        that do not need the SYNC clock (drop, silence, corruption). SDO answers (0x580 +
        node: commissioning, before the loop) pass untouched: a frame fault is a condition
        of the process data; commissioning's own errors have their tests (tests/commissioning)."""
        sdo = [f for f in frames if 0x580 < f[0] <= 0x5FF]
        if sdo:
            frames = [f for f in frames if not 0x580 < f[0] <= 0x5FF]
        out = list(frames)
        for st in self.states:
            if st.f.kind in ("drop", "duplicate", "crc", "stuck-counter", "timeout", "node-silence",
                             "kill-plant"):
                out = self._apply(st, self.n, t, out)
        return sdo + out if sdo else out

    def _targets(self, f: Fault, fid: int) -> bool:
        return not f.frame_ids or fid in f.frame_ids

    def _apply(self, st: _State, n: int, t: float, frames: list) -> list:
        f = st.f
        k = f.kind
        if k == "delay":
            return self._delay(st, n, t, frames)
        if k == "reorder":
            return self._reorder(st, t, frames)
        if k == "stuck-counter":
            return self._stuck_counter(st, t, frames)
        if k == "kill-plant":
            if self.plant_killed or f.active(t):
                if frames:
                    st.hit(t, len(frames))
                return []
            return frames
        if not f.active(t):
            return frames
        rng = st.rng
        out = []
        if k in ("drop", "timeout", "node-silence"):
            p = 1.0 if k != "drop" else f.probability
            for fr in frames:
                if not isinstance(fr, ErrorFrame) and self._targets(f, fr[0]) and (p >= 1.0 or rng.random() < p):
                    st.hit(t)
                    continue
                out.append(fr)
            return out
        if k == "duplicate":
            for fr in frames:
                out.append(fr)
                if not isinstance(fr, ErrorFrame) and self._targets(f, fr[0]) and rng.random() < f.probability:
                    out.append(fr)
                    st.hit(t)
            return out
        if k == "crc":
            for fr in frames:
                fid, data = fr
                if not isinstance(fr, ErrorFrame) and fid in self.e2e.crc_byte and self._targets(f, fid) \
                        and rng.random() < f.probability:
                    b = bytearray(data)
                    b[self.e2e.crc_byte[fid]] ^= 0x5A
                    fr = (fid, bytes(b))
                    st.hit(t)
                out.append(fr)
            return out
        if k == "bus-error":
            p = f.probability or 0.0
            for fr in frames:
                if p > 0 and not isinstance(fr, ErrorFrame) and rng.random() < p:
                    continue
                out.append(fr)
            out.extend(ErrorFrame() for _ in range(f.params["rate"]))
            st.hit(t, f.params["rate"])
            return out
        return frames

    def _delay(self, st: _State, n: int, t: float, frames: list) -> list:
        f = st.f
        d = max(1, int(round(f.delay_s / self.substep_s)))
        out = []
        if f.active(t):
            keep = []
            for fr in frames:
                if not isinstance(fr, ErrorFrame) and self._targets(f, fr[0]):
                    st.queue.append((n + d, fr))
                    st.hit(t)
                else:
                    keep.append(fr)
            frames = keep
        due = [fr for rel, fr in st.queue if rel <= n]
        if due:
            st.queue = [(rel, fr) for rel, fr in st.queue if rel > n]
        return due + frames + out

    def _reorder(self, st: _State, t: float, frames: list) -> list:
        f = st.f
        out = []
        active = f.active(t)
        for fr in frames:
            if isinstance(fr, ErrorFrame):
                out.append(fr)
                continue
            fid = fr[0]
            held = st.held.pop(fid, None)
            if held is not None:
                out.append(fr)           # the newer frame overtakes the held one
                out.append(held)
                continue
            if active and self._targets(f, fid) and st.rng.random() < f.probability:
                st.held[fid] = fr
                st.hit(t)
                continue
            out.append(fr)
        if not active and st.held:
            out.extend(st.held.values())
            st.held.clear()
        return out

    def _stuck_counter(self, st: _State, t: float, frames: list) -> list:
        f = st.f
        out = []
        for fr in frames:
            if isinstance(fr, ErrorFrame) or fr[0] not in f.frame_ids:
                out.append(fr)
                continue
            fid, data = fr
            if f.active(t):
                value = st.stuck.setdefault(fid, st.last_counter.get(fid, self.e2e.get_counter(fid, data)))
                data = self.e2e.set_counter(fid, data, value)
                st.hit(t)
            else:
                st.last_counter[fid] = self.e2e.get_counter(fid, data)
            out.append((fid, data))
        return out

    # ------------------------------------------------------------------ results
    def records(self) -> list[dict]:
        """One dict per fault: kind, spec, target, scheduled_s (the spec's onset),
        onset_s (first time it changed a frame or a device; None if never), end_s
        (None: open), affected (frames or actions)."""
        out = []
        for st in self.states:
            f = st.f
            out.append({"kind": f.kind, "spec": f.spec, "target": f.target, "scheduled_s": f.onset_s,
                        "onset_s": st.onset, "end_s": None if f.duration_s is None else f.end_s,
                        "affected": st.affected})
        return out


def send_frames(bus, frames) -> int:
    """Send a frame list on an ``hdfra_rt.can.bus.CanBus``: (id, bytes) as data frames,
    ``ErrorFrame`` items as error frames (python-can ``is_error_frame``; the virtual bus
    delivers them, a SocketCAN socket cannot transmit them). Returns frames sent."""
    import can

    sent = 0
    for fr in frames:
        if isinstance(fr, ErrorFrame):
            ok = bus.send(can.Message(arbitration_id=fr.frame_id, data=fr.data, is_error_frame=True,
                                      is_extended_id=False))
        else:
            ok = bus.send_frame(fr[0], fr[1])
        sent += 1 if ok else 0
    return sent


class FaultyBus:
    """A ``CanBus`` wrapper for the plant side: ``send_frame``/``send`` go through
    ``injector.filter_async``; ``sync(n, t, frames, devices)`` applies ``on_sync`` and
    sends. Everything else (``bus``, ``stats``, ``drain``, ``capture``, ``shutdown``) is
    the wrapped bus's."""

    def __init__(self, bus, injector: FaultInjector):
        self._bus = bus
        self.injector = injector

    def send_frame(self, frame_id: int, data: bytes) -> bool:
        frames = self.injector.filter_async(self.injector.t, [(frame_id, data)])
        return send_frames(self._bus, frames) == len(frames) and bool(frames)

    def send(self, msg) -> bool:
        if msg.is_error_frame:
            return self._bus.send(msg)
        return self.send_frame(msg.arbitration_id, bytes(msg.data))

    def sync(self, n: int, t: float, frames: list, devices=None) -> int:
        return send_frames(self._bus, self.injector.on_sync(n, t, frames, devices))

    def __getattr__(self, name):
        return getattr(self._bus, name)
