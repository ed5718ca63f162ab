"""hdfra_rt: everything that runs on the industrial PC.

The Cython control core, the fixed-step loop, the CAN codec and bus adapter, the
safety supervisor, the timing log, configuration and the `hdfra-rt` CLI.
Must not import `hil` or `firmware_model` (enforced by tests/test_layering.py).
"""
import os as _os

__version__ = "0.1.0"

# One BLAS thread, unless the user's environment says otherwise (before numpy loads its
# BLAS). The matrices here are at most 19 x 19; OpenBLAS's workers gain nothing on them
# and spin-wait after every call (eigh in each controller's and plant's set-up), taking
# the loop's CPU on a 2-core PC: a 10 s direct case ran 0.43 s with them, 0.23 s without
# (docs/decisions.md, "One BLAS thread").
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
del _var
