"""python-can interfaces shipped by hdfra, registered by entry point (pyproject.toml
``[project.entry-points."can.interface"]``), so ``can.Bus(interface=NAME)`` finds them like
python-can's own (which live under ``can/interfaces/``):

- ``unixcan`` -- ``hdfra_rt.can.interfaces.unixcan.UnixCanBus``: CAN frames between two
  processes of one host over a Unix-domain datagram socket pair (hosts without kernel CAN).
"""
