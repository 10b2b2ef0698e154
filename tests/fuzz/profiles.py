"""Hypothesis settings profiles of the fuzz tests (applied to them only, not loaded
globally) and the limits a case runs under; see ``conftest.py`` for the
environment variables."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, Phase, settings

#: examples per seed in the ci profile (``make test``)
CI_EXAMPLES = 20
#: seconds a case (read, and segment for some) may take before it counts as a hang
CASE_TIMEOUT = 20.0
#: one example in SEGMENT_ONE_IN is also run through ``api.segment_files``
SEGMENT_ONE_IN = 4

_COMMON = dict(
    deadline=None,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.large_base_example,
        HealthCheck.filter_too_much,
    ],
)
settings.register_profile(
    "ci", max_examples=CI_EXAMPLES, derandomize=True, phases=[Phase.explicit, Phase.generate], **_COMMON
)
settings.register_profile(
    "fuzz", max_examples=int(os.environ.get("CITYMESH_FUZZ_EXAMPLES") or 500), print_blob=True, **_COMMON
)


def profile_name() -> str:
    if os.environ.get("CITYMESH_FUZZ_PROFILE"):
        return os.environ["CITYMESH_FUZZ_PROFILE"]
    return "fuzz" if os.environ.get("CITYMESH_FUZZ_EXAMPLES") else "ci"


FUZZ_SETTINGS = settings.get_profile(profile_name())
