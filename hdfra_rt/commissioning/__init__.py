"""Commissioning of the bus's devices over SDO, before the loop starts (never in the hot path).

* ``plan`` -- what is read, checked and written, as data (``build_plan``);
* ``sdo`` -- carrying a plan out on a bus with the ``canopen`` package (SDO client, NMT),
  scanning for nodes, and turning SDO aborts into one-line errors.
"""
