"""hil: the simulated arm and everything needed to test the controller against it.

Plant physics, the virtual-CAN plant simulator, scenarios, the HIL harness, metrics,
reports and plots. Never needed at run time on the industrial PC.
"""

import hdfra_rt  # noqa: E402,F401 (first: one BLAS thread, see hdfra_rt/__init__.py)
