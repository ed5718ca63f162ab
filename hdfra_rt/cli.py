"""`hdfra-rt`: the controller runtime as deployed on the industrial PC."""
from __future__ import annotations

from typing import Sequence

from .cli_common import build_parser, run_cli


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser(
        "hdfra-rt",
        "Real-time composite controller for hydraulically driven flexible robotic arms.",
        "hdfra_rt.commands",
    )
    return run_cli(parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
