"""`hdfra-rt bench`'s sections, one module each, and their compiled timing kernels.

codec (codec.py, _codec_timing.pyx): the compiled codec per frame and per substep against
cantools; core (core.py, _core_timing.pyx): the compiled controllers' substep against their
Python twins; loop (loop.py, workers.pyx, node.py): the 1 kHz loop against cyclictest, over
the raw-frame and python-can paths. The command (hdfra_rt/commands/bench.py) imports a
section only when it runs (sections.py: how both `bench` commands run theirs). The
plant's and the HIL rig's benches are hil's (hil/bench/).
``workers.SyntheticWorker`` also serves `hdfra-rt run --worker synthetic`.
"""
