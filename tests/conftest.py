"""Settings for the whole suite."""

from hypothesis import HealthCheck, settings

# CI runs on 2 shared cores: time-based health checks and deadlines would make results depend on
# the machine's load, not on the code. Property tests still run their full number of examples.
# derandomize: every run draws the same examples (a fixed seed per test, no example database),
# so a test's outcome is a property of the code, never of which examples a run happened to draw.
settings.register_profile(
    "granflow",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
    database=None,
)
settings.load_profile("granflow")
