"""Settings for the whole suite."""

from hypothesis import HealthCheck, settings

# CI runs on 2 shared cores: time-based health checks and deadlines would make results depend on
# the machine's load, not on the code. Property tests still run their full number of examples.
settings.register_profile("granflow", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("granflow")
