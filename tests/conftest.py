"""Suite-wide settings.

Hypothesis (the fuzz and property tests): derandomized by default, so a clean clone and
CI run the same examples and a failure reproduces; `HYPOTHESIS_PROFILE=explore` draws
fresh random examples (and keeps the ones that failed in .hypothesis/) for a fuzzing
session."""
import os

from hypothesis import settings

settings.register_profile("default", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
