"""How the controller reaches the simulated arm without a bus: the direct transport's
compiled closed loop (``direct_loop``) and the loss of device frames it models
(``loss``). The bus transports live in ``hil.bus_harness`` and ``hil.plant_sim``."""
