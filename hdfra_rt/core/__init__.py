"""The compiled control core: blocks (TD, ESOs, sliding-mode laws, PID, NLSEF) and their
pure-Python twin (pyref). See docs/control_blocks.md."""
