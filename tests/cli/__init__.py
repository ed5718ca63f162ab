"""Command-line tests: bad input, outputs, fuzzing of both CLIs."""
