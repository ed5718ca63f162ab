"""Commissioning of the bus's devices over SDO, before the loop starts (never in the hot path).

* ``plan`` -- what is read, checked and written, as data (``build_plan``);
* ``sdo`` -- carrying a plan out on a bus with the ``canopen`` package (SDO client, NMT):
  boot wait, checks, writes, NMT START, and SDO aborts turned into one-line errors
  (``commission``);
* ``scan`` -- the nodes present on a bus and who they are (``scan``).
"""
