"""The loop bench's deployed-node worker: the real ControllerNode (hdfra_rt/node.pyx) with
the packaged composite controller, stepped by the loop as `hdfra-rt run` steps it, over a
socket bus (unixcan, socketcan) on its FrameIO, against stand-in devices.

Per substep the node does what it does deployed (SYNC out, the wait for this SYNC's
answers, recv_batch + decode_into, the CC step, the setpoint frames out), so the bench's
drain and compute figures are the deployed path's. The stand-in devices are scaffolding on
the other endpoint of the same bus: just before the node's substep they queue the
answers to the SYNC it is about to send (the substep the loop gives it, skipped periods
included: every frame the profile's schedule has its devices send on that SYNC, signals
at 0: a static arm; encoded once, or per frame where the profile's E2E counters need it),
so the node's wait finds them there; after the substep they read what the node sent.
Those few sends fall in the wake-to-drained interval ("bus drained"). No safety supervisor is attached (the
stand-ins send no heartbeats; it would trip and send the safe frames from Python).
"""
from __future__ import annotations

from typing import Any


class DeployedNodeWorker:
    """``ctrl_bus``: the controller's python-can endpoint; ``plant_io``: a FrameIO on
    the stand-in devices' endpoint; ``path``: the node's FrameIO ("raw", "python-can")."""

    def __init__(self, ctrl_bus: Any, plant_io: Any, cycles: int, path: str = "raw", spec: str = "bench"):
        from ..can.bus import CanBus
        from ..can.codec import Codec, ControllerCodec
        from ..config.controller import load_controller_config
        from ..core.controllers import make_controller
        from ..node import ControllerNode
        from ..reference import paper_reference_table

        cfg = load_controller_config()
        prof = cfg.bus.profile()
        codec = ControllerCodec(prof, bus=cfg.bus)
        ctrl = make_controller("cc", cfg)
        ctrl.set_reference(paper_reference_table(None, cycles * cfg.substep_s + 1.0, cfg.substep_s), cfg.substep_s)
        schedule = prof.schedule(cfg.major_period_s, cfg.substeps)
        self.bus = CanBus(ctrl_bus, spec, spec.split(":", 1)[0], spec, rx_ids=codec.rx_ids)
        self.node = ControllerNode(self.bus, ctrl, schedule, codec)
        self.node.open_io(path=path)
        self.plant = plant_io
        self.hyper = schedule.hyperperiod_substeps()
        db = prof.db
        self.substep_s = cfg.substep_s
        live = bool(prof.e2e)             # counters / CRCs: encode each frame when sent
        self.answers = []                 # per substep of the hyperperiod: (frame id, data or encoder args)
        codecs: dict[str, Any] = {}
        for k in range(self.hyper):
            row = []
            for name in schedule.due(k, trigger="sync"):
                msg = db.get_message_by_name(name)
                sender = msg.senders[0]
                dev = codecs.setdefault(sender, Codec(prof, node=sender))
                values = {s.name: 0 for s in msg.signals}
                row.append((msg.frame_id, (dev, name, values) if live else bytes(dev.encode(name, values))))
            self.answers.append(row)

    @property
    def frame_io(self):
        return self.node.frame_io

    def _answer(self, k: int) -> None:
        for fid, data in self.answers[k % self.hyper]:
            self.plant.send_frame(fid, data if isinstance(data, bytes) else data[0].encode(data[1], data[2]))

    def io_and_step(self, substep_index, major_index, t_sched_s):
        # the stand-in devices answer the SYNC of this substep (the node's own k)
        self._answer(int(t_sched_s / self.substep_s + 0.5))
        res = self.node.io_and_step(substep_index, major_index, t_sched_s)
        while self.plant.recv_frames(64):     # read what the node sent (a socket's queue is bounded)
            pass
        return res

    def safe_stop(self) -> None:
        self.node.safe_stop()

    def figures(self) -> dict:
        """What the node saw: activation, frames, rejects (the bench's JSON `loop.node`)."""
        s = self.node.bus_stats()
        return {"io_path": self.node.io_path, "activated_at_substep": int(self.node.k_active),
                "frames_sent": s["frames_sent"], "frames_received": s["frames_received"],
                "frames_rejected": s["frames_rejected"], "late_frames": s["late_frames"],
                "controller_status_any": int(self.node.status_any)}
