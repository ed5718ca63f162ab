"""Benchmark section "codec" of ``hdfra-rt bench``: compiled codec against cantools.

``run_codec_bench(profile) -> dict`` measures, on the cyclic frames of a bus profile's
schedule (``profile``: a name; as the default controller configuration sets it up; same
frames, same physical values for both):

* ``encode_us`` / ``decode_us``: the compiled per-message codec as the loop calls it
  (cimported cdef methods, nogil), microseconds per frame, median and p99 of batches;
* ``cantools_encode_us`` / ``cantools_decode_us``: ``Message.encode`` (strict, scaled)
  and ``Message.decode`` (scaled, ``decode_choices=False``) of cantools;
* ``cantools_ratio``: the smaller of the two speed-ups (cantools time / codec time);
* ``substep_us``: one whole fast substep, the busiest of the schedule (decode_into of
  every input frame + encode of SYNC and the profile's setpoint frames: one shared
  frame, or one RPDO per valve); ``substep_all_inputs_us`` the same with every cyclic
  input frame at once (upper bound);
* ``python_api``: the Python-level wrappers (``Codec.encode``/``Codec.decode``,
  ``ControllerCodec.decode_message_to`` from a python-can Message) for reference.
"""
from __future__ import annotations

import random
import statistics
import time

TARGET_RATIO = 10.0
TARGET_SUBSTEP_US = 10.0


def _stats(samples_ns) -> dict:
    xs = sorted(float(x) for x in samples_ns)
    n = len(xs)
    return {"median": statistics.median(xs) / 1000.0,
            "p99": xs[min(n - 1, int(0.99 * n))] / 1000.0, "samples": n}


def sample_values(codec, name: str, rng: random.Random) -> list[float]:
    """Physical values within the DBC range of every data signal of ``name``."""
    msg = codec.db.get_message_by_name(name)
    out = []
    for sname in codec.signal_names(name):
        sig = msg.get_signal_by_name(sname)
        lo = sig.minimum if sig.minimum is not None else 0.0
        hi = sig.maximum if sig.maximum is not None else 1.0
        raw_lo = -(-(lo - sig.offset) // sig.scale)
        raw_hi = (hi - sig.offset) // sig.scale
        raw = rng.randint(int(raw_lo), int(raw_hi))
        out.append(raw * sig.scale + sig.offset)
    return out


def run_codec_bench(profile: str | None = None, batches: int = 4000, cantools_batches: int = 400,
                    seed: int = 1) -> dict:
    import numpy as np

    from . import _codec_timing
    from ..can.codec import Codec, ControllerCodec, MeasurementBuffer
    from ..config.controller import load_controller_config

    import can

    rng = random.Random(seed)
    bus = load_controller_config().bus
    prof = bus.profile(profile)
    sched = prof.schedule()
    db = prof.db
    cyclic = [e.message for e in sched.entries]
    any_node = Codec(prof)                  # encodes and decodes everything

    def controller():
        return ControllerCodec(prof, bus=bus)

    ctrl = controller()

    # ---- frames: each message 16 times with consecutive alive counters, interleaved
    values = {n: sample_values(any_node, n, rng) for n in cyclic}
    frames = []                             # (name, id, bytes, values)
    for c in range(16):
        for n in cyclic:
            frames.append((n, any_node.frame_id(n), any_node.encode(n, values[n], counter=c), values[n]))

    def pack(rows):
        ids = np.array([r[1] for r in rows], dtype=np.uint32)
        data = np.zeros((len(rows), 8), dtype=np.uint8)
        dlc = np.array([len(r[2]) for r in rows], dtype=np.intc)
        for i, r in enumerate(rows):
            data[i, : len(r[2])] = np.frombuffer(r[2], dtype=np.uint8)
        return ids, data, dlc

    ids, data, dlc = pack(frames)
    out = np.zeros(batches, dtype=np.float64)
    dec_codec = Codec(prof)
    bad = _codec_timing.time_decode(dec_codec, ids, data, dlc, out)
    if bad:
        raise RuntimeError(f"bench frames rejected by the decoder: {bad}")
    decode = _stats(out)

    idx = np.array([any_node.index(n) for n in cyclic], dtype=np.intc)
    vals = np.zeros((len(cyclic), 12), dtype=np.float64)
    for i, n in enumerate(cyclic):
        vals[i, : len(values[n])] = values[n]
    bad = _codec_timing.time_encode(Codec(prof), idx, vals, out)
    if bad:
        raise RuntimeError(f"bench values rejected by the encoder: {bad}")
    encode = _stats(out)

    # ---- controller fast path: decode_into over the frames the controller consumes
    rx = [f for f in frames if ctrl.consumes(f[1])]
    rids, rdata, rdlc = pack(rx)
    bad = _codec_timing.time_decode_into(controller(), rids, rdata, rdlc, out)
    decode_into = _stats(out)

    # ---- cantools on the same frames
    cmsgs = {n: db.get_message_by_name(n) for n in cyclic}
    ct_enc_inputs = []
    for name, fid, raw, v in frames[: len(cyclic)]:
        m = cmsgs[name]
        full = m.decode(raw, decode_choices=False)
        ct_enc_inputs.append((m, full))
    ct_dec_inputs = [(cmsgs[f[0]], f[2]) for f in frames[: len(cyclic)]]
    enc_ns, dec_ns = [], []
    pc = time.perf_counter_ns
    for _ in range(cantools_batches):
        t0 = pc()
        for m, d in ct_enc_inputs:
            m.encode(d)
        enc_ns.append((pc() - t0) / len(ct_enc_inputs))
        t0 = pc()
        for m, raw in ct_dec_inputs:
            m.decode(raw, decode_choices=False)
        dec_ns.append((pc() - t0) / len(ct_dec_inputs))
    ct_encode, ct_decode = _stats(enc_ns), _stats(dec_ns)

    # ---- Python-level API (reference)
    py_codec = Codec(prof)
    py_dec_codec = Codec(prof)
    py_ctrl = controller()
    buf = MeasurementBuffer()
    py_msgs = [can.Message(arbitration_id=f[1], data=f[2], is_extended_id=False) for f in rx]
    py_enc, py_dec, py_into = [], [], []
    for _ in range(cantools_batches):
        t0 = pc()
        for n in cyclic:
            py_codec.encode(n, values[n])
        py_enc.append((pc() - t0) / len(cyclic))
        t0 = pc()
        for f in frames:
            py_dec_codec.decode(f[1], f[2])
        py_dec.append((pc() - t0) / len(frames))
        t0 = pc()
        for m in py_msgs:
            py_ctrl.decode_message_to(buf, m)
        py_into.append((pc() - t0) / len(py_msgs))

    # ---- one fast substep: the busiest one of the schedule, and all inputs at once
    def substep_inputs(names):
        rows = []
        for c in range(16):
            row = [(n, any_node.frame_id(n), any_node.encode(n, values[n], counter=c), None)
                   for n in names]
            rows.append(row)
        n_in = len(names)
        sids = np.zeros((16, n_in), dtype=np.uint32)
        sdata = np.zeros((16, n_in, 8), dtype=np.uint8)
        sdlc = np.zeros((16, n_in), dtype=np.intc)
        for r, row in enumerate(rows):
            for i, (_, fid, raw, _) in enumerate(row):
                sids[r, i] = fid
                sdlc[r, i] = len(raw)
                sdata[r, i, : len(raw)] = np.frombuffer(raw, dtype=np.uint8)
        return sids, sdata, sdlc

    sync_inputs = [e.message for e in sched.entries if e.trigger == "sync"]
    per = [sched.due(k, trigger="sync") for k in range(sched.hyperperiod_substeps())]
    busiest_k = max(range(len(per)), key=lambda k: (len(per[k]), sched.substep_bits()[k]))
    busiest = per[busiest_k]
    currents = np.array([0.01, -0.02, 0.02])
    sub = np.zeros(batches, dtype=np.float64)
    # the setpoint frames the controller sends in its busiest substep (all of them)
    tx = np.array([i for i in range(ctrl.n_tx) if ctrl.tx_frame(i)[3]], dtype=np.intc)
    tx_names = [ctrl.tx_frame(i)[0] for i in tx]
    bad = _codec_timing.time_substep(controller(), *substep_inputs(busiest), tx, currents, sub)
    if bad:
        raise RuntimeError(f"substep bench rejected {bad} frames")
    substep = _stats(sub)
    bad = _codec_timing.time_substep(controller(), *substep_inputs(sync_inputs), tx, currents, sub)
    substep_all = _stats(sub)

    enc_ratio = ct_encode["median"] / encode["median"]
    dec_ratio = ct_decode["median"] / decode["median"]
    ratio = min(enc_ratio, dec_ratio)
    return {
        "profile": prof.name,
        "frames": len(cyclic),
        "messages": cyclic,
        "encode_us": encode,
        "decode_us": decode,
        "decode_into_us": decode_into,
        "cantools_encode_us": ct_encode,
        "cantools_decode_us": ct_decode,
        "encode_ratio": enc_ratio,
        "decode_ratio": dec_ratio,
        "cantools_ratio": ratio,
        "substep_us": substep,
        "substep_frames": {"substep_index": busiest_k, "decoded": busiest,
                           "encoded": [db.get_message_by_frame_id(ctrl.sync_id).name] + tx_names},
        "substep_all_inputs_us": substep_all,
        "substep_all_inputs_frames": len(sync_inputs) + 1 + len(tx_names),
        "python_api": {
            "encode_us": _stats(py_enc), "decode_us": _stats(py_dec),
            "decode_message_to_us": _stats(py_into),
        },
        "targets": {"cantools_ratio_min": TARGET_RATIO, "substep_us_max": TARGET_SUBSTEP_US},
        "meets_targets": bool(ratio >= TARGET_RATIO and substep["median"] <= TARGET_SUBSTEP_US),
    }


def run_codec_section(quick: bool = False) -> dict:
    """The ``codec`` section of ``hdfra-rt bench``: every bus profile. The top-level keys
    stay those of the hdfra-e2e profile (the figures this section has always printed);
    ``by_profile.<name>`` holds each profile's, side by side."""
    from ..can.profile import list_profiles

    kw = {"batches": 800, "cantools_batches": 100} if quick else {}
    by = {name: run_codec_bench(name, **kw) for name in list_profiles()}
    out = dict(by["hdfra-e2e"])
    out["by_profile"] = by
    out["meets_targets"] = all(r["meets_targets"] for r in by.values())
    return out


if __name__ == "__main__":  # pragma: no cover - manual use
    import json

    print(json.dumps(run_codec_section(), indent=2))
