import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).parent))

from hypothesis import settings  # noqa: E402

# Property tests explore the same examples on every run (CI must not flake on a new draw);
# HYPOTHESIS_PROFILE=explore draws fresh examples.
settings.register_profile("default", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(__import__("os").environ.get("HYPOTHESIS_PROFILE", "default"))
