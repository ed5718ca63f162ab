"""How the controller reaches the simulated arm. ``direct_loop``: the direct transport's
compiled closed loop, and ``loss``: the loss of device frames it models. ``process``: the
plant simulator as a process of its own on a bus (a unixcan pair on hosts without kernel
CAN, or SocketCAN), started, watched and stopped so that neither side outlives the other.
The in-process bus transports live in ``hil.bus_harness`` and ``hil.plant_sim``."""
