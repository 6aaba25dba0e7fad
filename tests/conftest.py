"""Shared fixtures. Tests that read the smoke artifacts fail, rather than skip, when
``data/smoke`` is missing or stale, and say how to make it."""

import pytest

from lander.config import load_config
from lander.pipeline import stages

#: The presets whose every stage the tests read: smoke, and the longer twin it is compared
#: with (``compare_with``), as the book and long runs are.
SMOKE_PRESETS = ("smoke-long", "smoke")


@pytest.fixture(scope="session")
def smoke_data():
    """The smoke config, once every stage of both smoke presets is current; otherwise the
    test fails."""
    stale = [
        f"{p}/{s}"
        for p in SMOKE_PRESETS
        for s in stages.STAGES
        if not stages.stage_status(load_config(p), s)["current"]
    ]
    if stale:
        pytest.fail(
            f"the smoke artifacts of {stale} are missing or stale; make them with "
            "`make smoke-data` (lander reproduce --preset smoke-long, then --preset smoke)",
            pytrace=False,
        )
    return load_config("smoke")
