"""hil: the simulated arm and everything needed to test the controller against it.

Never needed at run time on the industrial PC. Its folders follow the data's way:

    plant/       the arm's physics (rigid-flexible links, hydraulics; compiled RK4)
    rig/         the field side on a bus: device firmware set, plant simulator, faults
    transports/  how the controller reaches the arm: direct, virtual, socketcan, process
    paper/       the paper's comparison: Table 5 and its figures, the scheme as printed,
                 the fair baselines
    campaigns/   Monte Carlo sweeps and tuning (Dask, Parquet, Optuna)
    bench/       the plant's and the rig's benchmarks
    commands/    `hdfra-hil` subcommands, one module each
    vm/          a qemu guest with a real vcan0

and at the top, what every run shares: ``harness`` (one entry point for a closed-loop case
over any transport), ``scenarios``, ``metrics``, ``feasibility``, ``recording`` (the
controller tests' closed loop), ``options`` and ``progress`` (the commands' own).
"""

import hdfra_rt  # noqa: E402,F401 (first: one BLAS thread, see hdfra_rt/__init__.py)
