"""The pipeline: parallel tasks, the stage framework, the stages of sections 3-4 and the
study beyond the paper, the gap analysis (chapter 9), eq 1's residual along the free
falls (chapter 10), verification. Importing it registers every stage, in order."""

from lander.pipeline import (  # noqa: F401 - registers the stages
    bellman_stage,
    gap_stage,
    protocol,
    sensitivity_stage,
    stages,
    stand_in_stage,
    study,
)
