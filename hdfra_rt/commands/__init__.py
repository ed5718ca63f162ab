"""Subcommands of `hdfra-rt`, one module each (see hdfra_rt.cli_common)."""
