"""How the controller reaches the simulated arm. ``process``: the plant simulator as a
process of its own on a bus (a unixcan pair on hosts without kernel CAN, or SocketCAN),
started, watched and stopped so that neither side outlives the other. The in-process
bus transports live in ``hil.bus_harness`` and ``hil.plant_sim``."""
