"""Real-SocketCAN tests (marked ``vcan``); a package so its conftest does not shadow tests/can/conftest.py."""
