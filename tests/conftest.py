import os

from hypothesis import HealthCheck, settings

# JAX compiles a program the first time a shape is met: examples are not uniformly fast.
settings.register_profile(
    "phantomjam",
    deadline=None,
    max_examples=int(os.environ.get("PHANTOMJAM_HYPOTHESIS_EXAMPLES", "20")),
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("phantomjam")
