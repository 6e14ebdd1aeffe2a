import os

os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings

# tools/mutation.py runs the tests slowed down (trampolines, nice 19): no deadline there, and the
# same examples for every mutant
settings.register_profile("mutation", deadline=None, derandomize=True, print_blob=False)
settings.load_profile(os.environ.get("CADC_HYPOTHESIS_PROFILE", "default"))
