"""``python -m hil.vm [OPTIONS] -- COMMAND [ARG...]``: run COMMAND in a qemu guest with vcan0."""
import sys

from .runner import main

sys.exit(main())
