"""Campaigns: Monte Carlo robustness sweeps (`hdfra-hil sweep`) and gain tuning
(`hdfra-hil tune`) over many closed-loop cases, on a Dask cluster.

    spec       the sweep and tune TOML files: schema and validation
    sampling   parameter points (Latin hypercube or random) x controllers -> case rows
    overrides  a row's override mapping -> plant, controller, device configs, faults
    runner     one case from its row: run, metrics, failure criteria
    cluster    LocalCluster (default), an existing scheduler, or in-process
    store      the output folder: plan, one Parquet file per finished case, resume
    sweep      the orchestration (submit, collect as cases finish, consolidate)
    report     summary.json: failure rates, percentiles, worst cases, sensitivity
    plots      the sweep's PNGs
    tune       Optuna over the gains on training cases, report on held-out cases

docs/campaigns.md: how to run locally, how to point at a cluster, every output column.
"""
