"""Suite-wide settings: hypothesis runs a fixed, derandomised set of examples (no database, no
deadline), so that every run of the suite checks the same cases on any machine."""

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("explore", deadline=None)   # HYPOTHESIS_PROFILE=explore: new examples
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
