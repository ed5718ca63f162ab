"""The paper's comparison: ``report`` (Table 5 beside our figures, plots like Figures 5-9),
``mode`` (the scheme as printed on the paper's own plant), ``diagnosis`` (which printed
element fails there, and how) and ``baselines`` (ADRC and PID tuned by one documented
procedure with CC's budget; the gains ship as ``tuned_baselines.toml``)."""
