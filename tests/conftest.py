"""Test-wide settings.

Hypothesis runs derandomized (the same examples every run, from each test's own seed), so a CI
run never fails on a case the previous run did not try; set HYPOTHESIS_PROFILE=explore to search
fresh random examples locally.
"""

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
