"""Shared fixtures. Tests that read the smoke artifacts fail, rather than skip, when
``data/smoke`` is missing or stale, and say how to make it."""

import pytest

from lander.config import load_config
from lander.pipeline import stages

#: Every smoke stage the tests read.
SMOKE_STAGES = (*stages.STAGES, "pretrain-long")


@pytest.fixture(scope="session")
def smoke_data():
    """The smoke config, once every smoke stage is current; otherwise the test fails."""
    cfg = load_config("smoke")
    stale = [s for s in SMOKE_STAGES if not stages.stage_status(cfg, s)["current"]]
    if stale:
        pytest.fail(
            f"the smoke artifacts of {stale} are missing or stale; make them with "
            "`make smoke-data` (lander reproduce --preset smoke, then lander run "
            "pretrain-long --preset smoke)",
            pytrace=False,
        )
    return cfg
