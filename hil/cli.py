"""`hdfra-hil`: simulation, HIL runs, the paper's comparison and benchmarks."""
from __future__ import annotations

from typing import Sequence

from hdfra_rt.cli_common import build_parser, run_cli


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser(
        "hdfra-hil",
        "Plant simulation and hardware-in-the-loop runs for the hdfra controller.",
        "hil.commands",
    )
    return run_cli(parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
