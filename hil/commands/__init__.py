"""Subcommands of `hdfra-hil`, one module each (see hdfra_rt.cli_common)."""
