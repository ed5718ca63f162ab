"""How the controller reaches the simulated arm. ``direct``: in process, no bus
(``--transport direct``), with ``direct_loop`` its compiled closed loop and ``loss`` the
loss of device frames it models; ``ideal``: the ideal loop of the paper's own plant.
``bus``: over a CAN bus (``virtual``, ``socketcan``, ``process``). ``process``: the
plant simulator as a process of its own on a bus (a unixcan pair on hosts without kernel
CAN, or SocketCAN), started, watched and stopped so that neither side outlives the other.
The plant simulator on the far side of every bus is ``hil.rig.plant_sim``."""
