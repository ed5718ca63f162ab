"""hdfra_rt: everything that runs on the industrial PC.

The Cython control core, the fixed-step loop, the CAN codec and bus adapter, the
safety supervisor, the timing log, configuration and the `hdfra-rt` CLI.
Must not import `hil` or `firmware_model` (enforced by tests/test_layering.py).
"""
__version__ = "0.1.0"
